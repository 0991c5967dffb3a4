node: teleop_joy
package: softhand_sim
executable: teleop_joy
description: >
  Maps sensor_msgs/Joy from any joystick driver to the same wrist twist and synergy commands as the
  keyboard, with configurable axes, scales, dead zone, a dead-man button, synergy buttons (integrated
  while held) or an analogue synergy trigger. Bad Joy messages (missing axes or buttons, non-finite
  values) read as zero with a throttled warning.
publishers:
  - name: /wrist_twist_command
    type: geometry_msgs/msg/TwistStamped
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: on every Joy message while moving, once when the sticks return to zero
    frame: frame_id (world)
    units: m/s, rad/s
    description: axes x scales (after the dead zone), zero unless the enable button is held (when one is set).
  - name: /synergy_command
    type: std_msgs/msg/Float64
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: when the synergy changes
    frame: ""
    units: 0 open .. 1 closed
    description: The synergy from the close/open buttons (synergy_rate per second while held) or the synergy axis.
subscriptions:
  - name: /joy
    type: sensor_msgs/msg/Joy
    qos: {reliability: reliable, durability: volatile, depth: 10}
    rate: the driver's rate
    frame: ""
    units: axes -1..1, buttons 0/1
    description: Joystick state; header stamps time the synergy buttons (receive time when unstamped).
parameters:
  - name: axes
    type: integer_array
    default: [1, 0, 4, -1, -1, 3]
    read_only: true
    units: ""
    description: Axis indices for linear x, y, z and angular x, y, z; -1 = unused.
  - name: scales
    type: double_array
    default: [0.2, 0.2, 0.2, 1.0, 1.0, 1.0]
    read_only: true
    units: m/s, rad/s per unit axis
    description: Twist per unit axis value; a negative scale flips the axis.
  - name: deadzone
    type: double
    default: 0.05
    range: [0.0, 0.95, 0.0]
    read_only: true
    units: ""
    description: Axis values with a smaller magnitude read 0.
  - name: enable_button
    type: integer
    default: -1
    range: [-1, 63, 1]
    read_only: true
    units: ""
    description: Dead-man button that must be held for motion; -1 = none.
  - name: close_button
    type: integer
    default: 0
    range: [-1, 63, 1]
    read_only: true
    units: ""
    description: Button closing the synergy while held.
  - name: open_button
    type: integer
    default: 1
    range: [-1, 63, 1]
    read_only: true
    units: ""
    description: Button opening the synergy while held.
  - name: synergy_axis
    type: integer
    default: -1
    range: [-1, 63, 1]
    read_only: true
    units: ""
    description: Analogue trigger axis mapped to the synergy (rest = open); -1 = none.
  - name: synergy_rate
    type: double
    default: 1.0
    range: [0.05, 20.0, 0.0]
    read_only: true
    units: 1/s
    description: Synergy change per second while a synergy button is held.
  - name: synergy_axis_rest
    type: double
    default: 1.0
    range: [-1.0, 1.0, 0.0]
    read_only: true
    units: ""
    description: Value of the synergy trigger at rest (= open), 1 or -1.
  - name: frame_id
    type: string
    default: world
    read_only: true
    units: ""
    description: Frame of the twists - world or the hand's base link.
  - name: axis_linear.x
    type: integer
    default: -2
    range: [-2, 63, 1]
    read_only: true
    units: ""
    description: >-
      teleop_twist_joy's name for the Joy axis of the linear x twist component: given, it replaces
      that entry of axes (and its scale_linear.x the entry of scales); -2 = not given.
  - name: scale_linear.x
    type: double
    default: 0.5
    read_only: true
    units: m/s
    description: >-
      teleop_twist_joy's name for the linear x scale, used only together with axis_linear.x
      (teleop_twist_joy's own default).
  - name: axis_linear.y
    type: integer
    default: -2
    range: [-2, 63, 1]
    read_only: true
    units: ""
    description: >-
      teleop_twist_joy's name for the Joy axis of the linear y twist component: given, it replaces
      that entry of axes (and its scale_linear.y the entry of scales); -2 = not given.
  - name: scale_linear.y
    type: double
    default: 0.0
    read_only: true
    units: m/s
    description: >-
      teleop_twist_joy's name for the linear y scale, used only together with axis_linear.y
      (teleop_twist_joy's own default).
  - name: axis_linear.z
    type: integer
    default: -2
    range: [-2, 63, 1]
    read_only: true
    units: ""
    description: >-
      teleop_twist_joy's name for the Joy axis of the linear z twist component: given, it replaces
      that entry of axes (and its scale_linear.z the entry of scales); -2 = not given.
  - name: scale_linear.z
    type: double
    default: 0.0
    read_only: true
    units: m/s
    description: >-
      teleop_twist_joy's name for the linear z scale, used only together with axis_linear.z
      (teleop_twist_joy's own default).
  - name: axis_angular.roll
    type: integer
    default: -2
    range: [-2, 63, 1]
    read_only: true
    units: ""
    description: >-
      teleop_twist_joy's name for the Joy axis of the angular roll twist component: given, it replaces
      that entry of axes (and its scale_angular.roll the entry of scales); -2 = not given.
  - name: scale_angular.roll
    type: double
    default: 0.0
    read_only: true
    units: rad/s
    description: >-
      teleop_twist_joy's name for the angular roll scale, used only together with axis_angular.roll
      (teleop_twist_joy's own default).
  - name: axis_angular.pitch
    type: integer
    default: -2
    range: [-2, 63, 1]
    read_only: true
    units: ""
    description: >-
      teleop_twist_joy's name for the Joy axis of the angular pitch twist component: given, it replaces
      that entry of axes (and its scale_angular.pitch the entry of scales); -2 = not given.
  - name: scale_angular.pitch
    type: double
    default: 0.0
    read_only: true
    units: rad/s
    description: >-
      teleop_twist_joy's name for the angular pitch scale, used only together with axis_angular.pitch
      (teleop_twist_joy's own default).
  - name: axis_angular.yaw
    type: integer
    default: -2
    range: [-2, 63, 1]
    read_only: true
    units: ""
    description: >-
      teleop_twist_joy's name for the Joy axis of the angular yaw twist component: given, it replaces
      that entry of axes (and its scale_angular.yaw the entry of scales); -2 = not given.
  - name: scale_angular.yaw
    type: double
    default: 0.5
    read_only: true
    units: rad/s
    description: >-
      teleop_twist_joy's name for the angular yaw scale, used only together with axis_angular.yaw
      (teleop_twist_joy's own default).
  - name: require_enable_button
    type: bool
    default: true
    read_only: true
    units: ""
    description: >-
      teleop_twist_joy's name: false turns the dead-man button off whatever enable_button says; true
      (the default) keeps enable_button's rule (-1 = none).
