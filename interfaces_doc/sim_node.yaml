node: sim_node
package: softhand_sim
executable: sim_node
description: >
  The simulated hand and its world (pybullet, or MuJoCo with engine:=mujoco; softhand_sim.emulator.hand_emulator) over ROS 2. The physics runs in
  its own thread, one control step (10 x 1 ms substeps) at a time, paced to the wall clock times
  real_time_factor (0 = as fast as possible); every step it publishes /clock, joint_states and the
  palm pose. Scenes (softhand_sim.world.scenes) are the table, the competition shelf with its box, the
  hand-in-hand basket with four target boxes, and the 2016 ball task's two boxes; objects come from
  softhand_sim.world.objects.
publishers:
  - name: /clock
    type: rosgraph_msgs/msg/Clock
    qos: {reliability: best_effort, durability: volatile, depth: 1}
    rate: every control step (100 Hz of sim time); none while paused
    frame: ""
    units: s
    description: Sim time, exactly steps x 10 ms; monotonic across resets. Best effort, as rclpy's time source subscribes.
  - name: /joint_states
    type: sensor_msgs/msg/JointState
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: every control step (100 Hz of sim time)
    frame: ""
    units: "rad, rad/s, N m (synergy joint: sigma 0..1, effort = tendon force)"
    description: Every movable hand joint (underactuated, matched rolling halves) and the synergy joint, stamped with sim time.
  - name: /wrist_pose
    type: geometry_msgs/msg/PoseStamped
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: every control step
    frame: world
    units: m
    description: Pose of the hand's base (palm) link, the frame wrist_pose_command servoes.
  - name: /grasp_frame_pose
    type: geometry_msgs/msg/PoseStamped
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: every control step
    frame: world
    units: m
    description: Pose of the grasp frame H (palm centre, z out of the palm) = wrist_pose * T_base_grasp.
  - name: /object_poses
    type: geometry_msgs/msg/PoseArray
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: object_pose_rate (50 Hz of sim time); every control step with lockstep
    frame: world
    units: m
    description: Object frame (centre of mass) poses, in the order of the scene markers of namespace 'objects' (marker id k = pose k).
  - name: /contacts
    type: visualization_msgs/msg/MarkerArray
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: contacts_rate (20 Hz of sim time)
    frame: world
    units: m (arrow length = normal force x contact_force_scale)
    description: A DELETEALL marker, then one ARROW per contact from the contact point along the normal (toward the hand link); namespace = hand link, text = the other body (object id or fixture:<name>).
  - name: /scene
    type: visualization_msgs/msg/MarkerArray
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: scene_rate (10 Hz of sim time), at start, after every reset, and with every repeat of a lock-step state
    frame: world
    units: m
    description: A DELETEALL marker, the fixtures (namespace 'fixtures', CUBE, text = name) and the objects (namespace 'objects', MESH_RESOURCE package://softhand_sim/meshes/<file> of the object's visual mesh - served by the viewer node's asset handler, never a local path - text = object id) at their current poses.
  - name: /robot_description
    type: std_msgs/msg/String
    qos: {reliability: reliable, durability: transient_local, depth: 1}
    rate: once (latched)
    frame: ""
    units: ""
    description: The hand's URDF text, synergy block included.
  - name: /diagnostics
    type: diagnostic_msgs/msg/DiagnosticArray
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: diagnostics_rate (1 Hz of wall time), and at once after an explosion
    frame: ""
    units: ""
    description: "One status 'sim_node: simulation' with real_time_factor (achieved) and its target, step_time_ms (mean physics time per control step) and its max, sim_time, steps, paused, explosions, last_explosion, scene, seed, rejected_commands, clamped_commands, wrist_held (the wrist target waits at its 3 cm leash from the palm: the hand is blocked and presses with the servo's bounded force), joint_limit_excess_max_rad (the largest excess of a hand joint past its limit since the node started), contact_solver_steps (control steps run at the contact solver iterations), camera frames (images rendered: only while someone subscribes). ERROR for 5 s after an explosion (the world was reset), WARN when the paced rate is under 90 % of its target."
  - name: /camera/image_raw
    type: sensor_msgs/msg/Image
    qos: {reliability: best_effort, durability: volatile, depth: 5}
    rate: camera_rate (5 Hz of wall time) while subscribed; only created when headless (no GUI) on pybullet
    frame: camera_optical_frame
    units: rgb8
    description: The scene from a fixed camera behind and above the start (pybullet's tiny renderer).
  - name: /camera/camera_info
    type: sensor_msgs/msg/CameraInfo
    qos: {reliability: best_effort, durability: volatile, depth: 5}
    rate: with every camera/image_raw, the same stamp; only created when headless (no GUI) on pybullet
    frame: camera_optical_frame
    units: pixels
    description: >-
      The image's pinhole (plumb_bob, no distortion): square pixels, the principal point at the centre,
      fy = (height / 2) / tan(30 deg) for the renderer's 60 deg vertical field of view.
subscriptions:
  - name: /synergy_command
    type: std_msgs/msg/Float64
    qos: {reliability: reliable, durability: volatile, depth: 100}
    rejections: rejected_commands
    rate: any; every command that arrived is checked and counted at the next control step, the newest stands
    frame: ""
    units: 0 open .. 1 closed
    description: Synergy reference. NaN/inf rejected (previous command stays); outside [0, 1] clamped; each with a throttled warning.
  - name: /wrist_pose_command
    type: geometry_msgs/msg/PoseStamped
    qos: {reliability: reliable, durability: volatile, depth: 100}
    rejections: rejected_commands
    rate: any; every command that arrived is checked and counted at the next control step, the newest stands
    frame: world ('' is taken as world)
    units: m
    description: Target of the palm (base link) pose, reached by a straight minimum-jerk path at max_linear_speed / max_angular_speed; cancels a twist. Rejected - another frame, non-finite numbers, a zero quaternion; normalised - a non-unit quaternion; clamped - a position outside the workspace.
  - name: /step_command
    type: sensor_msgs/msg/JointState
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: "lockstep: one per published state; otherwise ignored"
    frame: world (the wrist entries; '' is taken as world)
    units: "synergy 0..1; wrist_x, wrist_y, wrist_z m; wrist_qx .. wrist_qw quaternion"
    description: >-
      The lock-step controller's answer to the state stamped header.stamp (the wrist_pose and scene of
      that sim time); the simulator then applies it and steps once. Entries by name, each optional
      (none = hold the last commands) - synergy, and the base pose as all seven of wrist_x, wrist_y,
      wrist_z, wrist_qx, wrist_qy, wrist_qz, wrist_qw; checked as synergy_command and
      wrist_pose_command are (clamped or rejected with a throttled warning). An answer to an older state
      is dropped silently (the state was published again); one stamped ahead of the sim time, unknown or
      incomplete entries are rejected and counted in rejected_commands.
  - name: /wrist_twist_command
    type: geometry_msgs/msg/TwistStamped
    qos: {reliability: reliable, durability: volatile, depth: 100}
    rejections: rejected_commands
    rate: teleop rate (e.g. 20 Hz); stops twist_timeout (wall) after the last one
    frame: world ('' = world) or the hand base link (palm_link)
    units: m/s, rad/s
    description: Wrist velocity, integrated into the wrist target every control step (clamped to the workspace); a zero twist holds. Rejected - other frames, non-finite numbers; too fast - scaled down to the speed limits.
  - name: /cmd_vel
    type: geometry_msgs/msg/Twist
    qos: {reliability: reliable, durability: volatile, depth: 100}
    rejections: rejected_commands
    rate: teleop rate; stops twist_timeout (wall) after the last one
    frame: the hand base link (palm_link), as a robot's base frame
    units: m/s, rad/s
    description: >-
      The same wrist velocity as wrist_twist_command, unstamped, in the hand's base frame: what
      teleop_twist_keyboard, teleop_twist_joy and Foxglove's teleop panel publish, so they drive the hand.
services:
  - name: /reset
    type: std_srvs/srv/Trigger
    description: Rebuild the world from scratch with the current seed parameter (set it first for another placement) - scene, objects, hand open at its start pose. The same seed gives the same world and, with the same commands, the same run. Fails (success false) when the placement fails; the old world then stays. Works while paused.
  - name: /pause
    type: std_srvs/srv/SetBool
    description: data true pauses the physics (/clock stops), false resumes. Always succeeds; the message tells the state and sim time.
  - name: /step
    type: std_srvs/srv/Trigger
    description: While paused, advance exactly one control step (10 ms of sim time) and publish its messages; fails when not paused.
parameters:
  - name: hand
    type: string
    default: softhand
    read_only: true
    units: ""
    description: Hand model (softhand_sim.hand - softhand, threefinger).
  - name: scene
    type: string
    default: basket
    read_only: true
    units: ""
    description: table, shelf, basket or balls.
  - name: objects
    type: string
    default: ""
    read_only: true
    units: ""
    description: >-
      Comma-separated object ids (softhand_sim.world.objects), or paths of mesh (OBJ/STL/PLY/DAE) or URDF
      files, which the scene markers then name by the path as given (softhand_sim.world.user_objects; a
      file more than 2 m across, as a mesh in millimetres reads, is refused); empty = the scene's default
      set.
  - name: engine
    type: string
    default: pybullet
    read_only: true
    units: ""
    description: The physics engine of the world, pybullet or mujoco (softhand_sim.engine); the same hand, law and scenes on both. MuJoCo has no GUI (gui auto means none, gui true is refused) and no camera topics.
  - name: seed
    type: integer
    default: 0
    range: [0, 2147483647, 1]
    read_only: false
    units: ""
    description: Seed of the object placement; reset uses its current value.
  - name: real_time_factor
    type: double
    default: 1.0
    range: [0.0, 100.0, 0.0]
    read_only: false
    units: ""
    description: 1.0 paces the simulation to the wall clock, 0 runs as fast as possible; may change at run time.
  - name: lockstep
    type: bool
    default: false
    read_only: true
    units: ""
    description: >-
      Step only on a step_command answering the last published state (one controller drives the clock;
      real_time_factor is ignored). The state (and the scene, every step) is published after each step,
      and again every 0.5 s of wall time while the loop waits; pause, step and reset work as without it.
      The same seed and the same answers give the same run, however slow the controller.
  - name: gui
    type: string
    default: auto
    read_only: true
    units: ""
    description: true, false or auto (the pybullet GUI when DISPLAY is set); a dynamically typed parameter, so gui:=true works. Without GUI, camera/image_raw is published (on pybullet).
  - name: workspace
    type: double_array
    default: [-1.0, -1.5, 0.02, 2.0, 1.5, 1.5]
    read_only: true
    units: m
    description: Box [xmin, ymin, zmin, xmax, ymax, zmax] (world) wrist targets are clamped to.
  - name: max_linear_speed
    type: double
    default: 0.5
    range: [0.01, 5.0, 0.0]
    read_only: true
    units: m/s
    description: Twist speed limit and the speed of wrist pose paths.
  - name: max_angular_speed
    type: double
    default: 2.0
    range: [0.05, 20.0, 0.0]
    read_only: true
    units: rad/s
    description: Twist angular limit and the angular speed of wrist pose paths.
  - name: twist_timeout
    type: double
    default: 0.5
    range: [0.01, 10.0, 0.0]
    read_only: true
    units: s
    description: A twist stops this long (wall time) after the last wrist_twist_command.
  - name: contacts_rate
    type: double
    default: 20.0
    range: [0.0, 100.0, 0.0]
    read_only: true
    units: Hz (sim time)
    description: Rate of the contacts markers; 0 = off.
  - name: object_pose_rate
    type: double
    default: 50.0
    range: [0.0, 100.0, 0.0]
    read_only: true
    units: Hz (sim time)
    description: Rate of object_poses; 0 = off.
  - name: scene_rate
    type: double
    default: 10.0
    range: [0.0, 100.0, 0.0]
    read_only: true
    units: Hz (sim time)
    description: Rate of the scene markers; 0 = only at start and after resets.
  - name: camera_rate
    type: double
    default: 5.0
    range: [0.0, 100.0, 0.0]
    read_only: true
    units: Hz (wall time)
    description: Rate of camera images when headless; 0 = off. A frame is rendered only while camera/image_raw or camera/camera_info has a subscriber (each 320 x 240 frame costs about 25 ms of the physics thread).
  - name: diagnostics_rate
    type: double
    default: 1.0
    range: [0.1, 50.0, 0.0]
    read_only: true
    units: Hz (wall time)
    description: Rate of /diagnostics.
  - name: camera_width
    type: integer
    default: 320
    range: [16, 1920, 1]
    read_only: true
    units: pixel
    description: Camera image width.
  - name: camera_height
    type: integer
    default: 240
    range: [16, 1920, 1]
    read_only: true
    units: pixel
    description: Camera image height.
  - name: contact_force_scale
    type: double
    default: 0.01
    range: [0.0001, 1.0, 0.0]
    read_only: true
    units: m/N
    description: Length of a contact arrow per newton of normal force.
notes: >
  Bad input never stops the simulation: each rejected, normalised or clamped command is counted in
  /diagnostics and named in a warning throttled to one per 2 s per kind of problem. Commands are taken
  by the physics loop once per control step: every one that arrived (up to the depth of 100 per kind)
  is read, checked and counted, and only the newest valid one is applied, so a flood costs checks,
  not physics. A blown-up step (softhand_sim.emulator.hand_emulator.SimulationExploded, or an object
  thrown beyond 100 m) is logged, reported as ERROR on /diagnostics, and the world is rebuilt with the
  same seed. The task node and the planner read object identities from the scene markers (namespace
  objects, text = id, marker id k = pose k of object_poses) and the poses from object_poses, which a
  lock-step simulator publishes with every state (a PoseArray costs a subscriber a small part of what
  the markers cost to receive). In lock-step the wrist pose is published last of a state's messages.
