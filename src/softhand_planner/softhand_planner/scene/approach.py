"""How the hand comes to a grasp: one rule for the planner's scene filter and the task's motion (no rclpy).

The paper's approach (Sect. 7.2) is a straight line along z_H that ends at the grasp, ``distance`` long:
the pre-grasp sits that far back along -z_H. In a scene with a ``slide`` direction (the shelf: world +x,
into it) the hand also enters level along it from the ``entry`` plane (position . slide = entry, in
front of the shelf) to that pre-grasp, so the path from outside is checked and flown as one. Under the
shelf's top (30 cm above its floor) a grasp from above has no room for a pre-grasp 10 cm above it: a
grasp whose z_H is within 45 deg of straight down is *slid* in, level at ``drop`` above the grasp from
the entry plane (at least ``distance``), then straight down the last ``drop`` along z_H. A scene
without a slide keeps the paper's line alone.

``path`` gives the hand's poses from the first one to the grasp (what the task flies), ``offsets`` the
displacements from the grasp checked along that path every ``step`` (what the planner's filter checks),
so the two cannot disagree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from softhand_sim.poses import Pose

TOP_COS = math.cos(math.radians(45.0))   # z_H this close to world down: a grasp from above
SLIDE_DROP = 0.03                        # m, the last descent of a slid grasp (the thumb stands 15 mm
                                         # proud of the palm, over the object's top while sliding)


@dataclass(frozen=True)
class ApproachRule:
    """distance (m): the straight approach along z_H (and the least slide); drop (m): the final descent of
    a slid top grasp; slide: world direction into the scene's fixture (None: the paper's line only);
    entry: the plane position . slide = entry where the hand enters (m; None: no entry leg)."""

    distance: float = 0.10
    drop: float = SLIDE_DROP
    slide: tuple | None = None
    entry: float | None = None

    @classmethod
    def for_scene(cls, scene, distance: float = 0.10, drop: float = SLIDE_DROP) -> ApproachRule:
        """The rule of a softhand_sim Scene: its slide and entry (None for open scenes)."""
        return cls(distance, drop, scene.slide, scene.slide_entry)

    def __post_init__(self):
        for name in ('distance', 'drop'):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f'approach {name} must be in [0, 1] m, got {v!r}')
        if self.slide is not None:
            s = np.asarray(self.slide, dtype=float)
            if s.shape != (3,) or not np.all(np.isfinite(s)) or abs(s[2]) > 1e-9 or np.linalg.norm(s) < 1e-9:
                raise ValueError(f'approach slide must be a horizontal non-zero 3-vector, got {self.slide!r}')
            object.__setattr__(self, 'slide', tuple(float(v) for v in s / np.linalg.norm(s)))
        if self.entry is not None and not math.isfinite(self.entry):
            raise ValueError(f'approach entry must be finite, got {self.entry!r}')

    def slid(self, R) -> np.ndarray:
        """(N,) bool for rotations R (N, 3, 3) of H in the world: are these grasps slid in?"""
        R = np.asarray(R, dtype=float).reshape(-1, 3, 3)
        if self.slide is None:
            return np.zeros(len(R), dtype=bool)
        return -R[:, 2, 2] >= TOP_COS

    def waypoints(self, T_world_h) -> list:
        """Per grasp (T_world_h: (N, 4, 4) H in the world) the (k, 3) positions of its path, the first
        pose to the grasp (last); the orientation stays the grasp's all along."""
        T = np.asarray(T_world_h, dtype=float).reshape(-1, 4, 4)
        slid = self.slid(T[:, :3, :3])
        out = []
        for t, top in zip(T, slid):
            g, z = t[:3, 3], t[:3, 2]
            if top:
                above = g - self.drop * z
                s = np.asarray(self.slide)
                length = self.distance if self.entry is None else max(self.distance, above @ s - self.entry)
                out.append(np.array([above - length * s, above, g]))
                continue
            pre = g - self.distance * z
            pts = [pre, g]
            if self.slide is not None and self.entry is not None:
                s = np.asarray(self.slide)
                if pre @ s > self.entry:            # the pre-grasp is inside: enter level to it
                    pts.insert(0, pre - (pre @ s - self.entry) * s)
            out.append(np.array(pts))
        return out

    def path(self, grasp: Pose) -> list:
        """The hand's poses (H in the world) from the first one (outside, or the pre-grasp) to the grasp."""
        return [Pose(p, grasp.quaternion) for p in self.waypoints(grasp.matrix()[None])[0]]

    def retreat(self, grasp: Pose, up: float) -> list:
        """The poses that take the hand, raised ``up`` at the grasp, back out as it came: through the
        approach's poses raised as much, but a slid grasp level under the shelf's top."""
        path = self.path(grasp)
        if self.slid(grasp.rotation()[None])[0]:
            out = path[0].position.copy()
            out[2] = grasp.position[2] + up
            return [Pose(out, grasp.quaternion)]
        return [Pose(p.position + (0.0, 0.0, up), p.quaternion) for p in reversed(path[:-1])]

    def offsets(self, T_world_h, step: float = 0.01) -> np.ndarray:
        """(N, K, 3) world displacements from each grasp of the poses checked along its path: every
        ``step`` m back from the grasp through each leg (the grasp itself excluded; rows shorter than
        K repeat their last offset)."""
        if step <= 0:
            raise ValueError('approach step must be > 0')
        rows = []
        for pts in self.waypoints(T_world_h):
            rel = pts[::-1] - pts[-1]                 # from the grasp (0) back to the first pose
            row = []
            for a, b in zip(rel[:-1], rel[1:]):
                length = float(np.linalg.norm(b - a))
                row += [a + (b - a) * (d / length) for d in _ticks(length, step)]
            rows.append(row)
        width = max((len(r) for r in rows), default=0)
        out = np.zeros((len(rows), width, 3))
        for k, r in enumerate(rows):
            if r:
                out[k, :len(r)] = r
                out[k, len(r):] = r[-1]
        return out


def _ticks(length: float, step: float) -> list:
    """step, 2 step, ... up to and including length (0: none)."""
    n = int(math.floor(length / step + 1e-9))
    ticks = [k * step for k in range(1, n + 1)]
    if length - n * step > 1e-9:
        ticks.append(length)
    return ticks
