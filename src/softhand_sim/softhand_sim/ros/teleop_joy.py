"""teleop_joy: sensor_msgs/Joy -> wrist twist and synergy commands, with configurable axes and buttons,
so any joystick driver (joy_linux, a web gamepad bridge, a recorded bag) can drive the hand."""

from __future__ import annotations

from geometry_msgs.msg import TwistStamped
from rclpy.node import Node
from sensor_msgs.msg import Joy
from std_msgs.msg import Float64

from softhand_sim.ros.common import descriptor, run_node, stamp_ns
from softhand_sim.ros.teleop_keyboard import fill_twist
from softhand_sim.teleop.mapping import (
    NOT_GIVEN,
    TWIST_JOY_COMPONENTS,
    TWIST_JOY_DEFAULT_SCALES,
    JoyConfig,
    JoyTeleop,
    with_twist_joy_names,
)


class TeleopJoy(Node):
    """Joy -> commands (mapping in softhand_sim.teleop.mapping.JoyTeleop).

    Parameters: axes (6 indices: linear x y z, angular x y z; -1 unused), scales (6: m/s or rad/s per
    unit axis, negative flips), deadzone, enable_button (dead-man, -1 none), close_button, open_button,
    synergy_rate (1/s while a synergy button is held), synergy_axis (-1 none), synergy_axis_rest
    (+1 or -1: the trigger's value at rest = open), frame_id of the twists; and teleop_twist_joy's
    names, so its YAML files work here: axis_linear.x/y/z and axis_angular.roll/pitch/yaw (an index
    replaces the one in axes; -2 = not given), scale_linear.* and scale_angular.* (with their axis),
    require_enable_button (false: no dead-man button).
    Subscriptions: joy (sensor_msgs/Joy).
    Publishers: wrist_twist_command (geometry_msgs/TwistStamped), synergy_command (std_msgs/Float64).
    """

    def __init__(self):
        super().__init__('teleop_joy')
        self._declare_parameters()
        self.mapper = JoyTeleop(self._config())
        self.frame_id = self.get_parameter('frame_id').value
        self._last_stamp = None
        self._was_zero = True
        self.twist_pub = self.create_publisher(TwistStamped, 'wrist_twist_command', 10)
        self.synergy_pub = self.create_publisher(Float64, 'synergy_command', 10)
        self.create_subscription(Joy, 'joy', self._on_joy, 10)

    def _declare_parameters(self) -> None:
        d = JoyConfig()
        p = self.declare_parameter
        p('axes', list(d.axes), descriptor('axis indices for linear x y z, angular x y z (-1 = unused)',
                                           read_only=True))
        p('scales', list(d.scales), descriptor('twist per unit axis value (m/s, rad/s); negative flips the '
                                               'axis', read_only=True))
        p('deadzone', d.deadzone, descriptor('axis values below this read 0', 0.0, 0.95, read_only=True))
        for name, value, text in (('enable_button', d.enable_button, 'dead-man button, -1 = none'),
                                  ('close_button', d.close_button, 'button closing the synergy'),
                                  ('open_button', d.open_button, 'button opening the synergy'),
                                  ('synergy_axis', d.synergy_axis, 'synergy trigger axis, -1 = none')):
            p(name, value, descriptor(text, -1, 63, integer=True, read_only=True))
        p('synergy_rate', d.synergy_rate, descriptor('synergy change per second while a button is held',
                                                     0.05, 20.0, read_only=True))
        p('synergy_axis_rest', d.synergy_axis_rest, descriptor(
            'value of the synergy trigger at rest (= open): 1 or -1', -1.0, 1.0, read_only=True))
        p('frame_id', 'world', descriptor("frame of the twists: 'world' or the hand's base link",
                                          read_only=True))
        for k, (kind, comp) in enumerate(TWIST_JOY_COMPONENTS):
            p(f'axis_{kind}.{comp}', NOT_GIVEN, descriptor(
                f'teleop_twist_joy name: the axis of {kind} {comp}, replacing its entry in axes (-2 = not '
                'given)', NOT_GIVEN, 63, integer=True, read_only=True))
            p(f'scale_{kind}.{comp}', TWIST_JOY_DEFAULT_SCALES[k], descriptor(
                f'teleop_twist_joy name: the scale of {kind} {comp}, used with axis_{kind}.{comp}',
                read_only=True))
        p('require_enable_button', True, descriptor(
            'teleop_twist_joy name: false = no dead-man button whatever enable_button says', read_only=True))

    def _config(self) -> JoyConfig:
        gp = self.get_parameter
        config = JoyConfig(axes=tuple(gp('axes').value), scales=tuple(float(s) for s in gp('scales').value),
                           deadzone=gp('deadzone').value, enable_button=gp('enable_button').value,
                           close_button=gp('close_button').value, open_button=gp('open_button').value,
                           synergy_rate=gp('synergy_rate').value, synergy_axis=gp('synergy_axis').value,
                           synergy_axis_rest=gp('synergy_axis_rest').value)
        names = [f'{w}_{kind}.{comp}' for kind, comp in TWIST_JOY_COMPONENTS for w in ('axis', 'scale')]
        return with_twist_joy_names(config, {n: gp(n).value for n in names},
                                    gp('require_enable_button').value)

    def _on_joy(self, msg: Joy) -> None:
        stamp = stamp_ns(msg.header.stamp) * 1e-9
        if stamp == 0.0:  # drivers that do not stamp: the receive time
            stamp = self.get_clock().now().nanoseconds * 1e-9
        dt = 0.0 if self._last_stamp is None else stamp - self._last_stamp
        self._last_stamp = stamp
        cmd = self.mapper.update(list(msg.axes), list(msg.buttons), dt)
        if self.mapper.problems:
            self.get_logger().warning('bad Joy message: ' + '; '.join(self.mapper.problems),
                                      throttle_duration_sec=2.0)
        if cmd.synergy is not None:
            self.synergy_pub.publish(Float64(data=float(cmd.synergy)))
        if cmd.is_zero_twist and self._was_zero:
            return  # the hand is already stopped: no stream of zeros
        self._was_zero = cmd.is_zero_twist
        out = TwistStamped()
        out.header.stamp = self.get_clock().now().to_msg()
        out.header.frame_id = self.frame_id
        self.twist_pub.publish(fill_twist(out, cmd))


def main(args=None):
    return run_node(TeleopJoy, args)


if __name__ == '__main__':
    main()
