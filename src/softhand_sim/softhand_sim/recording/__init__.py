"""Runs as MCAP bags (rosbags), the TF tree they carry, and the graph served live to Foxglove (no rclpy)."""
