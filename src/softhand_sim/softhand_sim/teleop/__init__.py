"""Teleoperation mappings (keys and joystick axes to synergy and wrist commands), ROS-free."""
