"""The ROS face of the simulator: sim_node, the teleop nodes, and the ROS helpers every node of the
project uses (common, domain)."""
