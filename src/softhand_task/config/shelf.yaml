# The `shelf` launch profile (./softhand launch shelf): the competition's simulation task 2 on sim time.
# ros__parameters files as ros2 run / ros2 launch read them (--params-file); the keys match each node
# in any namespace.
/**/sim_node:
  ros__parameters:
    scene: shelf
    # lock-step: the task answers every state of the simulator, so a seed gives one run
    real_time_factor: 0.0
    lockstep: true
/**/planner_node:
  ros__parameters:
    use_sim_time: true
    # the shelf boards are the objects' supports, touched as the trial's plane was
    clearance: -0.003
/**/task_node:
  ros__parameters:
    use_sim_time: true
    lockstep: true
    # every core for the rehearsals: in lock-step the simulator and the planner wait while they run
    rehearsal_workers: -1
