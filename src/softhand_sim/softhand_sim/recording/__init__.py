"""Recording and replaying runs as MCAP bags (rosbags), and the TF tree a bag carries (no rclpy)."""
