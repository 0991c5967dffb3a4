"""The TF tree of a run, computed from the hand's URDF as robot_state_publisher would: ``/tf_static``
for the fixed joints, ``/tf`` for world -> palm (the wrist pose), palm -> every hand link (the joint
states through each joint's origin and axis) and world -> each object (its pose). Messages are
rosbags' tf2_msgs/msg/TFMessage (tf2_msgs has no Python wheel here; rosbags carries its definition).
No rclpy.
"""

from __future__ import annotations

import struct

import numpy as np

from softhand_sim.hand.model import HandModel
from softhand_sim.poses import matrix_to_quat

TF_TYPE = 'tf2_msgs/msg/TFMessage'


class HandTfTree:
    """The transforms of one hand model; ``joints`` are its movable joints in kinematic order.

    A revolute joint's child frame is origin * Rot(axis, q), a prismatic one's origin * Trans(axis q)
    (URDF's joint convention); joints missing from a joint state stand at 0."""

    def __init__(self, model: HandModel, types, world_frame: str = 'world'):
        self.model, self.types, self.world_frame = model, types, world_frame
        self.base_frame = model.base_link
        joints = model.kinematic_joints
        self.fixed = [j for j in joints if j.type == 'fixed']
        moving = [j for j in joints if j.type != 'fixed']
        self.joints = [j.name for j in moving]
        self._index = {n: k for k, n in enumerate(self.joints)}
        self._frames = [(j.parent, j.child) for j in moving]
        self._origin_xyz = np.array([j.T_origin[:3, 3] for j in moving]).reshape(-1, 3)
        self._origin_rot = np.array([j.T_origin[:3, :3] for j in moving]).reshape(-1, 3, 3)
        self._origin_quat = np.array([matrix_to_quat(r) for r in self._origin_rot]).reshape(-1, 4)
        self._axis = np.array([j.axis for j in moving]).reshape(-1, 3)
        self._prismatic = np.array([j.type == 'prismatic' for j in moving], dtype=bool)
        self._any_prismatic = bool(self._prismatic.any())
        self._named = (None, None, None)    # (the joint names last given, their indices, their places)
        self._joint_layout = None

    @classmethod
    def from_description(cls, urdf_text: str, types, world_frame: str = 'world') -> HandTfTree:
        return cls(HandModel('robot_description.urdf', text=urdf_text), types, world_frame)

    def static_message(self, stamp_ns: int = 0):
        """/tf_static: the fixed joints, parent -> child at the joint origin."""
        return self._message(stamp_ns, [(j.parent, j.child, j.T_origin[:3, 3],
                                         matrix_to_quat(j.T_origin[:3, :3])) for j in self.fixed])

    def joint_message(self, stamp_ns: int, names, positions):
        """/tf of a joint state: parent -> child of every movable joint."""
        xyz, quat = self.joint_transforms(names, positions)
        return self._message(stamp_ns, [(p, ch, xyz[k], quat[k]) for k, (p, ch) in enumerate(self._frames)])

    def joint_cdr(self, stamp_ns: int, names, positions) -> bytes:
        """joint_message as CDR bytes, written into a fixed layout (the same bytes, a tenth the time)."""
        if self._joint_layout is None:
            self._joint_layout = TfLayout(self.types, self._frames)
        return self._joint_layout.encode(stamp_ns, *self.joint_transforms(names, positions))

    def joint_transforms(self, names, positions) -> tuple:
        """(translations (n, 3), quaternions (n, 4) xyzw) of the movable joints' child frames in their
        parents' frames."""
        q = self._configuration(names, positions)
        half = 0.5 * (np.where(self._prismatic, 0.0, q) if self._any_prismatic else q)
        turn = np.empty((len(q), 4))
        turn[:, :3] = self._axis * np.sin(half)[:, None]
        turn[:, 3] = np.cos(half)                                      # x, y, z, w
        quat = _quat_mul(self._origin_quat, turn)
        if not self._any_prismatic:
            return self._origin_xyz, quat
        xyz = self._origin_xyz + np.einsum('kij,kj->ki', self._origin_rot,
                                           self._axis * np.where(self._prismatic, q, 0.0)[:, None])
        return xyz, quat

    def _configuration(self, names, positions) -> np.ndarray:
        """The movable joints' values in kinematic order (0 for joints not named); a joint state's
        order is kept from one message to the next, so its index map is computed once."""
        if names != self._named[0]:
            index = [self._index.get(n, -1) for n in names]
            self._named = (list(names), np.array([i for i in index if i >= 0], dtype=int),
                           np.array([k for k, i in enumerate(index) if i >= 0], dtype=int))
        _, to, frm = self._named
        q = np.zeros(len(self.joints))
        q[to] = np.asarray(positions, dtype=float)[frm]
        return q

    def _message(self, stamp_ns: int, transforms):
        return tf_message(self.types, stamp_ns, transforms)


def tf_message(types, stamp_ns: int, transforms):
    """A rosbags TFMessage of (parent, child, translation, quaternion xyzw) transforms, all stamped
    stamp_ns."""
    T = types.types
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    stamp = T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec)
    Header, Stamped = T['std_msgs/msg/Header'], T['geometry_msgs/msg/TransformStamped']
    Transform, Vector3, Quaternion = (T['geometry_msgs/msg/Transform'], T['geometry_msgs/msg/Vector3'],
                                      T['geometry_msgs/msg/Quaternion'])
    out = [Stamped(header=Header(stamp=stamp, frame_id=parent), child_frame_id=child,
                   transform=Transform(translation=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                                       rotation=Quaternion(x=float(r[0]), y=float(r[1]), z=float(r[2]),
                                                           w=float(r[3]))))
           for parent, child, p, r in transforms]
    return T[TF_TYPE](transforms=out)


class PoseTf:
    """/tf of world poses (the wrist, the objects): parent -> each child, as CDR bytes (a layout per
    set of frames)."""

    def __init__(self, types):
        self.types = types
        self._layouts: dict = {}

    def message(self, stamp_ns: int, parent: str, children, positions, quaternions):
        return tf_message(self.types, stamp_ns, [(parent, ch, p, q)
                                                 for ch, p, q in zip(children, positions, quaternions)])

    def cdr(self, stamp_ns: int, parent: str, children, positions, quaternions) -> bytes:
        frames = tuple((parent, ch) for ch in children)
        layout = self._layouts.get(frames)
        if layout is None:
            layout = self._layouts[frames] = TfLayout(self.types, frames)
        return layout.encode(stamp_ns, positions, quaternions)


class TfLayout:
    """The CDR bytes of a TFMessage whose frames stay the same: rosbags serializes it once, then each
    message writes its stamp and its seven numbers per transform in place. Where they lie is found by
    serializing marker values (numbers no frame name can spell)."""

    def __init__(self, types, frames):
        n = len(frames)
        marks = np.arange(n * 7, dtype='<f8').reshape(n, 7) + 1.0e300
        secs = [0x7E000000 + k for k in range(n)]
        msg = tf_message(types, 0, [(p, ch, marks[k, :3], marks[k, 3:]) for k, (p, ch) in enumerate(frames)])
        Time, Header = types.types['builtin_interfaces/msg/Time'], types.types['std_msgs/msg/Header']
        for k, tr in enumerate(msg.transforms):
            tr.header = Header(stamp=Time(sec=secs[k], nanosec=0), frame_id=tr.header.frame_id)
        self.template = bytes(types.serialize_cdr(msg, TF_TYPE))
        values, stamps, at = [], [], 0
        for k in range(n):
            s = self.template.index(struct.pack('<i', secs[k]), at)
            v = self.template.index(marks[k].tobytes(), s)
            stamps.append(s)
            values.append(v)
            at = v + 56
        self._stamp_bytes = (np.array(stamps)[:, None] + np.arange(8)).ravel()
        self._value_bytes = (np.array(values, dtype=int)[:, None] + np.arange(56)).ravel()
        self.n = n

    def encode(self, stamp_ns: int, translations, quaternions) -> bytes:
        buf = np.frombuffer(self.template, dtype=np.uint8).copy()
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        buf[self._stamp_bytes] = np.frombuffer(struct.pack('<iI', sec, nsec) * self.n, np.uint8)
        vals = np.empty((self.n, 7), dtype='<f8')
        vals[:, :3] = translations
        vals[:, 3:] = quaternions
        buf[self._value_bytes] = vals.view(np.uint8).reshape(-1)
        return buf.tobytes()


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamilton products a * b of (n, 4) quaternions in x, y, z, w order."""
    ax, ay, az, aw = a.T
    bx, by, bz, bw = b.T
    return np.column_stack([aw * bx + ax * bw + ay * bz - az * by,
                            aw * by - ax * bz + ay * bw + az * bx,
                            aw * bz + ax * by - ay * bx + az * bw,
                            aw * bw - ax * bx - ay * by - az * bz])
