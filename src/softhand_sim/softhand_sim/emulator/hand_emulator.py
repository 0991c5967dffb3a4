"""The generic compliant underactuated hand emulator on pybullet (paper Sect. 5.2).

One outer control step (10 ms) = 10 physics substeps of 1 ms. The controller's commands (synergy sigma,
wrist pose) arrive once per outer step; at every substep the emulator re-reads the state and evaluates
its torque law (synergy_emulation.md, "One emulator update"):

    tau_c = J^T f_c                (contact torques on the underactuated joints, from pybullet contacts)
    f     = clamp(A tau_c + B s)   (eq. 4, tendon tension, 0 <= f <= tendon_force_max)
    tau   = R^T f - E (q - q_rest) + G(q) - soft limit springs          (eqs. 6, 8)

(the spring target q_rest + E^-1 R^T f is clamped just inside the joint limits, so no torque is held
against pybullet's hard stops: that chattered and exploded)

Underactuated joints are torque driven; the matched half of each rolling pair gets its partner's torque
and is coupled to it by a JOINT_GEAR constraint, so for a pair tau_c is the mean of the contact torques
about its two axes (the pair's generalised force per half). The synergy joint (the virtual wire) is a
rate-limited position servo whose angle is sigma; the palm is servoed every substep (a PID wrench on the
floating base, as the 2016 floating-base PD) along a minimum-jerk path or an online-tracked goal.
All pybullet calls go through ``softhand_sim.engine.physics``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from softhand_sim.emulator.wrist_tracker import WristTracker
from softhand_sim.engine import physics
from softhand_sim.hand.model import HandModel, load_hand_model
from softhand_sim.poses import Pose

# substeps (1 ms) a joint may stay at pybullet's speed clamp before the state counts as blown up: 50 ms
# (in the shelf a pinched fingertip hit the clamp for a few substeps and recovered; a blow-up stays)
SATURATED_SUBSTEPS = 50


class SimulationExploded(RuntimeError):
    """The physics blew up: non-finite state or joint speeds at pybullet's cap."""


@dataclass(frozen=True)
class Contact:
    link: str
    other_body: int
    position: tuple
    normal: tuple          # world, pointing from the other body toward the hand link
    normal_force: float    # N
    friction_force: tuple  # world friction force on the hand link, N


class HandEmulator:
    """A compliant underactuated hand in a pybullet client.

    Parameters: client_id, model (HandModel or URDF path / hand name), base_pose (palm link frame);
    keywords: contact_feedback (True), gravity_compensation (True), friction ({link: mu}, default the
    model's), synergy_speed (sigma units/s of the tendon servo, 2.0), limit_margin (rad, 0.01: the
    spring target q_rest + E^-1 R^T f is clamped this far inside the joint limits) and limit_stiffness
    (N m/rad, 1.0: the soft joint-limit spring beyond that), tendon_force_max (default the model's
    cap; None in the model = no cap), wrist_speed (m/s, 0.25) and wrist_angular_speed (rad/s, 1.5) for
    paths without an explicit duration, base_servo ('force': a PID wrench on the floating palm, the
    default; 'constraint': a JOINT_FIXED constraint moved every substep along the path, 8-12 % slower
    grasps here and a trembling box hold at 35 solver iterations: docs/hand_model.md),
    R_of_q (callable q_u -> R, n_a x n_u: a configuration-dependent transmission, re-evaluated with
    A, B every substep; default the model's constant R), geometry_refresh (substeps, 5: the joint axes
    and points that map contact wrenches to tau_c are re-read every this many substeps and on a new
    contact link, and the gravity torques G(q) every this many substeps; the contact wrenches, the
    joint state and the rest of the law are evaluated every substep; 1 = everything every substep),
    base_force_limit (N) and base_torque_limit (N m): bounds of the palm servo's feedback wrench, as
    an arm's force limits (default physics.BASE_FORCE_LIMIT / BASE_TORQUE_LIMIT, above what trials use),
    hand_pair_filter (True: pairs of hand links are masked out of the broadphase, ~7 % faster grasps;
    self-collision is off either way).
    """

    physics_dt = physics.PHYSICS_DT
    substeps = 10
    control_dt = physics.PHYSICS_DT * 10

    def __init__(self, client_id: int, model, base_pose: Pose | None = None, *, contact_feedback: bool = True,
                 gravity_compensation: bool = True, friction: dict | None = None, synergy_speed: float = 2.0,
                 limit_margin: float = 0.01, limit_stiffness: float = 1.0, tendon_force_max=None,
                 wrist_speed: float = 0.25, wrist_angular_speed: float = 1.5, base_servo: str = 'force',
                 R_of_q=None, geometry_refresh: int = 5, base_force_limit: float = physics.BASE_FORCE_LIMIT,
                 base_torque_limit: float = physics.BASE_TORQUE_LIMIT, hand_pair_filter: bool = True):
        if not isinstance(model, HandModel):
            model = load_hand_model(model)
        self.model = model
        self.cid = client_id
        self.contact_feedback = bool(contact_feedback)
        self.gravity_compensation = bool(gravity_compensation)
        if not (synergy_speed > 0 and wrist_speed > 0 and wrist_angular_speed > 0):
            raise ValueError('synergy_speed, wrist_speed and wrist_angular_speed must be > 0')
        self.synergy_speed = float(synergy_speed)
        self.wrist_speed, self.wrist_angular_speed = float(wrist_speed), float(wrist_angular_speed)
        base_pose = base_pose or Pose()
        self.hand = physics.HandBody(client_id, model, base_pose, friction, base_servo,
                                     force_limit=base_force_limit, torque_limit=base_torque_limit,
                                     hand_pair_filter=hand_pair_filter)
        self.body_id = self.hand.body
        h = self.hand
        self._movable = list(h.movable)
        self._names = [self._joint_name(i) for i in self._movable]
        pos = {i: k for k, i in enumerate(self._movable)}
        self._u_pos = [pos[h.joint_index[n]] for n in model.underactuated]
        self._m_pos = [pos[h.joint_index[n]] for n in model.matched]
        self._a_pos = [pos[h.joint_index[n]] for n in model.actuated]
        self._drive_idx = [h.joint_index[n] for n in model.underactuated + model.matched]
        self._u_idx = self._drive_idx[:len(model.underactuated)]
        self._drive_pos = self._u_pos + self._m_pos
        self._drive_from_u = list(range(len(model.underactuated))) + [int(k) for k in model.m_to_u]
        # synergy law, constant R: plain-Python rows for the per-substep maths (tiny fixed-size arrays)
        syn = model.synergy
        if R_of_q is not None:
            from softhand_sim.hand.synergy import AdaptiveSynergy
            syn = AdaptiveSynergy(model.R, model.E, model.q_rest, model.sigma_scaling, model.sigma_offset,
                                  model.effort_scaling, R_of_q=R_of_q)
        self._syn = syn
        self._R_of_q = R_of_q
        mats = syn.matrices()
        self._n_a, self._n_u = syn.n_a, syn.n_u
        self._A = mats.A.tolist()
        self._B = mats.B.tolist()
        self._Rt = model.R.T.tolist()
        self._E = np.diag(model.E).tolist()
        self._q_rest = model.q_rest.tolist()
        self._s_off = syn.sigma_offset.tolist()
        cap = model.tendon_force_max if tendon_force_max is None else np.broadcast_to(
            np.asarray(tendon_force_max, dtype=float), (self._n_a,))
        self._f_max = [math.inf] * self._n_a if cap is None else [float(x) for x in cap]
        if not (limit_margin >= 0 and limit_stiffness >= 0):
            raise ValueError('limit_margin and limit_stiffness must be >= 0')
        self._k_lim = float(limit_stiffness)
        # the tendon cannot drive a joint into its stop: the spring's target q_rest + E^-1 R^T f is
        # clamped limit_margin inside the limits (never excluding the rest pose), and a soft spring
        # limit_stiffness acts beyond; no torque is ever held against pybullet's hard limits
        self._zone_lo = [min(lo + limit_margin, r) for lo, r in zip(model.lower_u, self._q_rest)]
        self._zone_hi = [max(hi - limit_margin, r) for hi, r in zip(model.upper_u, self._q_rest)]
        if not (isinstance(geometry_refresh, int) and geometry_refresh >= 1):
            raise ValueError(f'geometry_refresh must be an int >= 1 (substeps), got {geometry_refresh!r}')
        self.geometry_refresh = geometry_refresh
        self._build_contact_tables()
        # per tau_c axis and synergy, the law's coefficient A[a][k] w (constant R; R(q) forms tau_c)
        self._axis_coef = [[row[k] * w for k, _, _, _, w in self._axes] for row in self._A]
        self._sigma_cmd = [0.0] * self._n_a
        self._t = 0.0
        self.wrist = WristTracker(base_pose, self.wrist_speed, self.wrist_angular_speed, self.physics_dt)
        self._last_contacts = ()
        self._per_link, self._tau_c = {}, None
        self._g, self._g_age = None, 0
        self._f = [0.0] * self._n_a
        self._tau = [0.0] * len(self._drive_idx)
        self._q = [0.0] * len(self._movable)
        self._dq = [0.0] * len(self._movable)
        self._saturated = 0           # consecutive substeps with a joint at pybullet's speed clamp
        # wall (perf_counter) and CPU (process_time) seconds: physics_* around each stepSimulation,
        # total_* around each control step (the substeps' emulator work, physics and loop); the machine
        # is shared, CPU time is the figure that depends least on other processes
        self.step_timing = {'steps': 0, 'physics_s': 0.0, 'total_s': 0.0, 'physics_cpu_s': 0.0,
                            'total_cpu_s': 0.0}
        self.reset_state()

    def _joint_name(self, index: int) -> str:
        return next(n for n, i in self.hand.joint_index.items() if i == index)

    def _build_contact_tables(self) -> None:
        """For every hand link, the axes between it and the base that feed tau_c.

        tau_c[k] = sum_axes w * axis . ((p - o) x F), w = 1 for a single joint. A rolling pair (matched
        half m, then underactuated half u, parallel axes, no collision shape on the link between) acts as
        one axis through the midpoint of the two joint points: (tau_m + tau_u) / 2 = a . (M - o_mid x F);
        its frame is the link between the halves, so one frame serves both (fewer link-frame reads)."""
        m, h = self.model, self.hand
        axes = []     # (u index k, link index of the frame, axis in that frame, point in that frame, weight)
        for k, u in enumerate(m.underactuated):
            ju = m.joints[u]
            partners = [mm for mm, uu in m.matched_to.items() if uu == u]
            if len(partners) == 1:
                jm = m.joints[partners[0]]
                a_m = jm.axis
                a_u_in_m = ju.T_origin[:3, :3] @ ju.axis
                between = m.links[jm.child]
                if jm.child == ju.parent and np.allclose(a_m, a_u_in_m, atol=1e-9) and not between.shapes:
                    mid = (0.5 * ju.T_origin[:3, 3]).tolist()
                    axes.append((k, h.joint_index[partners[0]], a_m.tolist(), mid, 1.0))
                    continue
            w = 1.0 / (1 + len(partners))
            for j in [u] + partners:
                axes.append((k, h.joint_index[j], m.joints[j].axis.tolist(), [0.0, 0.0, 0.0], w))
        # fast path: the axis a signed unit vector and the point on the frame's x axis (both hands here)
        self._axis_fast = []
        for _, _, axis, point, _ in axes:
            nz = [i for i, v in enumerate(axis) if v != 0.0]
            unit = len(nz) == 1 and abs(abs(axis[nz[0]]) - 1.0) < 1e-12
            on_x = point[1] == 0.0 and point[2] == 0.0
            self._axis_fast.append((nz[0], axis[nz[0]], point[0]) if unit and on_x else None)
        self._axes = axes
        self._axis_links = [a[1] for a in axes]
        # ancestors: axis a acts on link L when the axis's child link is L or an ancestor of L
        parent_of = {j.child: j.parent for j in m.joints.values()}
        link_of_index = {i: name for name, i in h.link_index.items()}
        self._link_axes = {}
        for li, lname in link_of_index.items():
            chain, cur = set(), lname
            while cur in parent_of:
                chain.add(cur)
                cur = parent_of[cur]
            self._link_axes[li] = [ai for ai, a in enumerate(axes) if link_of_index[a[1]] in chain]

    # ---- commands ---------------------------------------------------------------------------------
    def command_synergy(self, sigma) -> None:
        """Synergy command, 0 open .. 1 closed (scalar, or one value per synergy). Documented clamp: values
        outside [0, 1] are clamped; NaN/inf keep the previous command (a warning-free no-op)."""
        vals = np.broadcast_to(np.asarray(sigma, dtype=float).reshape(-1), (self._n_a,))
        for k, v in enumerate(vals):
            if math.isfinite(v):
                self._sigma_cmd[k] = min(1.0, max(0.0, float(v)))
        for k, pa in enumerate(self._a_pos):
            self.hand.position_motor(self._movable[pa], self._sigma_cmd[k], force=1.0,
                                     max_velocity=self.synergy_speed, gain=0.5)

    def command_wrist(self, pose: Pose, duration: float | None = None) -> None:
        """Servo the palm link frame to `pose` in a straight line.

        duration given: a minimum-jerk path of that duration from the current target (trials: the
        paper's lift of 0.2 m over 1 s). duration None: the goal is tracked online at wrist_speed /
        wrist_angular_speed with bounded acceleration, so a stream of targets (a controller or a person
        at 50 Hz) moves smoothly instead of restarting from rest at every command."""
        if not isinstance(pose, Pose):
            raise TypeError(f'command_wrist needs a Pose, got {type(pose).__name__}')
        self.wrist.command(pose, duration, self._t)

    def wrist_target(self) -> Pose:
        """Where the palm servo is heading this substep: the point of the current path or tracked goal
        (not the final goal), the pose the palm is pulled toward."""
        return self.wrist.pose()

    def set_base_pose(self, pose: Pose) -> None:
        """Teleport the hand (set-up only, e.g. before a trial): base, constraint target, path cleared."""
        self.hand.reset_base(pose)
        self.wrist.reset(pose.position.tolist(), pose.quaternion.tolist())
        self.hand.move_base(*self.wrist.target)

    def reset_clock(self) -> None:
        """Simulated time back to 0 (after pybullet's restoreState, which does not know this clock)."""
        self._t = 0.0

    def restart(self, base_pose: Pose) -> None:
        """The hand as a new emulator at base_pose: open at rest, servo and law state cleared, clock at 0
        (wrist paths run on the clock, so a restarted hand repeats a fresh one bit for bit)."""
        self.reset_clock()
        self.set_base_pose(base_pose)
        self.reset_state()

    def reset_state(self) -> None:
        """Open hand at rest (q_rest, matched halves with their partner, synergy 0), zero velocities,
        wrist target = current base pose."""
        m = self.model
        q = dict(zip(m.underactuated, self._q_rest))
        q.update({mm: q[u] for mm, u in m.matched_to.items()})
        q.update({a: 0.0 for a in m.actuated})
        self.hand.reset_joints(q)
        self._saturated = 0
        self._sigma_cmd = [0.0] * self._n_a
        self.command_synergy(0.0)
        pos, orn = self.hand.base_pose_raw()
        self.wrist.reset(pos, orn)
        self.hand.move_base(*self.wrist.target)
        self._per_link, self._tau_c = {}, None
        self._geo, self._link_uv, self._geo_age = {}, {}, self.geometry_refresh   # fresh axes next substep
        self._g, self._g_age = None, 0                                           # fresh G(q) next substep
        self._f = [0.0] * self._n_a
        self._last_contacts = ()

    # ---- stepping ---------------------------------------------------------------------------------
    def control_step(self) -> None:
        """One 10 ms outer step: 10 substeps of 1 ms, the torque law re-evaluated at each."""
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(self.substeps):
            self._substep()
        st = self.step_timing
        st['total_s'] += time.perf_counter() - t0
        st['total_cpu_s'] += time.process_time() - c0

    def _substep(self) -> None:
        h = self.hand
        target = self.wrist.advance(self._t)
        if target is not None:
            h.move_base(*target)
        q, dq, _, _ = zip(*h.joint_states(self._movable))
        self._q, self._dq = q, dq
        cap = 0.99 * physics.VELOCITY_CAP
        if not (max(dq) < cap and min(dq) > -cap and sum(dq) == sum(dq)):   # the sum catches NaN
            v = next(v for v in dq if not abs(v) < cap)
            self._saturated += 1
            # a speed past pybullet's own clamp, or NaN, is garbage at once; a joint held at the clamp is
            # a contact spike (a phalanx pinched between the object and a shelf board: pybullet clamps
            # it and the solver settles it within a few substeps), garbage only when it lasts
            if not abs(v) <= 1.01 * physics.VELOCITY_CAP or self._saturated > SATURATED_SUBSTEPS:
                self._explode(f'a joint speed reads {v} rad/s (pybullet caps at {physics.VELOCITY_CAP}) '
                              f'for {self._saturated} substep(s)')
        else:
            self._saturated = 0
        q_u = [q[i] for i in self._u_pos]
        if self._R_of_q is not None:     # R(q): the paper's small-displacement assumption per substep
            mats = self._syn.matrices(q_u)
            self._A, self._B = mats.A.tolist(), mats.B.tolist()
            self._Rt = self._syn.R(q_u).T.tolist()
        # eq. 7: s = sigma + offset, sigma the synergy joint's angle (the tendon servo)
        s = [q[p] + off for p, off in zip(self._a_pos, self._s_off)]
        self._geo_age += 1
        if self.contact_feedback:
            per_link = self._link_wrenches()
            if self._R_of_q is None:     # constant A: the contact term A tau_c directly
                contact = self._law_contact_term(per_link)
            else:
                self._tau_c = self._tau_c_from(per_link)
                contact = [sum(c * x for c, x in zip(row, self._tau_c)) for row in self._A]
        else:
            self._last_contacts, self._per_link, self._tau_c = (), {}, None
            contact = [0.0] * self._n_a
        # eq. 4 with the tendon clamp 0 <= f <= f_max (a tendon cannot push)
        f = [min(fm, max(0.0, sum(b * x for b, x in zip(row, s)) + ct))
             for row, ct, fm in zip(self._B, contact, self._f_max)]
        self._f = f
        # eqs. 8 and 6: tau = R^T f - E (q - q_rest) = E (q_target - q), q_target = q_rest + E^-1 R^T f
        # clamped inside the limits, plus the soft limit springs (+ G below)
        k_lim = self._k_lim
        if self._n_a == 1:
            f0 = f[0]
            drive = [r[0] * f0 for r in self._Rt]
        else:
            drive = [sum(r * x for r, x in zip(rk, f)) for rk in self._Rt]
        tau_u = []
        for qk, ek, rest, dk, lo, hi in zip(q_u, self._E, self._q_rest, drive, self._zone_lo, self._zone_hi):
            target = rest + dk / ek
            target = hi if target > hi else (lo if target < lo else target)
            t = ek * (target - qk)
            if qk > hi:
                t -= k_lim * (qk - hi)
            elif qk < lo:
                t += k_lim * (lo - qk)
            tau_u.append(t)
        if self.gravity_compensation:   # the palm's commanded orientation: the servo holds it to ~1 mrad
            g = self._g
            if g is None or self._g_age >= self.geometry_refresh:
                # G(q) on the geometry schedule: it moves ~1e-4 N m in 5 ms of finger motion
                g = self._g = h.gravity_torques(q, tuple(self.wrist.target[1]))
                self._g_age = 0
            self._g_age += 1
            tau = [tau_u[k] + g[p] for k, p in zip(self._drive_from_u, self._drive_pos)]
        else:
            tau = [tau_u[k] for k in self._drive_from_u]
        self._tau = tau
        h.apply_torques(self._drive_idx, tau)
        h.servo_base()
        t1, c1 = time.perf_counter(), time.process_time()
        physics.step(self.cid)
        t2, c2 = time.perf_counter(), time.process_time()
        self._t += self.physics_dt
        st = self.step_timing
        st['steps'] += 1
        st['physics_s'] += t2 - t1
        st['physics_cpu_s'] += c2 - c1

    def _link_wrenches(self) -> dict:
        """One contact query: per touched hand link the summed world force F and moment about the world
        origin M = sum p x F, as [Fx, Fy, Fz, Mx, My, Mz]. The force on the hand link is the normal part
        plus s (f1 d1 + f2 d2), s = sign((d1 x d2) . n) (physics.contact_force_on_a, inlined: it runs for
        every contact of every substep)."""
        cs = self.hand.contacts()
        self._last_contacts = cs
        per_link = {}
        for c in cs:
            fn, f1, f2 = c[9], c[10], c[12]
            if fn == 0.0 and f1 == 0.0 and f2 == 0.0:
                continue                     # a contact within the margin that carries no force
            n, d1, d2 = c[7], c[11], c[13]
            if ((d1[1] * d2[2] - d1[2] * d2[1]) * n[0] + (d1[2] * d2[0] - d1[0] * d2[2]) * n[1]
                    + (d1[0] * d2[1] - d1[1] * d2[0]) * n[2]) < 0.0:
                f1, f2 = -f1, -f2
            fx = fn * n[0] + f1 * d1[0] + f2 * d2[0]
            fy = fn * n[1] + f1 * d1[1] + f2 * d2[1]
            fz = fn * n[2] + f1 * d1[2] + f2 * d2[2]
            px, py, pz = c[5]
            acc = per_link.get(c[3])
            if acc is None:
                per_link[c[3]] = [fx, fy, fz, py * fz - pz * fy, pz * fx - px * fz, px * fy - py * fx]
            else:
                acc[0] += fx
                acc[1] += fy
                acc[2] += fz
                acc[3] += py * fz - pz * fy
                acc[4] += pz * fx - px * fz
                acc[5] += px * fy - py * fx
        self._per_link = per_link
        self._tau_c = None                   # tau_c itself is computed on demand (contact_torques)
        return per_link

    def _axis_geometry(self, axis_ids) -> None:
        """World joint axis a and joint point o of the given tau_c axes into the geometry cache, from one
        cached link-frame read (computeForwardKinematics=0: the frames the contacts were solved with)."""
        axes, fast, geo = self._axes, self._axis_fast, self._geo
        frames = self.hand.link_frames([axes[ai][1] for ai in axis_ids])
        for ai, (o, qo) in zip(axis_ids, frames):
            fp = fast[ai]
            if fp is not None:               # columns of the frame's rotation matrix, no full rotation
                x, y, z, qw = qo
                i, sgn, px = fp
                if i == 0:
                    a = (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + z * qw), 2.0 * (x * z - y * qw))
                elif i == 1:
                    a = (2.0 * (x * y - z * qw), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + x * qw))
                else:
                    a = (2.0 * (x * z + y * qw), 2.0 * (y * z - x * qw), 1.0 - 2.0 * (x * x + y * y))
                if sgn < 0.0:
                    a = (-a[0], -a[1], -a[2])
                if px != 0.0:
                    o = (o[0] + px * (1.0 - 2.0 * (y * y + z * z)), o[1] + px * 2.0 * (x * y + z * qw),
                         o[2] + px * 2.0 * (x * z - y * qw))
            else:
                _, _, axis, point, _ = axes[ai]
                a = physics.quat_rotate(qo, axis)
                if point[0] or point[1] or point[2]:
                    d = physics.quat_rotate(qo, point)
                    o = (o[0] + d[0], o[1] + d[1], o[2] + d[2])
            geo[ai] = (a, o)

    def _refresh_geometry(self, links) -> None:
        """Make sure the geometry cache covers every axis acting on these links; a new cache every
        geometry_refresh substeps (the joint axes move little in a few ms; the reference measured the
        contact feedback at 27 us instead of 59 us per substep with a 5 ms refresh)."""
        if self._geo_age >= self.geometry_refresh:
            self._geo, self._link_uv, self._geo_age = {}, {}, 0
        geo = self._geo
        missing = sorted({ai for li in links for ai in self._link_axes.get(li, ()) if ai not in geo})
        if missing:
            self._axis_geometry(missing)

    def _law_contact_term(self, per_link) -> list:
        """A tau_c (eq. 4's contact term, one value per synergy) without forming tau_c: for a link L with
        summed force F and moment M (about the world origin), sum over the axes acting on L of
        A_k w a . (M - o x F) = M . U_L - F . V_L with U_L = sum A_k w a and V_L = sum A_k w (a x o)
        (a . (o x F) = F . (a x o)); U_L and V_L are cached with the axis geometry."""
        out = [0.0] * self._n_a
        if not per_link:
            return out
        if self._geo_age >= self.geometry_refresh:
            self._refresh_geometry(per_link)
        else:
            new = [li for li in per_link if li not in self._link_uv]
            if new:                          # links touched since the last refresh
                self._refresh_geometry(new)
        uv_all, geo, coef = self._link_uv, self._geo, self._axis_coef
        for li, (fx, fy, fz, mx, my, mz) in per_link.items():
            uv = uv_all.get(li)
            if uv is None:
                uv = []
                for a_ in range(self._n_a):
                    ux = uy = uz = vx = vy = vz = 0.0
                    for ai in self._link_axes.get(li, ()):
                        (ax, ay, az), (ox, oy, oz) = geo[ai]
                        c = coef[a_][ai]
                        ux += c * ax
                        uy += c * ay
                        uz += c * az
                        vx += c * (ay * oz - az * oy)
                        vy += c * (az * ox - ax * oz)
                        vz += c * (ax * oy - ay * ox)
                    uv.append((ux, uy, uz, vx, vy, vz))
                uv_all[li] = uv
            for a_, (ux, uy, uz, vx, vy, vz) in enumerate(uv):
                out[a_] += mx * ux + my * uy + mz * uz - (fx * vx + fy * vy + fz * vz)
        return out

    def _tau_c_from(self, per_link) -> list:
        """tau_c on the underactuated joints (model.underactuated order) from per-link wrench sums and
        the geometry cache: tau_c[k] = sum over axes of k of w a . (M - o x F) on the links below."""
        tau_c = [0.0] * self._n_u
        if not per_link:
            return tau_c
        self._refresh_geometry(per_link)
        axes, geo = self._axes, self._geo
        for li, (fx, fy, fz, mx, my, mz) in per_link.items():
            for ai in self._link_axes.get(li, ()):
                (ax, ay, az), (ox, oy, oz) = geo[ai]
                tx = mx - (oy * fz - oz * fy)
                ty = my - (oz * fx - ox * fz)
                tz = mz - (ox * fy - oy * fx)
                tau_c[axes[ai][0]] += axes[ai][4] * (ax * tx + ay * ty + az * tz)
        return tau_c

    def _explode(self, why: str) -> None:
        raise SimulationExploded(f'hand {self.model.name!r} simulation exploded at t = {self._t:.3f} s: '
                                 f'{why}; the state is garbage (check inertias, time step, gains)')

    def check_finite(self) -> None:
        """Raise SimulationExploded when the base or joints hold non-finite numbers."""
        pos, orn = self.hand.base_pose_raw()
        if not physics.finite(*pos, *orn, *self._q, *self._dq):
            self._explode('non-finite base pose or joint state')

    # ---- reading ----------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated seconds since construction."""
        return self._t

    @property
    def sigma_command(self):
        return self._sigma_cmd[0] if self._n_a == 1 else list(self._sigma_cmd)

    @property
    def tendon_force(self) -> list:
        """The tendon tension f of the last substep (one per synergy)."""
        return list(self._f)

    @property
    def contact_torques(self) -> np.ndarray:
        """tau_c on the underactuated joints (model.underactuated order) as the law used it in the last
        substep (from the contacts before that substep's physics step)."""
        if self._tau_c is None:
            self._tau_c = self._tau_c_from(self._per_link)
        return np.array(self._tau_c)

    def compute_contact_torques(self) -> np.ndarray:
        """tau_c from the contacts of the current state (after the last physics step), with freshly read
        joint axes (the exact value, e.g. to compare with pybullet's Jacobians)."""
        self._geo_age = self.geometry_refresh
        per_link = self._link_wrenches()
        self._tau_c = self._tau_c_from(per_link)
        return np.array(self._tau_c)

    def joint_state(self) -> tuple:
        """(names, q, dq, effort) of every movable joint, the synergy joint included (effort = tendon
        force f), from the last substep's reading (a fresh read before the first step)."""
        states = self.hand.joint_states(self._movable)
        q = [s[0] for s in states]
        dq = [s[1] for s in states]
        eff = [0.0] * len(q)
        for t, p in zip(self._tau, self._drive_pos):
            eff[p] = t
        for f, p in zip(self._f, self._a_pos):
            eff[p] = f
        return list(self._names), q, dq, eff

    def underactuated_state(self) -> tuple:
        """(q_u, dq_u) as numpy arrays in model.underactuated order, read now (only those joints)."""
        q, dq, _, _ = zip(*self.hand.joint_states(self._u_idx))
        return np.array(q), np.array(dq)

    def base_pose(self) -> Pose:
        pos, orn = self.hand.base_pose_raw()
        return Pose(pos, orn)

    def grasp_frame_pose(self) -> Pose:
        return Pose.from_matrix(self.base_pose().matrix() @ self.model.T_base_grasp)

    def contacts(self) -> list:
        """Contacts of the last substep (empty with contact_feedback off: then read fresh)."""
        cs = self._last_contacts if self.contact_feedback else self.hand.contacts()
        out = []
        for c in cs:
            fx, fy, fz = physics.contact_force_on_a(c)
            n, fn = c[7], c[9]
            out.append(Contact(self.hand.link_name.get(c[3], str(c[3])), c[2], tuple(c[5]), tuple(n), fn,
                               (fx - fn * n[0], fy - fn * n[1], fz - fn * n[2])))
        return out

    def close(self) -> None:
        """Release the gravity-copy client (the hand body stays in the caller's client)."""
        self.hand.close()
