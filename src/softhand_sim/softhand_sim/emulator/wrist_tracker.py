"""Where the palm servo is pulled, substep by substep: a minimum-jerk path of a given duration (the
trial's lift), or a goal tracked online with bounded speed and acceleration (a controller or a person
streaming targets). Plain lists and math: it runs every 1 ms substep."""

from __future__ import annotations

import math

from softhand_sim.poses import Pose, min_jerk, slerp


class WristTracker:
    """The wrist target (position, quaternion as lists). ``command`` starts a path or sets a tracked
    goal; ``advance(t)`` moves the target one substep and returns it (None when it holds still)."""

    def __init__(self, pose: Pose, speed: float, angular_speed: float, dt: float):
        self.speed, self.angular_speed = float(speed), float(angular_speed)
        # acceleration limits of the online tracker: full speed within about 0.1 s
        self.accel, self.angular_accel = 10.0 * self.speed, 10.0 * self.angular_speed
        self.dt = dt
        self.reset(pose.position.tolist(), pose.quaternion.tolist())

    def reset(self, position, quaternion) -> None:
        """Hold still at (position, quaternion): no path, no goal, at rest."""
        self.target = (list(position), list(quaternion))
        self._path = None
        self._goal = None
        self._vel, self._omega = [0.0, 0.0, 0.0], 0.0

    def pose(self) -> Pose:
        return Pose(list(self.target[0]), list(self.target[1]))

    def command(self, pose: Pose, duration: float | None, t: float) -> None:
        """A straight line to ``pose``: a min-jerk path of ``duration`` s from now (``t``), or, with
        duration None, a goal tracked online (a running path hands its velocity over)."""
        p0, q0 = list(self.target[0]), list(self.target[1])
        p1, q1 = pose.position.tolist(), pose.quaternion.tolist()
        if sum(a * b for a, b in zip(q0, q1)) < 0:
            q1 = [-x for x in q1]
        if duration is None:
            if self._path is not None:
                t0, dur, pa, pb, *_ = self._path
                x = min(1.0, (t - t0) / dur)
                ds = 30.0 * x * x * (1.0 - x) * (1.0 - x) / dur   # d/dt of the min-jerk profile
                self._vel = [ds * (b - a) for a, b in zip(pa, pb)]
                self._path = None
            self._goal = (p1, q1)
            return
        if not (math.isfinite(duration) and duration >= 0):
            raise ValueError(f'duration must be a finite number >= 0, got {duration}')
        half = math.acos(max(-1.0, min(1.0, sum(a * b for a, b in zip(q0, q1)))))
        self._goal = None
        self._vel, self._omega = [0.0, 0.0, 0.0], 0.0
        self._path = (t, max(float(duration), self.dt), p0, p1, q0, q1, half)

    def advance(self, t: float):
        """The target of the substep that ends at t + dt, or None when there is nothing to follow."""
        if self._path is not None:
            return self._along_path(t)
        if self._goal is not None:
            return self._track()
        return None

    def _along_path(self, t: float):
        t0, dur, p0, p1, q0, q1, half = self._path
        x = min(1.0, (t + self.dt - t0) / dur)
        s = min_jerk(x)
        self.target = ([a + s * (b - a) for a, b in zip(p0, p1)], slerp(q0, q1, s, half))
        if x >= 1.0:
            self._path = None
        return self.target

    def _track(self):
        """One substep toward the goal: speed limited, acceleration limited (a trapezoidal profile
        computed online), so the base never jumps and a moving goal is followed smoothly."""
        dt = self.dt
        (p, q), (g, qg) = self.target, self._goal
        d = [b - a for a, b in zip(p, g)]
        dist = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        v = self._vel
        if dist > 1e-7:
            speed = min(self.speed, math.sqrt(2.0 * self.accel * dist))
            dv = [speed * x / dist - y for x, y in zip(d, v)]
            n = math.sqrt(sum(x * x for x in dv))
            lim = self.accel * dt
            if n > lim:
                dv = [x * lim / n for x in dv]
            v = [x + y for x, y in zip(v, dv)]
            step = math.sqrt(sum(x * x for x in v)) * dt
            p = list(g) if step >= dist else [a + x * dt for a, x in zip(p, v)]
        else:
            p, v = list(g), [0.0, 0.0, 0.0]
        dot = max(-1.0, min(1.0, sum(a * b for a, b in zip(q, qg))))
        if dot < 0:
            qg, dot = [-x for x in qg], -dot
        half = math.acos(dot)
        angle = 2.0 * half
        w = self._omega
        if angle > 1e-7:
            w_des = min(self.angular_speed, math.sqrt(2.0 * self.angular_accel * angle))
            w += max(-self.angular_accel * dt, min(self.angular_accel * dt, w_des - w))
            q = list(qg) if w * dt >= angle else slerp(q, qg, w * dt / angle, half)
        else:
            q, w = list(qg), 0.0
        self._vel, self._omega = v, w
        self.target = (p, q)
        if dist <= 1e-7 and angle <= 1e-7:
            self._goal = None
        return self.target
