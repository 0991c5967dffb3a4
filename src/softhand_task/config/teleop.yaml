# The `teleop` launch profile (./softhand launch teleop): a person drives the hand in the basket scene
# with the keyboard. ros__parameters as ros2 run / ros2 launch read them (--params-file).
/**/sim_node:
  ros__parameters:
    scene: basket
    real_time_factor: 1.0
