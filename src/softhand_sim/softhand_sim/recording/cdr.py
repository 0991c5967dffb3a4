"""The fields TF is computed from, read straight out of serialized messages (no rclpy, no message objects).

A recorder turns every joint state, wrist pose and object-pose array into TF; deserializing them into
Python message objects (a Pose, Point and Quaternion object per pose) was most of its CPU time. These
readers take the CDR bytes as they came off the wire (little-endian XCDR1: a 4-byte encapsulation
header, then every primitive aligned to its size from the end of that header) and return numbers and
numpy arrays. A message of another layout (a big-endian sender, a truncated buffer) raises ValueError.
"""

from __future__ import annotations

import struct

import numpy as np

_ENCAPSULATION = (b'\x00\x01', b'\x00\x03')   # CDR_LE, PL_CDR_LE (the same layout for these types)


class _Reader:
    def __init__(self, data: bytes):
        if len(data) < 4 or bytes(data[:2]) not in _ENCAPSULATION:
            raise ValueError('not a little-endian CDR message')
        self.data, self.pos = memoryview(data), 4

    def _align(self, n: int) -> None:
        self.pos += -(self.pos - 4) % n

    def u32(self) -> int:
        self._align(4)
        if self.pos + 4 > len(self.data):
            raise ValueError('truncated message')
        (v,) = struct.unpack_from('<I', self.data, self.pos)
        self.pos += 4
        return v

    def string(self) -> str:
        n = self.u32()            # the length counts the terminating NUL
        if n == 0 or self.pos + n > len(self.data):
            raise ValueError('bad string length')
        s = bytes(self.data[self.pos:self.pos + n - 1]).decode()
        self.pos += n
        return s

    def doubles(self, n: int) -> np.ndarray:
        if n:
            self._align(8)
        end = self.pos + 8 * n
        if end > len(self.data):
            raise ValueError('truncated message')
        out = np.frombuffer(self.data, '<f8', n, self.pos).copy()
        self.pos = end
        return out

    def header(self) -> tuple:
        """(stamp in ns, frame_id) of a std_msgs/Header."""
        self._align(4)
        if self.pos + 8 > len(self.data):
            raise ValueError('truncated message')
        sec, nanosec = struct.unpack_from('<iI', self.data, self.pos)
        self.pos += 8
        return sec * 1_000_000_000 + nanosec, self.string()


def joint_state(data: bytes) -> tuple:
    """sensor_msgs/JointState: (stamp ns, names, positions)."""
    return JointStates()(data)


class JointStates:
    """joint_state for a stream of messages: a message whose names are byte for byte the last one's
    (a simulator's every message) reuses them instead of decoding every string again."""

    def __init__(self):
        self._names_at, self._names_bytes, self._names = -1, b'', []

    def __call__(self, data: bytes) -> tuple:
        r = _Reader(data)
        stamp, _ = r.header()
        start, n = r.pos, len(self._names_bytes)
        if start == self._names_at and r.data[start:start + n] == self._names_bytes:
            r.pos, names = start + n, self._names
        else:
            names = [r.string() for _ in range(r.u32())]
            self._names_at, self._names_bytes, self._names = start, bytes(r.data[start:r.pos]), names
        return stamp, names, r.doubles(r.u32())


def pose_stamped(data: bytes) -> tuple:
    """geometry_msgs/PoseStamped: (stamp ns, frame_id, x y z, qx qy qz qw)."""
    r = _Reader(data)
    stamp, frame = r.header()
    pose = r.doubles(7)
    return stamp, frame, pose[:3], pose[3:]


def pose_array(data: bytes) -> tuple:
    """geometry_msgs/PoseArray: (stamp ns, frame_id, (n, 7) array of x y z qx qy qz qw)."""
    r = _Reader(data)
    stamp, frame = r.header()
    n = r.u32()
    return stamp, frame, r.doubles(7 * n).reshape(n, 7)
