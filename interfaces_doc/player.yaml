node: player
package: softhand_sim
executable: player
description: >
  Publishes a recorded MCAP bag again on its topics, as ros2 bag play does - each message as the
  recorder stored it (CDR bytes, published as a serialized message), in log-time order at the recorded
  pace times rate, with the recorded reliability and durability (latched topics latched again), so any
  node (the task, a viewer) runs against a recording. The recorded /clock goes out with the rest;
  a bag without one gets a /clock of its log time. Topics whose message type is not installed here
  (/tf and /tf_static: tf2_msgs has no wheel) are named in a warning and left out. Exits (status 0)
  when the bag has been played. `./softhand play FILE.mcap [--rate R] [--topics ...]` starts it.
publishers: []
subscriptions: []
services: []
parameters:
  - name: bag
    type: string
    default: ""
    read_only: true
    units: ""
    description: The bag file (.mcap) to play; empty = nothing to play (a warning; the node waits to be stopped). Its topics are published with a history of 1000, and /clock when the bag has none.
  - name: rate
    type: double
    default: 1.0
    range: [0.0, 1000.0, 0.0]
    read_only: true
    units: ""
    description: Playback speed - 1 the recorded pace, 2 twice as fast, 0 as fast as possible.
  - name: topics
    type: string
    default: ""
    read_only: true
    units: ""
    description: Comma-separated topics to play; empty = every recorded topic.
  - name: clock
    type: bool
    default: true
    read_only: true
    units: ""
    description: Publish /clock (best effort, the log time) before each message when the bag has no /clock of its own.
  - name: delay
    type: double
    default: 0.5
    range: [0.0, 60.0, 0.0]
    read_only: true
    units: s (wall)
    description: Wait before the first message, so subscribers are discovered.
  - name: wait_for_subscribers
    type: integer
    default: 0
    range: [0, 100, 1]
    read_only: true
    units: ""
    description: Before playing, wait (10 s at most) until every played topic has this many subscribers.
