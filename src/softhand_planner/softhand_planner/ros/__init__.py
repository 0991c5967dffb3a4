"""The ROS face of the planner: planner_node."""
