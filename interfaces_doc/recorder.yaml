node: recorder
package: softhand_sim
executable: recorder
description: >
  Records topics of the graph into one MCAP bag (rosbags' MCAP writer, rosbag2 format), as ros2 bag
  record does - each message as the wire carried it (a raw subscription's CDR bytes), log time = the
  time DDS received it. Topics are found by looking at the graph every discovery_period
  and subscribed with the QoS all their publishers offer (latched topics latched). The bag also
  carries the run's TF tree, computed from the hand's URDF as robot_state_publisher would (tf2_msgs
  has no wheel here; rosbags carries its definition) - /tf_static (the fixed joints, once the
  robot_description arrives) and /tf (world -> the palm link from each wrist_pose, parent -> child of
  every movable hand joint from each joint_states, world -> each object's centre-of-mass frame from
  each object_poses, named by the scene markers), stamped as the messages they come from. On Ctrl-C or
  SIGTERM the file is completed (index and summary) and moved into place.
  `./softhand record [TOPICS] --out FILE.mcap` starts it; `record:=FILE.mcap` adds it to a launch
  profile; `./softhand demo` records its run with it.
publishers: []
subscriptions:
  - name: /rosout
    type: rcl_interfaces/msg/Log
    qos: {reliability: reliable, durability: transient_local, depth: 1000}
    rate: any
    frame: ""
    units: ""
    description: >-
      Every topic of the graph (or of the topics parameter) is subscribed as it appears, with its
      publishers' reliability and durability and a history of 1000; alone in a graph that is /rosout
      (its own log). A publisher that comes later with a weaker QoS (volatile on a latched topic, best
      effort on a reliable one) is matched too: the subscription is made again with it, within 0.5 s.
      Topics whose type is not installed are named in a warning and left out.
services: []
parameters:
  - name: out
    type: string
    default: ""
    read_only: true
    units: ""
    description: The bag file (must end in .mcap and not exist); empty = $ROS_HOME/recordings/recording_<UTC time>.mcap (~/.ros/recordings).
  - name: topics
    type: string
    default: ""
    read_only: true
    units: ""
    description: Comma-separated topics to record; empty = every topic of the graph.
  - name: exclude
    type: string
    default: /parameter_events
    read_only: true
    units: ""
    description: Comma-separated topics never recorded (the graph's /tf and /tf_static too while tf is on - the bag has its own).
  - name: tf
    type: bool
    default: true
    read_only: true
    units: ""
    description: Write /tf_static and /tf computed from robot_description, joint_states, wrist_pose, scene and object_poses.
  - name: discovery_period
    type: double
    default: 0.1
    range: [0.01, 10.0, 0.0]
    read_only: true
    units: s (wall)
    description: Time between looks at the graph for new topics.
  - name: poll_period
    type: double
    default: 0.02
    range: [0.001, 1.0, 0.0]
    read_only: true
    units: s (wall)
    description: >-
      Time between takes of the messages waiting on the recorded topics (one thread takes them without
      an executor; each keeps the time DDS received it as its log time, so the period only bounds how
      late a message is written).
notes: >
  The TF frames are the URDF's link names (the root link is the palm, the frame of wrist_pose) and
  the object ids of the scene markers; world is sim_node's world frame. A bag opens with rosbags
  (rosbags.rosbag2.Reader, or softhand_sim.recording.bag.Bag), Foxglove, PlotJuggler and ros2 bag.
