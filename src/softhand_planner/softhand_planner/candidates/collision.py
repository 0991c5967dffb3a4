"""Collision checks with python-fcl: a hand's collision shapes against an object mesh or fixture boxes.

The hand is given as CollisionShape records in its base frame (``HandModel.collision_geometry(q)``,
open or closed); a target is a set of fcl objects in its own frame (an object mesh in the object
frame, or fixture boxes in the world frame). ``HandCollider.collides(T_target_base, target)`` asks
whether the hand with its base at ``T_target_base`` touches the target. Reused for the online
environment filter (hand vs shelf and box), no rclpy.
"""

from __future__ import annotations

import fcl
import numpy as np


class CollisionError(ValueError):
    """A shape kind fcl cannot build, or a malformed mesh or transform."""


def _transform(t: np.ndarray) -> fcl.Transform:
    t = np.asarray(t, dtype=float)
    if t.shape != (4, 4) or not np.all(np.isfinite(t)):
        raise CollisionError(f'a transform must be a finite 4x4 matrix, got shape {t.shape}')
    return fcl.Transform(t[:3, :3], t[:3, 3])


_SIZE_COUNT = {'box': 3, 'sphere': 1, 'capsule': 2, 'cylinder': 2}


def primitive_geometry(kind: str, size) -> fcl.CollisionGeometry:
    """fcl geometry of a primitive with the CollisionShape size conventions: box (x, y, z) full
    extents, sphere (r,), capsule and cylinder (r, length along local z; a capsule's length is its
    cylindrical section, the caps add r at each end)."""
    if not isinstance(kind, str) or kind not in _SIZE_COUNT:
        raise CollisionError(f'unknown shape kind {kind!r} (known: {", ".join(_SIZE_COUNT)})')
    try:
        size = tuple(float(s) for s in size)
    except (TypeError, ValueError) as exc:
        raise CollisionError(f'{kind} size must be numbers, got {size!r}') from exc
    if len(size) != _SIZE_COUNT[kind] or not all(np.isfinite(size)) or min(size) <= 0:
        raise CollisionError(f'{kind} size must be {_SIZE_COUNT[kind]} finite positive numbers, got {size}')
    if kind == 'box':
        return fcl.Box(*size)
    if kind == 'sphere':
        return fcl.Sphere(size[0])
    if kind == 'capsule':
        return fcl.Capsule(size[0], size[1])
    return fcl.Cylinder(size[0], size[1])


def mesh_geometry(vertices, faces) -> fcl.BVHModel:
    """An fcl OBB-tree of a triangle mesh (surface only: a shape wholly inside does not touch it)."""
    try:
        v = np.asarray(vertices, dtype=float)
        f = np.asarray(faces, dtype=np.int64)
    except (TypeError, ValueError) as exc:
        raise CollisionError(f'mesh vertices and faces must be numeric arrays: {exc}') from exc
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or not len(f):
        raise CollisionError('a mesh needs (n, 3) vertices and (m, 3) faces')
    if not np.all(np.isfinite(v)):
        raise CollisionError('mesh vertices are not finite')
    if f.min() < 0 or f.max() >= len(v):
        raise CollisionError(f'mesh faces index vertices 0..{len(v) - 1}, got {f.min()}..{f.max()}')
    bvh = fcl.BVHModel()
    bvh.beginModel(len(v), len(f))
    bvh.addSubModel(v, f)
    bvh.endModel()
    return bvh


class Target:
    """Static fcl objects in one frame: an object mesh, fixture boxes, or both."""

    def __init__(self):
        self.objects: list[fcl.CollisionObject] = []

    @classmethod
    def from_mesh(cls, mesh, T=None) -> Target:
        tgt = cls()
        tgt.add_mesh(mesh.vertices, mesh.faces, np.eye(4) if T is None else T)
        return tgt

    @classmethod
    def from_boxes(cls, boxes) -> Target:
        """boxes: iterable of (size (3,), T 4x4) in the target frame (e.g. scene fixtures in world)."""
        tgt = cls()
        for size, t in boxes:
            tgt.add_primitive('box', size, t)
        return tgt

    def add_mesh(self, vertices, faces, T) -> None:
        self.objects.append(fcl.CollisionObject(mesh_geometry(vertices, faces), _transform(T)))

    def add_primitive(self, kind, size, T) -> None:
        self.objects.append(fcl.CollisionObject(primitive_geometry(kind, size), _transform(T)))


class HandCollider:
    """A hand's collision shapes (in its base frame), posed and tested against targets."""

    def __init__(self, shapes):
        self.shapes = list(shapes)
        if not self.shapes:
            raise CollisionError('a hand needs at least one collision shape')
        self._geoms = [primitive_geometry(s.kind, s.size) for s in self.shapes]
        self._local = [np.asarray(s.T_base_shape, dtype=float) for s in self.shapes]
        self._objs = [fcl.CollisionObject(g, fcl.Transform()) for g in self._geoms]
        self._request = fcl.CollisionRequest()

    @classmethod
    def from_model(cls, hand_model, q: dict | None = None) -> HandCollider:
        return cls(hand_model.collision_geometry(q))

    def _place(self, T_target_base) -> None:
        base = np.asarray(T_target_base, dtype=float)
        if base.shape != (4, 4) or not np.all(np.isfinite(base)):
            raise CollisionError('the hand base pose must be a finite 4x4 matrix')
        for obj, local in zip(self._objs, self._local):
            t = base @ local
            obj.setTransform(fcl.Transform(t[:3, :3], t[:3, 3]))

    def collides(self, T_target_base, target: Target) -> bool:
        """True when any hand shape touches any target object (stops at the first contact)."""
        self._place(T_target_base)
        for h in self._objs:
            for o in target.objects:
                if fcl.collide(h, o, self._request, fcl.CollisionResult()):
                    return True
        return False

    def colliding_links(self, T_target_base, target: Target) -> list[str]:
        """Names of the links in contact (for messages and tests)."""
        self._place(T_target_base)
        out = []
        for shape, h in zip(self.shapes, self._objs):
            if any(fcl.collide(h, o, self._request, fcl.CollisionResult()) for o in target.objects):
                out.append(shape.link)
        return out
