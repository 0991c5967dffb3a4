# The `teleop_joy` launch profile (./softhand launch teleop_joy): any sensor_msgs/Joy source drives the
# hand in the basket scene. ros__parameters as ros2 run / ros2 launch read them (--params-file).
/**/sim_node:
  ros__parameters:
    scene: basket
    real_time_factor: 1.0
