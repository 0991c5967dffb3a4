"""Each test process takes its own ROS domain (markers: pyproject.toml)."""

from softhand_sim.ros.domain import reserve_ros_domain

reserve_ros_domain()
