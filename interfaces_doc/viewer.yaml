node: viewer
package: softhand_sim
executable: viewer
description: >
  Serves the running graph live to Foxglove over WebSocket (foxglove-sdk's server, subprotocol
  foxglove.sdk.v1) - in Foxglove, Open connection -> Foxglove WebSocket -> ws://127.0.0.1:8765. Every
  topic of the graph is taken as the recorder takes it (raw CDR, the publishers' QoS) and served on a
  channel of its own (encoding cdr, the ROS 2 message definition as its ros2msg schema), with the
  run's TF tree computed from the hand's URDF - /tf_static and /tf (world -> palm -> every hand link,
  world -> each object) - so the 3D panel shows the hand's links and the objects moving, beside the
  joint states, contacts, camera and the task's state and score. A client that subscribes to a latched
  topic (robot_description, /tf_static, the task's state) gets its last message again. The objects'
  meshes are served by the server's asset handler (fetchAsset of the scene markers'
  package://softhand_sim/meshes/<file> URIs); nothing else is. Clients may publish (capability
  clientPublish, encoding cdr): each message goes onto the graph as it came, on the client's topic and
  type - Foxglove's teleop panel (geometry_msgs/Twist on cmd_vel) drives sim_node. `viewer:=true` adds
  it to a launch profile; `./softhand play FILE.mcap` beside it shows a recording.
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
  - name: host
    type: string
    default: 127.0.0.1
    read_only: true
    units: ""
    description: Address the WebSocket server listens on - 127.0.0.1 this machine only, 0.0.0.0 every interface.
  - name: port
    type: integer
    default: 8765
    range: [0, 65535, 1]
    read_only: true
    units: ""
    description: WebSocket port (Foxglove's default 8765); 0 or a port already taken = any free port, named in the log.
  - name: topics
    type: string
    default: ""
    read_only: true
    units: ""
    description: Comma-separated topics to serve; empty = every topic of the graph.
  - name: exclude
    type: string
    default: /parameter_events
    read_only: true
    units: ""
    description: Comma-separated topics never served (the graph's /tf and /tf_static too while tf is on - the viewer computes its own).
  - name: tf
    type: bool
    default: true
    read_only: true
    units: ""
    description: Serve /tf_static and /tf computed from robot_description, joint_states, wrist_pose, scene and object_poses.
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
    description: Time between takes of the messages waiting on the served topics (each keeps the time DDS received it as its log time).
notes: >
  Publishers appear only for what clients publish (a history of 10, reliable, volatile), so a viewer
  no client publishes to has none. Subscribing to camera/image_raw makes sim_node render frames (it renders only while someone
  subscribes); exclude it (exclude:=/parameter_events,/camera/image_raw,/camera/camera_info) to spare
  the simulator. Foxglove's 3D panel needs the robot description as its URDF source (a custom layer:
  URDF from topic /robot_description) to draw the hand's links on their TF frames.
