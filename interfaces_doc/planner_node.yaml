node: planner_node
package: softhand_planner
executable: planner_node
description: >-
  MVBB grasp planning (paper Sect. 6) as a service. For a library object (or a mesh/URDF path) it
  samples a surface cloud, decomposes it into minimum volume bounding boxes (softhand_planner.candidates.mvbb),
  generates hand poses per box (x along the longest side, z by the paper's rule, 5 mm outside the face,
  mirrored pose, collision-free x_t/alpha_t variations checked with python-fcl against the object mesh
  using the hand model's open collision geometry) and returns them ranked, in the world frame. Results
  are cached per object and settings; changing a planning parameter clears the cache. Bad requests
  (unknown id, broken mesh, degenerate cloud) return an empty plan and an ERROR diagnostic, never a crash.
publishers:
  - name: /planner_progress
    type: std_msgs/msg/Header
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: when a request arrives and after each stage of its work (database read, each filter pass)
    frame: the requested object id
    units: ""
    description: >-
      A sign of progress on the request whose goal has this stamp and object (frame_id): clients count
      their timeout from the newest one, so a slow machine is waited for and only a silent planner
      times out.
  - name: /planner_markers
    type: visualization_msgs/msg/MarkerArray
    qos: {reliability: reliable, durability: transient_local, depth: 1}
    rate: once per successful plan_grasps request
    frame: world
    units: m
    description: >-
      A DELETEALL marker, then namespace "mvbb" CUBE markers (the first n_boxes boxes, pose and full
      extents) and namespace "candidates" one LINE_LIST of the candidate grasp frames H (x red, y green,
      z approach blue, 3 cm), at most max_markers frames, best first.
  - name: /diagnostics
    type: diagnostic_msgs/msg/DiagnosticArray
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: once per plan_grasps request
    frame: ""
    units: seconds for planning time
    description: >-
      One status "planner_node: plan_grasps" (OK, or ERROR with the reason as message) with values
      object, candidates, seconds.
subscriptions:
  - name: /scene
    type: visualization_msgs/msg/MarkerArray
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: expected 10 Hz of sim time (sim_node scene_rate)
    frame: world
    units: m, quaternion (x, y, z, w)
    description: >-
      sim_node's scene; markers of namespace "objects" give each object's id (text), marker id k naming
      pose k of object_poses.
  - name: /object_poses
    type: geometry_msgs/msg/PoseArray
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: expected every step of a lock-step simulator (object_pose_rate when free-running)
    frame: world
    units: m, quaternion (x, y, z, w)
    description: >-
      The objects' world poses. With avoid_objects, filter_grasps ranks first the grasps clear of the
      MVBB boxes of every other object than the requested one, as the message of the goal's stamp shows
      them (the newest of the last 200 at or before it, what the task saw when it asked; the latest for
      an unstamped goal).
services:
  - name: /plan_grasps
    type: nav_msgs/srv/GetPlan
    description: >-
      Request: goal.header.frame_id = object id (a softhand_sim.world.objects id such as "cracker_box",
      "pb_mug", "random_042", or a path to an OBJ/STL/PLY/DAE/URDF file inside object_dirs), goal.pose = the object frame's
      pose in world_frame (origin at the object's centre of mass), start.pose = the current palm (grasp
      frame H) pose in world_frame, optional (a zero quaternion means unset). Response: plan.header.frame_id
      = world_frame, plan.poses = candidate poses of the grasp frame H in world_frame, best first (score:
      outermost box first, then near the box's middle and nominal orientation, minus rotation_weight x
      rotation distance to start / pi). At most n_boxes x samples_per_box poses. Empty on any error
      (reason in /diagnostics and the log), among them a goal or start position farther than 100 m
      from the origin (MAX_POSE_DISTANCE: not a pose in this world). The hand base pose is pose *
      inverse(T_base_grasp).
  - name: /filter_grasps
    type: nav_msgs/srv/GetPlan
    description: >-
      The online scene filter (softhand_planner.scene.scene_filter). Request as for plan_grasps, but
      goal.header.frame_id must be an object the grasp database (grasp_db) holds: a library id, or the path
      of a mesh or URDF file inside object_dirs, found by its content (a moved or renamed copy of the file
      a build read is the same object; an edited file is a new one, with no grasps until built; a file
      more than 2 m across, as a mesh in millimetres reads, is refused). Response:
      plan.poses = the object's successful database grasps (current provenance; a database built for
      another mesh or hand is refused as stale) moved to world_frame by goal.pose, keeping only those
      whose hand does not touch the fixture boxes of `scene`, open and closed (the configuration the trial
      stored, else the free closure at closed_sigma) at the grasp, closed and raised by the scene's lift
      (the shelf: 5 cm, the 4 cm lip and 1 cm), and open along the approach the task flies (softhand_planner.scene.approach:
      1 cm steps back along H's z up to approach_distance; in the shelf also level in from in front of it,
      and a grasp from above slid in under the shelf's top, 3 cm above it, then down). Ranked: first the
      grasps whose fingers also sweep clear of the fixtures while closing (the hand checked a quarter, half
      and three quarters of the way from open to closed; a finger that curls through the shelf's lip stops
      on it), then the others; in each group best first by quality - rotation_weight x rotation distance
      to start.pose / pi (interfaces_doc/grasp_quality.md). Empty when nothing is free, the object is not in the database or
      the database is missing, foreign or damaged (reason in /diagnostics as "planner_node:
      filter_grasps" and in the log).
parameters:
  - name: hand
    type: string
    default: softhand
    read_only: true
    units: ""
    description: Hand name (softhand_sim.hand) whose open collision geometry and T_base_grasp are used.
  - name: world_frame
    type: string
    default: world
    read_only: true
    units: ""
    description: Frame of goal.pose, start.pose and the returned poses and markers.
  - name: t
    type: double
    default: 0.8
    range: [0.05, 1.0, 0.0]
    read_only: false
    units: ""
    description: MVBB stopping rule, split a box while (V1 + V2) / V < t (larger t = finer decomposition).
  - name: area_gain
    type: double
    default: 0.0
    range: [0.0, 1.0, 0.0]
    read_only: false
    units: ""
    description: 2016 guard, accept a cut only if its area cost < area_gain x face area (0 = off; 0.7 competition).
  - name: min_volume
    type: double
    default: 5.0e-06
    range: [0.0, 0.01, 0.0]
    read_only: false
    units: m^3
    description: 2016 guard, both child boxes must be larger than this (0 = off).
  - name: min_points
    type: integer
    default: 3
    range: [1, 1000, 1]
    read_only: false
    units: ""
    description: 2016 guard, each side of a cut keeps at least this many points.
  - name: lookahead
    type: integer
    default: 1
    range: [0, 3, 1]
    read_only: false
    units: ""
    description: Levels to look past a split that does not pay by itself (an H shape); 0 = the paper's greedy rule.
  - name: object_dirs
    type: string
    default: ""
    read_only: true
    units: ""
    description: >-
      ':'-separated folders whose mesh/URDF files a request may name by path (plan_grasps and
      filter_grasps); "" = the user's softhand data folder ($XDG_DATA_HOME/softhand, else
      ~/.local/share/softhand). Any ROS peer can send a request, so a path outside these folders
      (symlinks and '..' resolved) is an error reply and nothing is read.
  - name: box_order
    type: string
    default: outermost
    read_only: false
    units: ""
    description: >-
      Box order for candidate generation, outermost (paper), largest or tree; any other value is refused
      when set and at start-up (the node is not made: one line on stderr, exit status 2).
  - name: n_boxes
    type: integer
    default: 5
    range: [1, 32, 1]
    read_only: false
    units: ""
    description: Number of boxes (in box_order) used for candidates (paper 5).
  - name: samples_per_box
    type: integer
    default: 40
    range: [1, 500, 1]
    read_only: false
    units: ""
    description: Collision-free random variations per box (paper 40).
  - name: seed
    type: integer
    default: 0
    range: [0, 2147483647, 1]
    read_only: false
    units: ""
    description: Seed of the surface cloud and of the random variations (same seed, same candidates).
  - name: cloud_points
    type: integer
    default: 3000
    range: [100, 200000, 1]
    read_only: false
    units: ""
    description: Surface points sampled per object for the decomposition.
  - name: offset
    type: double
    default: 0.005
    range: [0.0, 0.05, 0.0]
    read_only: false
    units: m
    description: Distance of H outside the box face, measured from the box centre (paper 5 mm).
  - name: rotation_weight
    type: double
    default: 0.1
    range: [0.0, 10.0, 0.0]
    read_only: false
    units: ""
    description: Ranking weight of the rotation distance between a candidate and start.pose (rad / pi).
  - name: max_markers
    type: integer
    default: 200
    range: [0, 1000, 1]
    read_only: false
    units: ""
    description: Candidate frames drawn on /planner_markers.
  - name: grasp_db
    type: string
    default: ""
    read_only: false
    units: ""
    description: >-
      Grasp database file for filter_grasps; "" = $SOFTHAND_GRASP_DB, else
      $XDG_DATA_HOME/softhand/grasps.sqlite, else ~/.local/share/softhand/grasps.sqlite. Opened read-only
      per request. A path that is not an existing grasp database is refused when set and at start-up.
  - name: scene
    type: string
    default: shelf
    read_only: false
    units: ""
    description: >-
      Scene (softhand_sim.world.scenes table, shelf, basket or balls) whose fixture boxes filter_grasps checks
      against; any other name is refused when set and at start-up.
  - name: engine
    type: string
    default: pybullet
    read_only: true
    units: ""
    description: >-
      Whose trial labels filter_grasps serves, pybullet or mujoco (a database holds both engines' side
      by side, grasp_db build --engine); a grasp whose trial on another engine of the same database did
      not hold is disputed and comes after the others. Any other name is refused at start-up.
  - name: approach_distance
    type: double
    default: 0.1
    range: [0.0, 0.5, 0.0]
    read_only: false
    units: m
    description: >-
      Length of the straight approach along H's z filter_grasps checks in 1 cm steps (0 = the grasp
      only); in a scene with a slide (the shelf) the entry leg and slid top grasps are checked as well.
  - name: closed_sigma
    type: double
    default: 1.0
    range: [0.0, 1.0, 0.0]
    read_only: false
    units: ""
    description: >-
      Synergy of the closed hand filter_grasps checks (free closure, no object; 1 = fully closed as the
      paper, lower values spare the support surface under flat objects).
  - name: clearance
    type: double
    default: 0.0
    range: [-0.01, 0.05, 0.0]
    read_only: false
    units: m
    description: >-
      filter_grasps grows every fixture box by this much on each side; a negative value tolerates that much
      contact (the grasp trial accepts the open hand 2 mm into the support plane, so a grasp of an object
      lying on a shelf board needs about -0.003 there).
  - name: avoid_objects
    type: bool
    default: true
    read_only: false
    units: ""
    description: >-
      filter_grasps ranks first the grasps whose hand (open, closed, and along the approach) is also clear
      of the other objects of the scene topic (their MVBB boxes grown by object_clearance), then the ones
      that only push a neighbour aside (its boxes shrunk by 3 cm: never through it; the task's rehearsal
      tells); false = fixtures only, as the paper.
  - name: object_clearance
    type: double
    default: -0.01
    range: [-0.05, 0.05, 0.0]
    read_only: false
    units: m
    description: >-
      filter_grasps grows the neighbours' boxes by this much on each side (on top of clearance); the
      default -0.01 lets the compliant hand press 1 cm into a light neighbour, which gives way.
