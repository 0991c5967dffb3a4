"""The generic compliant underactuated hand emulator on pybullet (paper Sect. 5.2).

One outer control step (10 ms) = 10 physics substeps of 1 ms. The controller's commands (synergy sigma,
wrist pose) arrive once per outer step; at every substep the emulator re-reads the state and evaluates
its torque law (synergy_emulation.md, "One emulator update"):

    tau_c = J^T f_c                (contact torques on the underactuated joints, from pybullet contacts)
    f     = clamp(A tau_c + B s)   (eq. 4, tendon tension, 0 <= f <= tendon_force_max)
    tau   = R^T f - E (q - q_rest) + G(q) - soft limit springs          (eqs. 6, 8)

(the spring target q_rest + E^-1 R^T f is clamped just inside the joint limits, so no torque is held
against pybullet's hard stops: that chattered and exploded). The emulator writes none of these
equations itself: tau_c is the ContactTorqueMap's (emulator.contact_torques), f and tau are the
SubstepLaw's (hand.synergy, beside its numpy reference AdaptiveSynergy).

Underactuated joints are torque driven; the matched half of each rolling pair gets its partner's torque
and is coupled to it by a JOINT_GEAR constraint, so for a pair tau_c is the mean of the contact torques
about its two axes (the pair's generalised force per half). The synergy joint (the virtual wire) is a
rate-limited position servo whose angle is sigma; the palm is servoed every substep (a PID wrench on the
floating base, as the 2016 floating-base PD) along a minimum-jerk path or an online-tracked goal.
The engine is the world's (softhand_sim.engine: a World and its HandBody); the law is the same on
every engine. On MuJoCo the engine itself compensates gravity (gravcomp on the hand's bodies), holds the
palm to its target (a weld to a mocap body) and couples the rolling pairs (joint equalities).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from softhand_sim.emulator.contact_torques import ContactTorqueMap
from softhand_sim.emulator.wrist_tracker import WristTracker
from softhand_sim.engine import as_world, physics
from softhand_sim.hand.model import HandModel, load_hand_model
from softhand_sim.hand.synergy import AdaptiveSynergy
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
    """A compliant underactuated hand in a physics world.

    Parameters: client_id (a World of any engine, or a pybullet client id), model (HandModel or URDF
    path / hand name), base_pose (palm link frame);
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
        self.world = as_world(client_id)
        self._step = self.world.step
        self.contact_feedback = bool(contact_feedback)
        self.gravity_compensation = bool(gravity_compensation)
        if not (synergy_speed > 0 and wrist_speed > 0 and wrist_angular_speed > 0):
            raise ValueError('synergy_speed, wrist_speed and wrist_angular_speed must be > 0')
        self.synergy_speed = float(synergy_speed)
        self.wrist_speed, self.wrist_angular_speed = float(wrist_speed), float(wrist_angular_speed)
        base_pose = base_pose or Pose()
        self.hand = self.world.hand_body(model, base_pose, friction, base_servo, force_limit=base_force_limit,
                                         torque_limit=base_torque_limit, hand_pair_filter=hand_pair_filter)
        self.hand.compensate_gravity(self.gravity_compensation)
        # eq. 6's + G(q) from the law unless the engine compensates gravity itself (MuJoCo's gravcomp)
        self._add_gravity = self.gravity_compensation and not self.hand.gravity_in_engine
        self.body_id = self.hand.body
        self._index_tables()
        # the law (eqs. 4, 6-8), R(q) re-evaluated every substep when given
        syn = model.synergy if R_of_q is None else AdaptiveSynergy(
            model.R, model.E, model.q_rest, model.sigma_scaling, model.sigma_offset, model.effort_scaling,
            R_of_q=R_of_q)
        self._R_of_q = R_of_q
        self.law = syn.substep_law(model.tendon_force_max if tendon_force_max is None else tendon_force_max,
                                   model.lower_u, model.upper_u, limit_margin, limit_stiffness)
        self._n_a = syn.n_a
        if not (isinstance(geometry_refresh, int) and geometry_refresh >= 1):
            raise ValueError(f'geometry_refresh must be an int >= 1 (substeps), got {geometry_refresh!r}')
        self.geometry_refresh = geometry_refresh
        # the contact term A tau_c in one pass per link (constant A; with R(q) tau_c is formed)
        self.contact_map = ContactTorqueMap(model, self.hand, self.law.A, geometry_refresh)
        self._sigma_cmd = [0.0] * self._n_a
        self._t = 0.0
        self.wrist = WristTracker(base_pose, self.wrist_speed, self.wrist_angular_speed, self.physics_dt)
        self._g, self._g_age = None, 0
        self._f = [0.0] * self._n_a
        self._tau = [0.0] * len(self._drive_idx)
        self._q = [0.0] * len(self._movable)
        self._dq = [0.0] * len(self._movable)
        self._saturated = 0           # consecutive substeps with a joint at pybullet's speed clamp
        # wall seconds (perf_counter) around each physics step (physics_s) and each control step
        # (total_s: the substeps' emulator work, physics and loop), CPU seconds (process_time) around
        # each control step; a CPU clock read is a system call, too dear for every substep
        self.step_timing = {'steps': 0, 'physics_s': 0.0, 'total_s': 0.0, 'total_cpu_s': 0.0}
        self.reset_state()

    def _index_tables(self) -> None:
        """Positions in the movable-joint list (_u_pos, _m_pos, _a_pos: underactuated, matched,
        actuated), pybullet indices of the torque-driven joints (_drive_idx: underactuated then matched)
        and, per driven joint, the underactuated joint whose torque it gets (_drive_from_u)."""
        m, h = self.model, self.hand
        self._movable = list(h.movable)
        self._names = [self._joint_name(i) for i in self._movable]
        pos = {i: k for k, i in enumerate(self._movable)}
        self._u_pos = [pos[h.joint_index[n]] for n in m.underactuated]
        self._m_pos = [pos[h.joint_index[n]] for n in m.matched]
        self._a_pos = [pos[h.joint_index[n]] for n in m.actuated]
        self._drive_idx = [h.joint_index[n] for n in m.underactuated + m.matched]
        self._u_idx = self._drive_idx[:len(m.underactuated)]
        self._drive_pos = self._u_pos + self._m_pos
        self._drive_from_u = list(range(len(m.underactuated))) + [int(k) for k in m.m_to_u]

    def _joint_name(self, index: int) -> str:
        return next(n for n, i in self.hand.joint_index.items() if i == index)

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
        q = dict(zip(m.underactuated, self.law.q_rest))
        q.update({mm: q[u] for mm, u in m.matched_to.items()})
        q.update({a: 0.0 for a in m.actuated})
        self.hand.reset_joints(q)
        self._saturated = 0
        self._sigma_cmd = [0.0] * self._n_a
        self.command_synergy(0.0)
        pos, orn = self.hand.base_pose_raw()
        self.wrist.reset(pos, orn)
        self.hand.move_base(*self.wrist.target)
        self.contact_map.reset()                 # fresh axes next substep
        self._g, self._g_age = None, 0          # fresh G(q) next substep
        self._f = [0.0] * self._n_a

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
        """One 1 ms substep: the palm servo's path, the joint state, the law (eqs. 4, 6-8 through
        self.law, tau_c through self.contact_map), torques, one physics step."""
        h, law, cmap = self.hand, self.law, self.contact_map
        target = self.wrist.advance(self._t)
        if target is not None:
            h.move_base(*target)
        q, dq = h.joint_positions_velocities(self._movable)
        self._q, self._dq = q, dq
        self._check_speeds(dq)
        q_u = [q[i] for i in self._u_pos]
        if self._R_of_q is not None:     # R(q): the paper's small-displacement assumption per substep
            law.at(q_u)
        s = law.s([q[p] for p in self._a_pos])   # eq. 7, sigma the synergy joint's angle (the servo)
        cmap.tick()
        if self.contact_feedback:
            if self._R_of_q is None:     # constant A: the contact term A tau_c directly
                contact = cmap.contact_term()
            else:
                cmap.query()
                contact = law.contact_term(cmap.joint_torques())
        else:
            cmap.clear()
            contact = [0.0] * self._n_a
        f = self._f = law.tendon_force(s, contact)
        tau_u = law.joint_torques(f, q_u)
        # eq. 6: + G(q), matched halves get their partner's torque
        if self._add_gravity:   # the palm's commanded orientation: the servo holds it to ~1 mrad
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
        t1 = time.perf_counter()
        self._step()
        st = self.step_timing
        st['physics_s'] += time.perf_counter() - t1
        self._t += self.physics_dt
        st['steps'] += 1

    def _check_speeds(self, dq) -> None:
        """Raise SimulationExploded on a NaN joint speed, one past pybullet's clamp, or one held at the
        clamp for more than SATURATED_SUBSTEPS substeps."""
        vcap = self.world.velocity_cap
        cap = 0.99 * vcap
        if not (max(dq) < cap and min(dq) > -cap and sum(dq) == sum(dq)):   # the sum catches NaN
            v = next(v for v in dq if not abs(v) < cap)
            self._saturated += 1
            # a speed past pybullet's own clamp, or NaN, is garbage at once; a joint held at the clamp is
            # a contact spike (a phalanx pinched between the object and a shelf board: pybullet clamps
            # it and the solver settles it within a few substeps), garbage only when it lasts
            if not abs(v) <= 1.01 * vcap or self._saturated > SATURATED_SUBSTEPS:
                self._explode(f'a joint speed reads {v} rad/s ({self.world.engine} caps at {vcap}) '
                              f'for {self._saturated} substep(s)')
        else:
            self._saturated = 0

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
        return np.array(self.contact_map.joint_torques())

    def compute_contact_torques(self) -> np.ndarray:
        """tau_c from the contacts of the current state (after the last physics step), with freshly read
        joint axes (the exact value, e.g. to compare with pybullet's Jacobians)."""
        return np.array(self.contact_map.compute())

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
        cs = self.contact_map.last_contacts if self.contact_feedback else None
        if cs is None:
            cs = self.hand.contacts()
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
