"""Candidate hand poses from MVBBs (paper Sect. 6.2-6.3). Pure numpy + fcl, no rclpy.

A candidate is the pose of the grasp frame H in the object frame (position + quaternion x, y, z, w,
softhand_sim.poses). For a box: hand x along the box's longest side; hand z along the box axis at the
smallest angle to the approach direction (or, when that is the longest axis, to the vector from the box
centre to the object centroid); y = z x x. H sits ``offset`` (5 mm) outside the face, measured from the
box centre (not the point mean, a 2016 fault), and a mirrored pose faces the opposite side. Variations
translate by x_t along and rotate by alpha_t about the box's longest axis (through its centre): first
the collision-free range of each (scanned at 1 mm and 1 deg), then uniform random draws inside it until
``samples_per_box`` collision-free poses are found.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from softhand_planner import mvbb
from softhand_planner.collision import HandCollider, Target
from softhand_sim.poses import Pose

ALPHA_MAX = math.radians(40.0)   # the 2015 tools' rotation range
X_STEP = 0.001                   # m, range scan step
ALPHA_STEP = math.radians(1.0)


class GraspPoseError(ValueError):
    """Bad planner input (no boxes, a malformed approach vector, bad counts)."""


@dataclass(frozen=True)
class Candidate:
    """A grasp: ``pose`` of H in the object frame, the box it came from, a score in (0, 1] (higher first)."""

    pose: Pose
    box_index: int
    score: float
    x_t: float = 0.0
    alpha_t: float = 0.0
    mirrored: bool = False


def _unit(v, what) -> np.ndarray:
    v = np.asarray(v, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) < 1e-9:
        raise GraspPoseError(f'{what} must be a finite non-zero 3-vector, got {v.tolist()}')
    return v / np.linalg.norm(v)


def box_frames(box: mvbb.Box, centroid, approach, offset: float = 0.005) -> list[np.ndarray]:
    """The nominal and the mirrored T_O_H (4x4) of a box (Sect. 6.2 steps 1-3)."""
    approach = _unit(approach, 'approach')
    axes, ext = box.axes, box.extents
    lo = box.longest
    x = axes[:, lo]
    align = np.abs(axes.T @ approach)
    k = int(np.argmax(align))
    ref = approach
    if k == lo:
        # the fallback: the axis closest to the box-centre -> object-centroid direction
        v = np.asarray(centroid, dtype=float) - box.center
        others = [a for a in range(3) if a != lo]
        if np.linalg.norm(v) > 1e-6 and max(abs(axes[:, a] @ v) for a in others) > 1e-9:
            ref = v / np.linalg.norm(v)
        k = max(others, key=lambda a: (abs(axes[:, a] @ ref), -a))
    z = axes[:, k] * (1.0 if axes[:, k] @ ref >= 0 else -1.0)
    frames = []
    for zz in (z, -z):
        t = np.eye(4)
        t[:3, 0], t[:3, 1], t[:3, 2] = x, np.cross(zz, x), zz
        t[:3, 3] = box.center - (ext[k] / 2 + offset) * zz
        frames.append(t)
    return frames


def vary(T0: np.ndarray, box: mvbb.Box, x_t: float, alpha_t: float) -> np.ndarray:
    """T0 translated by x_t along and rotated by alpha_t about the box's longest axis (through its centre)."""
    a = box.axes[:, box.longest]
    c, s = math.cos(alpha_t), math.sin(alpha_t)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    r = np.eye(3) + s * k + (1 - c) * (k @ k)       # Rodrigues
    t = np.eye(4)
    t[:3, :3] = r @ T0[:3, :3]
    t[:3, 3] = box.center + r @ (T0[:3, 3] - box.center) + x_t * a
    return t


class PoseChecker:
    """Collision test of H poses in the object frame: the open hand against the object mesh."""

    def __init__(self, hand_model, mesh, q: dict | None = None):
        self.collider = HandCollider.from_model(hand_model, q)
        self.target = Target.from_mesh(mesh)
        self.T_grasp_base = np.linalg.inv(np.asarray(hand_model.T_base_grasp, dtype=float))
        self.checks = 0

    def free(self, T_O_H: np.ndarray) -> bool:
        self.checks += 1
        return not self.collider.collides(T_O_H @ self.T_grasp_base, self.target)


def free_range(checker: PoseChecker, T0, box: mvbb.Box):
    """((x_lo, x_hi), (a_lo, a_hi)) spanned by the collision-free scan values, or None if none is free."""
    half = box.extents[box.longest] / 2
    xs = np.arange(-half, half + 1e-12, X_STEP)
    al = np.arange(-ALPHA_MAX, ALPHA_MAX + 1e-12, ALPHA_STEP)
    fx = [x for x in xs if checker.free(vary(T0, box, x, 0.0))]
    fa = [a for a in al if checker.free(vary(T0, box, 0.0, a))]
    if not fx and not fa:
        return None
    xr = (min(fx), max(fx)) if fx else (0.0, 0.0)
    ar = (min(fa), max(fa)) if fa else (0.0, 0.0)
    return xr, ar


def _score(rank: int, x_t: float, alpha_t: float, half: float) -> float:
    """Outer boxes first, then poses near the box's middle and nominal orientation."""
    return float(math.exp(-(x_t / max(half, 1e-6)) ** 2 - (alpha_t / ALPHA_MAX) ** 2) / (1 + rank))


def candidates(obj, hand_model, *, n_boxes: int = 5, samples_per_box: int = 40, seed: int = 0,
               offset: float = 0.005, approach=None, n_points: int = 3000, mvbb_options: dict | None = None,
               boxes: list | None = None, points=None, max_attempts_factor: int = 20,
               stats: dict | None = None) -> list[Candidate]:
    """Up to n_boxes x samples_per_box collision-free candidates for obj, best first.

    obj: an ObjectSpec (``mesh``, ``surface_points``, ``rest_pose``). approach: the hand's approach
    direction in the object frame; default world -z at the object's rest pose (from above).
    boxes/points: reuse a decomposition (then points are the cloud it was made from).
    stats (optional dict) receives draws, free draws and checks.
    """
    if int(n_boxes) < 1 or int(samples_per_box) < 1:
        raise GraspPoseError('n_boxes and samples_per_box must be >= 1')
    if not (0.0 <= offset < 0.1):
        raise GraspPoseError(f'offset must be in [0, 0.1) m, got {offset!r}')
    if points is None:
        points = obj.surface_points(n_points, seed=seed)
    if boxes is None:
        boxes = mvbb.decompose(points, **(mvbb_options or {}))
    if not boxes:
        raise GraspPoseError('no boxes to plan on')
    if approach is None:
        approach = obj.rest_pose().rotation().T @ np.array([0.0, 0.0, -1.0])
    centroid = np.asarray(points, dtype=float).mean(0)
    checker = PoseChecker(hand_model, obj.mesh)
    rng = np.random.default_rng(seed)
    out: list[Candidate] = []
    draws = free_draws = 0
    for rank, box in enumerate(boxes[:int(n_boxes)]):
        half = box.extents[box.longest] / 2
        sides = []
        for mirrored, T0 in enumerate(box_frames(box, centroid, approach, offset)):
            rngs = free_range(checker, T0, box)
            if rngs is not None:
                sides.append((bool(mirrored), T0, rngs))
        if not sides:
            continue
        found: list[Candidate] = []
        for mirrored, T0, _ in sides:           # the nominal poses first, when free
            if len(found) < samples_per_box and checker.free(T0):
                found.append(Candidate(Pose.from_matrix(T0), rank, _score(rank, 0, 0, half), 0.0, 0.0,
                                       mirrored))
        attempts = 0
        while len(found) < samples_per_box and attempts < max_attempts_factor * samples_per_box:
            attempts += 1
            mirrored, T0, (xr, ar) = sides[int(rng.integers(len(sides)))]
            x_t, a_t = float(rng.uniform(*xr)), float(rng.uniform(*ar))
            draws += 1
            T = vary(T0, box, x_t, a_t)
            if checker.free(T):
                free_draws += 1
                found.append(Candidate(Pose.from_matrix(T), rank, _score(rank, x_t, a_t, half), x_t, a_t,
                                       mirrored))
        out.extend(found)
    if stats is not None:
        stats.update(draws=draws, free_draws=free_draws, checks=checker.checks, boxes=len(boxes))
    order = np.argsort([-c.score for c in out], kind='stable')
    return [out[i] for i in order]
