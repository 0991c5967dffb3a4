"""The ROS face of the task: task_node."""
