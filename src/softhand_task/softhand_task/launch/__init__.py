"""Scripted start-up: launch profiles of node processes and the demo."""
