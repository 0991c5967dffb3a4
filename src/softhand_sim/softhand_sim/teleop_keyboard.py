"""teleop_keyboard: drive the simulated hand from a terminal, in the manner of teleop_twist_keyboard.

Keys are read from standard input (a terminal in cbreak mode, or any pipe: one character per key);
the layout is in softhand_sim.teleop_mapping (help printed at start). When standard input ends, the
node keeps running with the hand stopped.
"""

from __future__ import annotations

import os
import select
import sys
import threading
import time

import rclpy
from geometry_msgs.msg import TwistStamped
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import Float64

from softhand_sim.teleop_mapping import HELP, KeyboardTeleop, TeleopCommand


def _range(lo, hi, step=0.0):
    return [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=float(step))]


def fill_twist(msg: TwistStamped, cmd: TeleopCommand) -> TwistStamped:
    """Copy a TeleopCommand's twist into a TwistStamped (shared by both teleop nodes)."""
    (msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z) = cmd.linear
    (msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z) = cmd.angular
    return msg


class TeleopKeyboard(Node):
    """Keys -> wrist twist and synergy commands.

    Parameters: speed (m/s) and turn (rad/s), the starting linear and angular speeds; synergy_step,
    the synergy change per g/h key; frame_id of the twists ('world' or the hand's base link);
    repeat_rate (Hz) at which a non-zero twist is re-published; key_timeout (s) after which the
    hand stops when no key arrives (0 = never).
    Publishers: wrist_twist_command (geometry_msgs/TwistStamped), synergy_command (std_msgs/Float64).
    """

    def __init__(self):
        super().__init__('teleop_keyboard')
        self.declare_parameter('speed', 0.1, ParameterDescriptor(
            description='starting linear speed', floating_point_range=_range(0.005, 1.0), read_only=True))
        self.declare_parameter('turn', 0.5, ParameterDescriptor(
            description='starting angular speed', floating_point_range=_range(0.02, 3.0), read_only=True))
        self.declare_parameter('synergy_step', 0.1, ParameterDescriptor(
            description='synergy change per g/h key', floating_point_range=_range(0.01, 1.0), read_only=True))
        self.declare_parameter('frame_id', 'world', ParameterDescriptor(
            description="frame of the twists: 'world' or the hand's base link", read_only=True))
        self.declare_parameter('repeat_rate', 20.0, ParameterDescriptor(
            description='re-publish rate of a non-zero twist', floating_point_range=_range(1.0, 100.0),
            read_only=True))
        self.declare_parameter('key_timeout', 0.6, ParameterDescriptor(
            description='stop after this long without a key (0 = never)',
            floating_point_range=_range(0.0, 10.0), read_only=True))
        gp = self.get_parameter
        self.mapper = KeyboardTeleop(gp('speed').value, gp('turn').value, gp('synergy_step').value)
        self.frame_id = gp('frame_id').value
        self.key_timeout = gp('key_timeout').value
        self.twist_pub = self.create_publisher(TwistStamped, 'wrist_twist_command', 10)
        self.synergy_pub = self.create_publisher(Float64, 'synergy_command', 10)
        self._lock = threading.Lock()
        self._last_key = time.monotonic()
        self._command = TeleopCommand()
        self.create_timer(1.0 / gp('repeat_rate').value, self._on_timer)

    def handle_key(self, key: str) -> TeleopCommand:
        """Apply one key (thread-safe) and publish what it changed."""
        with self._lock:
            before = self.mapper.speed, self.mapper.turn
            cmd = self.mapper.press(key)
            self._command = cmd
            self._last_key = time.monotonic()
            if (self.mapper.speed, self.mapper.turn) != before:
                print(self.mapper.status(), file=sys.stderr, flush=True)
        if cmd.synergy is not None:
            self.synergy_pub.publish(Float64(data=float(cmd.synergy)))
        self._publish_twist(cmd)
        return cmd

    def _publish_twist(self, cmd: TeleopCommand) -> None:
        msg = TwistStamped()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.frame_id
        self.twist_pub.publish(fill_twist(msg, cmd))

    def _on_timer(self) -> None:
        with self._lock:
            cmd = self._command
            if cmd.is_zero_twist:
                return
            if self.key_timeout > 0.0 and time.monotonic() - self._last_key > self.key_timeout:
                cmd = self._command = self.mapper.press('')  # released: stop, once
        self._publish_twist(cmd)


def _read_keys(node: TeleopKeyboard, stop: threading.Event) -> None:
    """Read single characters from stdin until it ends or stop is set."""
    fd = sys.stdin.fileno()
    while not stop.is_set():
        ready, _, _ = select.select([fd], [], [], 0.1)
        if not ready:
            continue
        data = os.read(fd, 1)
        if not data:
            node.handle_key('')
            return
        key = data.decode(errors='ignore')
        if key == '\x03':  # Ctrl-C in raw terminals
            os.kill(os.getpid(), 2)
            return
        if key:
            node.handle_key(key)


def main(args=None):
    rclpy.init(args=args)
    node = TeleopKeyboard()
    stop = threading.Event()
    saved = None
    try:
        if sys.stdin is not None and sys.stdin.isatty():
            import termios
            import tty
            saved = termios.tcgetattr(sys.stdin)
            tty.setcbreak(sys.stdin.fileno())
        print(HELP + '\n' + node.mapper.status(), file=sys.stderr, flush=True)
        reader = threading.Thread(target=_read_keys, args=(node, stop), daemon=True)
        if sys.stdin is not None and not sys.stdin.closed:
            reader.start()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        stop.set()
        if saved is not None:
            import termios
            termios.tcsetattr(sys.stdin, termios.TCSADRAIN, saved)
        try:
            node._publish_twist(TeleopCommand())  # leave the hand stopped
        except Exception:  # noqa: BLE001 - the context may already be gone
            pass
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
