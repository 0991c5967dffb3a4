"""The recorder's CDR readers give what rclpy's deserialization gives, for the wire bytes of real
messages, and refuse a truncated or foreign buffer."""

import math

import numpy as np
import pytest
from geometry_msgs.msg import Pose, PoseArray, PoseStamped
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from softhand_sim.recording import cdr


def _header(msg, frame):
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1234, 567_890_123
    msg.header.frame_id = frame


@pytest.mark.parametrize('frame', ['', 'w', 'world', 'a_longer_frame'])   # every string padding
def test_the_readers_match_rclpy(frame):
    js = JointState(name=['a', 'bb', 'ccc', 'soft_hand_synergy_joint'], position=[0.1, -2.5, math.pi, 1.0],
                    velocity=[1.0] * 4)
    _header(js, frame)
    stamp, names, q = cdr.joint_state(serialize_message(js))
    assert (stamp, names) == (1234_567_890_123, list(js.name)) and q.tolist() == list(js.position)
    ps = PoseStamped()
    _header(ps, frame)
    ps.pose.position.x, ps.pose.position.z, ps.pose.orientation.w = 0.5, -1e-9, 0.25
    stamp, got_frame, p, o = cdr.pose_stamped(serialize_message(ps))
    assert (stamp, got_frame, p.tolist(), o.tolist()) == (1234_567_890_123, frame, [0.5, 0.0, -1e-9],
                                                         [0.0, 0.0, 0.0, 0.25])
    pa = PoseArray(poses=[Pose() for _ in range(3)])
    _header(pa, frame)
    for k, pose in enumerate(pa.poses):
        pose.position.y, pose.orientation.z = float(k), -float(k)
    stamp, got_frame, poses = cdr.pose_array(serialize_message(pa))
    assert got_frame == frame and poses.shape == (3, 7)
    assert np.array_equal(poses[:, 1], [0.0, 1.0, 2.0]) and np.array_equal(poses[:, 5], [0.0, -1.0, -2.0])
    assert cdr.pose_array(serialize_message(PoseArray()))[2].shape == (0, 7)


def test_a_truncated_or_foreign_buffer_is_refused():
    data = serialize_message(JointState(name=['a'], position=[1.0]))
    with pytest.raises(ValueError):
        cdr.joint_state(data[:30])                   # cut inside the positions
    with pytest.raises(ValueError):
        cdr.joint_state(b'\x00\x00' + data[2:])      # big-endian CDR


def test_a_stream_reuses_names_only_when_they_are_the_same_bytes():
    read = cdr.JointStates()
    a = JointState(name=['a', 'b'], position=[1.0, 2.0])
    b = JointState(name=['a', 'c'], position=[3.0, 4.0])
    got = [read(serialize_message(m)) for m in (a, a, b, a)]
    assert [g[1] for g in got] == [['a', 'b'], ['a', 'b'], ['a', 'c'], ['a', 'b']]
    assert [g[2].tolist() for g in got] == [[1.0, 2.0], [1.0, 2.0], [3.0, 4.0], [1.0, 2.0]]
