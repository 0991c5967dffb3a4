node: task_node
package: softhand_task
executable: task_node
description: >-
  The pick-from-shelf task (IROS 2016 simulation task 2, paper Sect. 7.2 online phase). A thin adapter
  around the plain-Python state machine softhand_task.machine.shelf_task: it observes the simulator (sim time,
  the wrist pose, the objects of its scene), asks the planner for ranked grasps of the front-most object
  that has one, steers the wrist along straight min-jerk paths (park and turn in front of the shelf,
  align, approach: level into the shelf and along the palm normal, or for a grasp from above slid in
  under the shelf's top and down; close, lift 7 cm and on until the object clears the shelf's lip (a
  grasp from above no closer than 4 cm to the shelf's top), withdraw, move over the box, open and
  shake) and checks with the
  simulator's scene that each object landed in the box (+5 each). Failed grasps are retried with the
  next grasp; when no remaining object has a feasible grasp it stops and says why. A silent or
  restarting planner is retried with bounded waits; a simulator reset (its clock going back) or a
  stopped clock ends the task as failed. With exit_on_finish the process exits when the task ends
  (status 0 done, 1 failed), which ends the `shelf` launch profile. Run with use_sim_time:=true.
publishers:
  - name: /state
    type: std_msgs/msg/String
    qos: {reliability: reliable, durability: transient_local, depth: 1}
    rate: on every state change
    frame: ""
    units: ""
    description: >-
      The state machine's state (wait, select, parking, aligning, approaching, grasping, lifting,
      withdrawing, moving, releasing, verifying, recovering, done, failed); in done and failed followed
      by ": " and the reason (e.g. "done: no feasible grasp for any remaining object: book (...)").
  - name: /diagnostics
    type: diagnostic_msgs/msg/DiagnosticArray
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: 1 Hz of wall time and on every state change
    frame: ""
    units: score in points (+5 per object in the box), times in s
    description: >-
      One status "task_node: shelf task" (level ERROR when failed, else OK; message = state and reason)
      with values state, score, placed, objects, current_object, attempts, sim_time, wall_time, and
      where the time went: planning_wall_s, rehearsing_wall_s, rehearsal_sim_s, rehearsals_run,
      attempts_wall_s, attempts_sim_s, rehearsal_workers.
  - name: /wrist_pose_command
    type: geometry_msgs/msg/PoseStamped
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: every tick (tick_rate, 50 Hz of wall time) while the task runs
    frame: world
    units: m, quaternion (x, y, z, w)
    description: >-
      Target pose of the hand base: the state machine's target of the grasp frame H times
      inverse(T_base_grasp) of the hand model. Consecutive targets lie on straight min-jerk paths.
  - name: /synergy_command
    type: std_msgs/msg/Float64
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: every tick while the task runs
    frame: ""
    units: synergy, 0 open .. 1 closed
    description: The hand's synergy reference (ramped over 1 s when closing, 0.6 s when opening).
  - name: /step_command
    type: sensor_msgs/msg/JointState
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: "lockstep: one per state of the simulator, none while the planner, its retries and the rehearsals work"
    frame: world
    units: "synergy 0..1; wrist_x, wrist_y, wrist_z m; wrist_qx .. wrist_qw quaternion"
    description: >-
      With lockstep, the answer to each state (wrist_pose and scene of one stamp) - header.stamp is
      that state's sim time; the synergy and the wrist target of the update, as sim_node's step_command
      takes them. Not published without lockstep.
subscriptions:
  - name: /wrist_pose
    type: geometry_msgs/msg/PoseStamped
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: expected every simulator control step
    frame: world
    units: m, quaternion (x, y, z, w)
    description: The hand base pose from the simulator; the palm's grasp frame H = base * T_base_grasp.
  - name: /scene
    type: visualization_msgs/msg/MarkerArray
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: expected 10 Hz of sim time (sim_node scene_rate) and with every repeat of a lock-step state
    frame: world
    units: m, quaternion (x, y, z, w)
    description: >-
      The simulator's objects and fixtures; markers of namespace "objects" give each object's id (text),
      marker id k naming pose k of object_poses.
  - name: /object_poses
    type: geometry_msgs/msg/PoseArray
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: expected every step of a lock-step simulator (object_pose_rate when free-running)
    frame: world
    units: m, quaternion (x, y, z, w)
    description: >-
      The objects' world poses in the order of the scene's object markers. A lock-step state is complete
      with the wrist pose and the object poses of one stamp. The task's results (placed, lost) are
      decided from these poses only.
  - name: /planner_progress
    type: std_msgs/msg/Header
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: a few per planner request
    frame: object id
    units: ""
    description: >-
      The planner at work on the request whose object is frame_id: a sign of life from which
      planner_timeout counts again.
services:
  - name: /start
    type: std_srvs/srv/Trigger
    description: >-
      Start the task (leave wait). success false with a message when it was started already (also
      while it still waits for its first scene), runs or has ended. The task then waits (sim_timeout)
      for a scene and a wrist pose, failing if none comes.
parameters:
  - name: seed
    type: integer
    default: 0
    range: [0, 2147483647, 1]
    read_only: true
    units: ""
    description: The scene seed, recorded in the summary (the simulator places the objects from it).
  - name: autostart
    type: bool
    default: false
    read_only: true
    units: ""
    description: Start as soon as the node runs (then wait for a scene and a wrist pose), without /start.
  - name: max_attempts
    type: integer
    default: 3
    range: [1, 20, 1]
    read_only: true
    units: ""
    description: Grasps tried per object before it is given up.
  - name: hand
    type: string
    default: softhand
    read_only: true
    units: ""
    description: The hand model (softhand_sim.hand) whose grasp frame H the planner's grasps are of.
  - name: tick_rate
    type: double
    default: 50.0
    range: [5.0, 200.0, 0.0]
    read_only: true
    units: Hz (wall time)
    description: State machine updates per second; motion progress is capped per tick so a starved task moves slower, never in jumps.
  - name: lockstep
    type: bool
    default: false
    read_only: true
    units: ""
    description: >-
      Drive a lock-step simulator (sim_node lockstep) - one state machine update per state it publishes,
      answered by one step_command; the node does not answer while the planner and the rehearsals work,
      so the world waits for them and the same seed gives the same run. tick_rate then only paces the
      planner timeout checks. The shelf launch profile sets it (and sim_node's).
  - name: planner_service
    type: string
    default: filter_grasps
    read_only: true
    units: ""
    description: >-
      Name of the planner's nav_msgs/srv/GetPlan service: filter_grasps (the object's database grasps
      that are collision-free against the scene's fixtures, open and closed and along the approach) or
      plan_grasps (raw MVBB candidates). Request: goal.header.frame_id = object id, goal.pose =
      object pose, start = palm pose H; the reply's plan.poses = grasps of H in the world, best first).
  - name: planner_timeout
    type: double
    default: 20.0
    range: [0.5, 600.0, 0.0]
    read_only: true
    units: s (wall time)
    description: >-
      Time without a sign of progress on a planner request before the request counts as lost and is
      sent again: a reply, a planner_progress message of the planner, or a progress report of a
      rehearsal worker (every 0.25 s of its sim time). It detects a dead or hung peer; it never bounds
      work, which is bounded in sim time (a rehearsal) or in steps (the planner's filter).
  - name: planner_retries
    type: integer
    default: 3
    range: [0, 100, 1]
    read_only: true
    units: ""
    description: Further planner tries after a timeout or an error (service missing) before the task fails.
  - name: sim_timeout
    type: double
    default: 15.0
    range: [1.0, 600.0, 0.0]
    read_only: true
    units: s (wall time)
    description: >-
      Time without sim time advancing, or after start without a scene and wrist pose, before the task
      fails. In lock-step it counts from the last new state answered (sending an answer again is no
      progress); a state older than the last answered (a new simulator) fails the run as a reset.
  - name: scene
    type: string
    default: shelf
    read_only: true
    units: ""
    description: >-
      The simulator's scene: shelf or balls, the task's geometry and rules (what it picks from, where it
      puts, its order and score), and the fixtures a rehearsal copies (its objects are the ones the scene
      topic shows).
  - name: engine
    type: string
    default: pybullet
    read_only: true
    units: ""
    description: The simulator's physics engine (pybullet or mujoco, as sim_node's engine); the rehearsals run on it, since a rehearsal on another engine predicts nothing. An unknown engine stops the node at start-up with one line.
  - name: rehearse
    type: integer
    default: 10
    range: [0, 20, 1]
    read_only: true
    units: ""
    description: >-
      Before an attempt, the planner's best grasps (up to this many, best first) are played one by one in
      a private copy of the world (softhand_task.rehearsal.rehearse: sim_node's SimWorld with every object where the
      scene shows it and the hand where it is, lock-step with the same state machine); the first that
      places the object in the box is the one tried, none = no feasible grasp for that object now. 0 = off
      (the planner's ranking as it is). Each rehearsal runs at most 45 s of sim time, on
      rehearsal_workers worker processes side by side; the choice is the one of the serial rule whatever
      order they finish in, and rehearsals it no longer needs are cancelled. Outcomes go to the log and
      the summary's "rehearsals", the chosen ranks to its "choices".
  - name: rehearse_confirm
    type: bool
    default: true
    read_only: true
    units: ""
    description: >-
      A grasp whose rehearsal placed the object is played once more with the object nudged 3 mm along
      world x and y and turned 1.5 deg (softhand_task.rehearsal.rehearse.nudged, about the difference between the
      copy and the world it copies); only one that places it again is tried at once. Failing that, the
      first marginal one (placed, not nudged), else one that knocked a neighbour over, is a last resort:
      tried once every other object of the round has been asked, and its object asked last in the
      rounds after.
  - name: rehearsal_workers
    type: integer
    default: 0
    range: [-1, 64, 1]
    read_only: true
    units: ""
    description: >-
      Worker processes that play rehearsals (softhand_task.rehearsal.pool), each keeping its world
      between rehearsals; 0 = the cores less one (at least one), -1 = every core (the shelf profile: in
      lock-step the simulator and the planner wait while rehearsals run). A worker that dies or stays
      silent is replaced and its rehearsal played again once.
  - name: summary_path
    type: string
    default: ""
    read_only: true
    units: ""
    description: When the task ends, write its JSON summary (score, placed, per-object results, transitions) here; "" = do not.
  - name: exit_on_finish
    type: bool
    default: true
    read_only: true
    units: ""
    description: Exit when the task ends (status 0 done, 1 failed), which ends the `shelf` launch profile.
