node: teleop_keyboard
package: softhand_sim
executable: teleop_keyboard
description: >
  Drive the simulated hand from a terminal in the manner of teleop_twist_keyboard - u i o / j k l /
  m , . move and turn, shift strafes, t/b up/down, q/z w/x e/c scale the speeds, any other key stops -
  plus a/d roll, r/f pitch, g/h close/open the synergy by one step and G/H fully. Keys come from
  standard input (a terminal in cbreak mode, or a pipe, one character per key); when it ends the node
  keeps running with the hand stopped.
publishers:
  - name: /wrist_twist_command
    type: geometry_msgs/msg/TwistStamped
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: on every key, and repeat_rate while moving
    frame: frame_id (world)
    units: m/s, rad/s
    description: The wrist velocity of the current key; a zero twist once when the hand stops (a key other than a motion key, or key_timeout without keys).
  - name: /synergy_command
    type: std_msgs/msg/Float64
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: on g, h, G, H
    frame: ""
    units: 0 open .. 1 closed
    description: The synergy after the key, clamped to [0, 1].
parameters:
  - name: speed
    type: double
    default: 0.1
    range: [0.005, 1.0, 0.0]
    read_only: true
    units: m/s
    description: Starting linear speed (q/z and w/x scale it, clamped to 0.005..1.0).
  - name: turn
    type: double
    default: 0.5
    range: [0.02, 3.0, 0.0]
    read_only: true
    units: rad/s
    description: Starting angular speed (q/z and e/c scale it, clamped to 0.02..3.0).
  - name: synergy_step
    type: double
    default: 0.1
    range: [0.01, 1.0, 0.0]
    read_only: true
    units: ""
    description: Synergy change per g/h key.
  - name: frame_id
    type: string
    default: world
    read_only: true
    units: ""
    description: Frame of the twists - world, or the hand's base link (palm_link) for hand-relative driving.
  - name: repeat_rate
    type: double
    default: 20.0
    range: [1.0, 100.0, 0.0]
    read_only: true
    units: Hz
    description: Re-publish rate of a non-zero twist (sim_node stops a twist after its twist_timeout).
  - name: key_timeout
    type: double
    default: 0.6
    range: [0.0, 10.0, 0.0]
    read_only: true
    units: s
    description: Stop the hand after this long without a key (bridges a terminal's key-repeat delay); 0 = never.
