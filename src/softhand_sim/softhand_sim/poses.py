"""The one pose convention of the project.

A pose is a position (x, y, z) in metres and a unit quaternion (x, y, z, w), the order of
geometry_msgs/Quaternion and of pybullet. Poses are expressed in a named frame (the object frame for
database grasps, ``world`` in the simulator). Homogeneous 4x4 matrices are used for composition.
Pure numpy: no rclpy, no pybullet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


class PoseError(ValueError):
    """A malformed pose: non-finite numbers, a zero quaternion, a wrong shape."""


def normalize_quaternion(q, tol: float = 1e-6) -> np.ndarray:
    """Return q / |q| as float array (x, y, z, w); raise PoseError for NaN or near-zero q."""
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.shape != (4,):
        raise PoseError(f'quaternion must have 4 components (x, y, z, w), got {q.shape[0]}')
    if not np.all(np.isfinite(q)):
        raise PoseError(f'quaternion has non-finite components: {q.tolist()}')
    n = float(np.linalg.norm(q))
    if n < tol:
        raise PoseError('quaternion has zero norm')
    return q / n


def quat_to_matrix(q) -> np.ndarray:
    """3x3 rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = normalize_quaternion(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(m) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a 3x3 rotation matrix, with w >= 0 (a unique sign)."""
    m = np.asarray(m, dtype=float)[:3, :3]
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def min_jerk(s: float) -> float:
    """Min-jerk time scaling 10 s^3 - 15 s^4 + 6 s^5 of s clamped to [0, 1] (zero velocity and
    acceleration at both ends): the wrist's paths in the emulator and the task's motions and ramps."""
    s = min(1.0, max(0.0, s))
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def slerp(q0, q1, s: float, half: float | None = None):
    """Spherical interpolation of unit quaternions (x, y, z, w): q0 at s = 0, q1 at s = 1. Plain math,
    for the wrist's 1 ms substeps. half: the half-angle acos(q0 . q1) when the caller has it (q1 then
    already on q0's side); None: computed here, the short way round. At a half-angle under 1e-9 rad the
    result is q1 itself."""
    if half is None:
        d = sum(a * b for a, b in zip(q0, q1))
        if d < 0.0:
            q1, d = [-x for x in q1], -d
        half = math.acos(min(1.0, d))
    if half < 1e-9:
        return q1
    so = math.sin(half)
    a, b = math.sin((1.0 - s) * half) / so, math.sin(s * half) / so
    q = [a * x + b * y for x, y in zip(q0, q1)]
    n = math.sqrt(sum(x * x for x in q))
    return [x / n for x in q]


def rotation_angle(qa, qb) -> float:
    """Angle in radians of the relative rotation between two quaternions (0..pi)."""
    d = abs(float(np.dot(normalize_quaternion(qa), normalize_quaternion(qb))))
    return 2.0 * float(np.arccos(min(1.0, d)))


@dataclass(frozen=True)
class Pose:
    """A rigid transform: position (m) and unit quaternion (x, y, z, w)."""

    position: np.ndarray
    quaternion: np.ndarray

    def __init__(self, position=(0.0, 0.0, 0.0), quaternion=(0.0, 0.0, 0.0, 1.0)):
        p = np.asarray(position, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise PoseError(f'position must be 3 finite numbers, got {np.asarray(position).tolist()}')
        object.__setattr__(self, 'position', p)
        object.__setattr__(self, 'quaternion', normalize_quaternion(quaternion))

    @classmethod
    def from_matrix(cls, t) -> Pose:
        t = np.asarray(t, dtype=float)
        return cls(t[:3, 3], matrix_to_quat(t[:3, :3]))

    def matrix(self) -> np.ndarray:
        t = np.eye(4)
        t[:3, :3] = quat_to_matrix(self.quaternion)
        t[:3, 3] = self.position
        return t

    def rotation(self) -> np.ndarray:
        return quat_to_matrix(self.quaternion)

    def __mul__(self, other: Pose) -> Pose:
        """Composition: (a * b) maps b's frame into a's parent frame."""
        return Pose.from_matrix(self.matrix() @ other.matrix())

    def inverse(self) -> Pose:
        r = self.rotation()
        return Pose(-r.T @ self.position, matrix_to_quat(r.T))

    def transform_points(self, points) -> np.ndarray:
        pts = np.asarray(points, dtype=float)
        return pts @ self.rotation().T + self.position

    def as_list(self) -> list:
        """[x, y, z, qx, qy, qz, qw]: the row layout of the grasp database."""
        return [*map(float, self.position), *map(float, self.quaternion)]

    @classmethod
    def from_list(cls, values) -> Pose:
        v = list(values)
        if len(v) != 7:
            raise PoseError(f'a pose list has 7 numbers (x y z qx qy qz qw), got {len(v)}')
        return cls(v[:3], v[3:])

    def __repr__(self) -> str:
        p = ', '.join(f'{x:.4f}' for x in self.position)
        q = ', '.join(f'{x:.4f}' for x in self.quaternion)
        return f'Pose(position=({p}), quaternion=({q}))'
