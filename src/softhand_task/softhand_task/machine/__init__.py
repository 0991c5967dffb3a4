"""The pick-from-shelf state machine (plain Python, no ROS)."""
