# The `balls` launch profile (./softhand launch balls): the competition's simulation task 1 on sim time,
# the 20 balls moved from the start box into the box beside it. ros__parameters files as ros2 run /
# ros2 launch read them (--params-file); the keys match each node in any namespace.
/**/sim_node:
  ros__parameters:
    scene: balls
    # lock-step: the task answers every state of the simulator, so a seed gives one run
    real_time_factor: 0.0
    lockstep: true
/**/planner_node:
  ros__parameters:
    use_sim_time: true
    scene: balls
    # the start box's bottom and the balls under a ball are its supports, touched as the trial's plane was
    clearance: -0.003
    # loose balls give way to the hand: only the boxes are obstacles, a rehearsal plays the pushing
    avoid_objects: false
/**/task_node:
  ros__parameters:
    use_sim_time: true
    lockstep: true
    scene: balls
    # every core for the rehearsals: in lock-step the simulator and the planner wait while they run
    rehearsal_workers: -1
