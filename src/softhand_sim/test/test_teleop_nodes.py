"""teleop_keyboard (keys piped into its stdin) and teleop_joy (sensor_msgs/Joy) as separate processes,
checked over DDS."""

import os
import pathlib
import subprocess
import sys
import time

import pytest
import rclpy
from geometry_msgs.msg import TwistStamped
from sensor_msgs.msg import Joy
from std_msgs.msg import Float64

from softhand_sim.ros.domain import stop_process

PKG = pathlib.Path(__file__).resolve().parents[1]

pytestmark = [pytest.mark.ros]


def _start(module, *params, stdin=subprocess.DEVNULL):
    env = os.environ.copy()
    env['PYTHONPATH'] = os.pathsep.join([str(PKG), env.get('PYTHONPATH', '')])
    cmd = [sys.executable, '-m', module]
    if params:
        cmd += ['--ros-args'] + [a for p in params for a in ('-p', p)]
    return subprocess.Popen(cmd, env=env, stdin=stdin, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


@pytest.fixture
def ros():
    context = rclpy.context.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('teleop_probe', context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    got = {'twist': [], 'synergy': []}
    node.create_subscription(TwistStamped, '/wrist_twist_command', got['twist'].append, 50)
    node.create_subscription(Float64, '/synergy_command', got['synergy'].append, 50)

    def wait(pred, timeout, what):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return
            executor.spin_once(timeout_sec=0.05)
        raise TimeoutError(f'timed out waiting for {what}')

    yield node, got, wait
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def test_keyboard_node_publishes_twists_and_synergy(ros):
    node, got, wait = ros
    proc = _start('softhand_sim.ros.teleop_keyboard', 'speed:=0.2', 'key_timeout:=0.3', stdin=subprocess.PIPE)
    try:
        wait(lambda: node.count_publishers('/wrist_twist_command') > 0 and
             node.count_publishers('/synergy_command') > 0, 20, 'the keyboard node')
        time.sleep(0.5)  # let the node's publishers match ours
        proc.stdin.write(b'i')
        proc.stdin.flush()
        wait(lambda: any(m.twist.linear.x > 0.19 for m in got['twist']), 10, 'a forward twist')
        m = next(m for m in got['twist'] if m.twist.linear.x > 0.19)
        assert m.header.frame_id == 'world' and m.twist.linear.x == pytest.approx(0.2)
        # it repeats while the key is held, then stops after key_timeout
        wait(lambda: got['twist'][-1].twist.linear.x == 0.0, 5, 'the stop after key_timeout')
        n = len(got['twist'])
        assert n >= 3
        proc.stdin.write(b'ggG')
        proc.stdin.flush()
        wait(lambda: len(got['synergy']) >= 3, 10, 'synergy commands')
        assert [round(m.data, 6) for m in got['synergy'][:3]] == [0.1, 0.2, 1.0]
        proc.stdin.write(b'H')
        proc.stdin.close()   # end of input: the node keeps running, the hand stopped
        wait(lambda: len(got['synergy']) >= 4, 10, 'the open command')
        assert got['synergy'][3].data == 0.0
        time.sleep(0.5)
        assert proc.poll() is None
    finally:
        stop_process(proc)


def test_joy_node_maps_configured_axes(ros):
    node, got, wait = ros
    proc = _start('softhand_sim.ros.teleop_joy', 'axes:=[0, -1, -1, -1, -1, 2]',
                  'scales:=[0.5, 0.0, 0.0, 0.0, 0.0, -1.0]', 'close_button:=3', 'synergy_rate:=2.0')
    pub = node.create_publisher(Joy, '/joy', 10)
    try:
        wait(lambda: pub.get_subscription_count() > 0 and node.count_publishers('/synergy_command') > 0, 20,
             'the joy node')
        time.sleep(0.5)
        t = 100.0
        for _ in range(6):
            msg = Joy(axes=[0.8, 0.0, 0.5], buttons=[0, 0, 0, 1])
            msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), int((t % 1) * 1e9)
            pub.publish(msg)
            t += 0.1
            time.sleep(0.05)
        wait(lambda: len(got['twist']) >= 1 and len(got['synergy']) >= 3, 10, 'mapped commands')
        tw = got['twist'][-1].twist
        assert tw.linear.x == pytest.approx(0.4) and tw.angular.z == pytest.approx(-0.5)
        assert tw.linear.y == 0.0 and tw.angular.x == 0.0
        # button 3 held: +2/s over the 0.1 s stamps
        assert [round(m.data, 3) for m in got['synergy'][:3]] == [0.2, 0.4, 0.6]
        # a broken Joy message (too few axes, NaN) reads as zero and does not stop the node
        pub.publish(Joy(axes=[float('nan')], buttons=[]))
        wait(lambda: got['twist'][-1].twist.linear.x == 0.0, 10, 'the zero twist')
        time.sleep(0.3)
        assert proc.poll() is None
    finally:
        stop_process(proc)
    assert b'bad Joy message' in proc.stderr.read()


def test_joy_node_reads_teleop_twist_joy_parameter_names(ros):
    node, got, wait = ros
    proc = _start('softhand_sim.ros.teleop_joy', 'axis_linear.x:=2', 'scale_linear.x:=0.25',
                  'axis_angular.yaw:=0', 'enable_button:=1', 'require_enable_button:=true')
    pub = node.create_publisher(Joy, '/joy', 10)
    try:
        wait(lambda: pub.get_subscription_count() > 0, 20, 'the joy node')
        time.sleep(0.5)
        pub.publish(Joy(axes=[0.4, 0.0, -0.8], buttons=[0, 0]))     # dead-man released: no motion
        time.sleep(0.3)
        assert not got['twist']
        for _ in range(3):
            pub.publish(Joy(axes=[0.4, 0.0, -0.8], buttons=[0, 1]))
            time.sleep(0.05)
        wait(lambda: len(got['twist']) >= 1, 10, 'a twist')
        tw = got['twist'][-1].twist
        assert tw.linear.x == pytest.approx(-0.2) and tw.angular.z == pytest.approx(0.2)   # yaw 0.5 x 0.4
    finally:
        stop_process(proc)
