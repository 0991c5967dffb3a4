"""Compliant underactuated hand emulator (adaptive synergies) on PyBullet, scenes and teleoperation."""
