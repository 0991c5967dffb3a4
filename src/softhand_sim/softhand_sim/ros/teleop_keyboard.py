"""teleop_keyboard: drive the simulated hand from a terminal, in the manner of teleop_twist_keyboard.

Keys are read from standard input (a terminal in cbreak mode, or any pipe: one character per key);
the layout is in softhand_sim.teleop.mapping (help printed at start). When standard input ends, the
node keeps running with the hand stopped.
"""

from __future__ import annotations

import os
import select
import sys
import threading
import time

from geometry_msgs.msg import TwistStamped
from rclpy.node import Node
from std_msgs.msg import Float64

from softhand_sim.ros.common import descriptor, run_node
from softhand_sim.teleop.mapping import HELP, KeyboardTeleop, TeleopCommand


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
        p = self.declare_parameter
        p('speed', 0.1, descriptor('starting linear speed', 0.005, 1.0, read_only=True))
        p('turn', 0.5, descriptor('starting angular speed', 0.02, 3.0, read_only=True))
        p('synergy_step', 0.1, descriptor('synergy change per g/h key', 0.01, 1.0, read_only=True))
        p('frame_id', 'world', descriptor("frame of the twists: 'world' or the hand's base link",
                                          read_only=True))
        p('repeat_rate', 20.0, descriptor('re-publish rate of a non-zero twist', 1.0, 100.0, read_only=True))
        p('key_timeout', 0.6, descriptor('stop after this long without a key (0 = never)', 0.0, 10.0,
                                         read_only=True))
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


class _Terminal:
    """stdin in cbreak mode (a key at a time) while the node runs, restored at the end, and the thread
    that reads the keys."""

    def __init__(self):
        self.stop = threading.Event()
        self.saved = None

    def start(self, node: TeleopKeyboard) -> TeleopKeyboard:
        if sys.stdin is not None and sys.stdin.isatty():
            import termios
            import tty
            self.saved = termios.tcgetattr(sys.stdin)
            tty.setcbreak(sys.stdin.fileno())
        print(HELP + '\n' + node.mapper.status(), file=sys.stderr, flush=True)
        if sys.stdin is not None and not sys.stdin.closed:
            threading.Thread(target=_read_keys, args=(node, self.stop), daemon=True).start()
        return node

    def close(self, node: TeleopKeyboard) -> None:
        self.stop.set()
        if self.saved is not None:
            import termios
            termios.tcsetattr(sys.stdin, termios.TCSADRAIN, self.saved)
        try:
            node._publish_twist(TeleopCommand())  # leave the hand stopped
        except Exception:  # noqa: BLE001 - the context may already be gone
            pass


def main(args=None):
    terminal = _Terminal()
    return run_node(lambda: terminal.start(TeleopKeyboard()), args, close=terminal.close)


if __name__ == '__main__':
    main()
