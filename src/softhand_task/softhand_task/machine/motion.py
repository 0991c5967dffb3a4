"""The hand's motion in the shelf task: min-jerk paths of H through waypoints (position lerp, quaternion
slerp) on a motion clock that advances with sim time but at most ``max_motion_step`` per update, so a
starved task moves slower, never in jumps; the synergy ramps; and the pose helpers of the phases."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from softhand_sim.hand.model import axis_angle_matrix
from softhand_sim.poses import Pose, matrix_to_quat, min_jerk, rotation_angle, slerp
from softhand_task.machine.task_types import TaskConfig


def ramp(a: float, b: float, s: float) -> float:
    """From a to b along the min-jerk scaling of s in [0, 1] (the synergy opening and closing)."""
    return a + (b - a) * min_jerk(s)


def interpolate(a: Pose, b: Pose, s: float) -> Pose:
    return Pose((1.0 - s) * a.position + s * b.position, slerp(a.quaternion, b.quaternion, s))


def palm_down(p: Pose) -> np.ndarray:
    """p's orientation turned by the smallest rotation that points its z (the palm normal) at the floor."""
    r = p.rotation()
    z = r[:, 2]
    target = np.array([0.0, 0.0, -1.0])
    axis = np.cross(z, target)
    s, c = float(np.linalg.norm(axis)), float(z @ target)
    if s < 1e-9:
        if c > 0:
            return p.quaternion
        return matrix_to_quat(axis_angle_matrix(r[:, 0], math.pi) @ r)   # palm up: half a turn about x_H
    return matrix_to_quat(axis_angle_matrix(axis / s, math.atan2(s, c)) @ r)


def translated(p: Pose, offset) -> Pose:
    return Pose(p.position + np.asarray(offset, dtype=float), p.quaternion)


@dataclass
class Segment:
    start: Pose
    goal: Pose
    duration: float


class Path:
    """Straight segments through waypoints, min-jerk on each, on the motion clock."""

    def __init__(self, start: Pose, waypoints, cfg: TaskConfig):
        self.segments = []
        prev = start
        for goal, nominal in waypoints:
            dist = float(np.linalg.norm(goal.position - prev.position))
            ang = rotation_angle(prev.quaternion, goal.quaternion)
            self.segments.append(Segment(prev, goal, max(nominal, dist / cfg.v_max, ang / cfg.w_max)))
            prev = goal
        self.goal = prev
        self.duration = sum(s.duration for s in self.segments)

    def at(self, tau: float) -> Pose:
        for seg in self.segments:
            if tau < seg.duration:
                return interpolate(seg.start, seg.goal, min_jerk(tau / seg.duration))
            tau -= seg.duration
        return self.goal


class Motion:
    """What the machine commands: the H target, followed along a Path on the motion clock, and the
    synergy (None: not commanded yet). ``restart`` at every transition, ``tick`` and ``follow`` at every
    update."""

    def __init__(self, cfg: TaskConfig):
        self.cfg = cfg                # v_max, w_max, max_motion_step, reach_tol, reach_angle, settle_timeout
        self.clock = 0.0              # motion clock of the state
        self.path: Path | None = None
        self.target: Pose | None = None
        self.sigma: float | None = None
        self._end_t: float | None = None   # sim time the current path's motion clock ended

    def restart(self, palm: Pose | None, waypoints) -> None:
        """A new state: the clock from 0 and a path through ``waypoints`` ((pose, nominal s) pairs) from
        the target (or from the palm before the first target); no waypoints: no path."""
        self.clock = 0.0
        self._end_t = None
        start = self.target if self.target is not None else palm
        self.path = Path(start, waypoints, self.cfg) if waypoints and start is not None else None

    def tick(self, dt: float) -> None:
        self.clock += min(max(dt, 0.0), self.cfg.max_motion_step)

    def follow(self) -> None:
        """The target at the motion clock (held where it is without a path)."""
        target = self.path.at(self.clock) if self.path is not None else self.target
        if target is not None:
            self.target = target

    def opening_from(self, leg: int) -> float:
        """Motion-clock time at which leg ``leg`` of the path starts."""
        segs = self.path.segments if self.path is not None else []
        return sum(seg.duration for seg in segs[:leg])

    def arrived(self, obs) -> tuple[bool, bool]:
        """(finished, reached): the path is over and the palm is at its end, or the settle time ran out."""
        if self.path is None:
            return True, True
        if self.clock < self.path.duration:
            return False, False
        goal = self.path.goal
        if obs.palm is not None:
            close = (float(np.linalg.norm(obs.palm.position - goal.position)) <= self.cfg.reach_tol
                     and rotation_angle(obs.palm.quaternion, goal.quaternion) <= self.cfg.reach_angle)
        else:
            close = True
        if close:
            return True, True
        # the settle time counts from the path's end (sim time may run ahead of the motion clock)
        if self._end_t is None:
            self._end_t = obs.t
        return obs.t - self._end_t >= self.cfg.settle_timeout, False
