"""The pybullet client, its stepping and state, body queries, contacts and the hand body (HandBody).

Measured settings (../shared/reference/synergy_emulation.md, "Settings that were needed"):
inertia from the URDF file, 1 ms steps looped in Python (no numSubSteps), velocity motors disabled so the
joints are torque driven, JOINT_GEAR constraints coupling the two halves of a rolling pair, gravity
compensation from a fixed-base copy of the hand in a second DIRECT client (calculateInverseDynamics
refuses a floating base), link frames read from pybullet's cache (computeForwardKinematics=0, the frames
the contacts were solved with), and 100 rad/s as pybullet's joint-speed cap (a reading at the cap means
the simulation blew up).
"""

from __future__ import annotations

import math

from softhand_sim.engine import stdout_to_stderr
from softhand_sim.poses import Pose

with stdout_to_stderr():   # pybullet prints its banner on the C stdout
    import pybullet as pb
    import pybullet_data

PHYSICS_DT = 0.001
GRAVITY = -9.81
SOLVER_ITERATIONS = 35       # 30 let a box hold tremble at 0.15 rad/s, 20 at 7 rad/s; 35 holds as 50 does
SOLVER_RESIDUAL = 1e-4        # the solver stops early once converged: ~8 % faster grasps, same holds
VELOCITY_CAP = 100.0          # rad/s: pybullet clamps joint speeds here
GEAR_MAX_FORCE = 50.0         # N m, the rolling-pair coupling (JOINT_GEAR, gearRatio -1, erp 0.2)
GEAR_ERP = 0.2
BASE_MAX_FORCE = 200.0        # N, the servoed base constraint (base_servo='constraint')
HAND_COLLISION_GROUP = 0x100  # collision filter group bit of hand links (masked against itself)
# base_servo='force' (default): a PID wrench on the free-floating palm, like the 2016 floating-base PD.
# A JOINT_FIXED constraint adds 6 solver rows to every step (re-measured: +40-50 us on a free-hand step,
# ~+55 us and 8-12 % slower on a grasp, and the box hold trembles at 0.27 rad/s with it at 35 solver
# iterations); the wrench costs ~6-8 us of Python and no rows (docs/hand_model.md).
BASE_OMEGA = 250.0            # rad/s, translation servo bandwidth (stiffness M w^2, ~25 kN/m for 0.4 kg)
BASE_OMEGA_ROT = 120.0        # rad/s, rotation servo bandwidth (150/80 dropped 2 of 12 grid grasps)
BASE_ZETA = 0.9
BASE_KI = 10.0                # 1/s, integral action (object weight, finger gravity about the palm)
# Force bounds of the servo's feedback wrench (gravity feed-forward excluded), as a real arm's force
# limits: without them a blocked palm (a target run ahead into the basket floor) was pushed with kN and
# crushed the fingers through their limits. Above the peaks of grasp trials with the shake (115 N,
# 9.2 N m measured), so trials never saturate; the integral stops while saturated (anti-windup).
BASE_FORCE_LIMIT = 150.0      # N
BASE_TORQUE_LIMIT = 15.0      # N m


class PhysicsError(RuntimeError):
    """pybullet refused something (a URDF that does not load, a lost client)."""


def make_client(gui: bool = False, solver_iterations: int = SOLVER_ITERATIONS, dt: float = PHYSICS_DT) -> int:
    """A pybullet client with the project's settings: gravity, 1 ms step, solver iterations."""
    cid = pb.connect(pb.GUI if gui else pb.DIRECT)
    if cid < 0:
        raise PhysicsError('cannot connect to pybullet' + (' (GUI needs a display)' if gui else ''))
    pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=cid)
    pb.setGravity(0.0, 0.0, GRAVITY, physicsClientId=cid)
    pb.setTimeStep(dt, physicsClientId=cid)
    pb.setPhysicsEngineParameter(numSolverIterations=int(solver_iterations), numSubSteps=0,
                                 solverResidualThreshold=SOLVER_RESIDUAL, deterministicOverlappingPairs=1,
                                 physicsClientId=cid)
    _forget_inertial_frames(cid)
    return cid


def reset_world(cid: int, solver_iterations: int = SOLVER_ITERATIONS, dt: float = PHYSICS_DT) -> None:
    """Empty the client (resetSimulation) and re-apply the project's settings."""
    pb.resetSimulation(physicsClientId=cid)
    _forget_inertial_frames(cid)
    pb.setGravity(0.0, 0.0, GRAVITY, physicsClientId=cid)
    pb.setTimeStep(dt, physicsClientId=cid)
    pb.setPhysicsEngineParameter(numSolverIterations=int(solver_iterations), numSubSteps=0,
                                 solverResidualThreshold=SOLVER_RESIDUAL, deterministicOverlappingPairs=1,
                                 physicsClientId=cid)


def set_solver_iterations(cid: int, iterations: int) -> None:
    """Change the solver's iteration count of a running client (cheap; e.g. more while in contact)."""
    pb.setPhysicsEngineParameter(numSolverIterations=int(iterations), physicsClientId=cid)


def disconnect(cid: int) -> None:
    _forget_inertial_frames(cid)
    try:
        pb.disconnect(physicsClientId=cid)
    except pb.error:
        pass


def load_plane(cid: int, friction: float = 0.5) -> int:
    """The ground plane z = 0 (pybullet_data plane.urdf) with the given lateral friction."""
    body = pb.loadURDF('plane.urdf', physicsClientId=cid)
    pb.changeDynamics(body, -1, lateralFriction=friction, physicsClientId=cid)
    return body


def step(cid: int) -> None:
    pb.stepSimulation(physicsClientId=cid)


def save_state(cid: int) -> int:
    return pb.saveState(physicsClientId=cid)


def restore_state(cid: int, state_id: int) -> None:
    pb.restoreState(stateId=state_id, physicsClientId=cid)


def drop_stale_contacts(cid: int) -> None:
    """Collision detection at the current poses without stepping, so that contact manifolds of body
    pairs that no longer touch are emptied. restoreState restores bodies, not the contact cache: the
    manifolds a previous run left (and their warm-start impulses) would otherwise enter the next
    step. Call it after restoreState with every body parked apart."""
    pb.performCollisionDetection(physicsClientId=cid)


def remove_state(cid: int, state_id: int) -> None:
    pb.removeState(state_id, physicsClientId=cid)


def remove_body(cid: int, body: int) -> None:
    pb.removeBody(body, physicsClientId=cid)
    _INERTIAL_FRAMES.pop((cid, body), None)     # pybullet reuses the id


def body_pose(cid: int, body: int) -> Pose:
    """Pose of a body's base inertial (centre-of-mass) frame in the world."""
    pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=cid)
    return Pose(pos, orn)


def body_frame_pose(cid: int, body: int) -> Pose:
    """Pose of a body's own base frame (an object's frame, as it was spawned) in the world.

    pybullet reports the base inertial frame, which ObjectSpec.spawn turns to the principal axes of
    inertia: world_inertial = world_frame * local_inertial, so world_frame = world_inertial *
    inverse(local_inertial)."""
    _, local_inverse = _inertial_frame(cid, body)
    return Pose.from_matrix(body_pose(cid, body).matrix() @ local_inverse)   # = body_pose * local^-1


# (cid, body) -> (the base inertial frame in the body frame, the inverse's matrix). Set when the body
# is made, so read once: getDynamicsInfo and the inverse cost more than the rest of an object's pose.
_INERTIAL_FRAMES: dict = {}


def _inertial_frame(cid: int, body: int) -> tuple:
    frames = _INERTIAL_FRAMES.get((cid, body))
    if frames is None:
        dyn = pb.getDynamicsInfo(body, -1, physicsClientId=cid)
        local = Pose(dyn[3], dyn[4])
        frames = _INERTIAL_FRAMES[(cid, body)] = (local, local.inverse().matrix())
    return frames


def _forget_inertial_frames(cid: int) -> None:
    for key in [k for k in _INERTIAL_FRAMES if k[0] == cid]:
        del _INERTIAL_FRAMES[key]


def body_position(cid: int, body: int) -> tuple:
    """World position of a body's base inertial frame, a plain tuple (for per-step checks)."""
    return pb.getBasePositionAndOrientation(body, physicsClientId=cid)[0]


def body_velocity(cid: int, body: int) -> tuple:
    return pb.getBaseVelocity(body, physicsClientId=cid)


def reset_body(cid: int, body: int, pose: Pose) -> None:
    pb.resetBasePositionAndOrientation(body, pose.position.tolist(), pose.quaternion.tolist(),
                                       physicsClientId=cid)
    pb.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=cid)


def reset_body_frame(cid: int, body: int, pose: Pose) -> None:
    """Place a body's own base frame (as body_frame_pose reads it) at pose, at rest."""
    reset_body(cid, body, pose * _inertial_frame(cid, body)[0])


def contact_points(cid: int, body_a: int, body_b: int | None = None) -> tuple:
    """Raw pybullet contact tuples with body_a as A (normal on B points toward A)."""
    if body_b is None:
        return pb.getContactPoints(bodyA=body_a, physicsClientId=cid)
    return pb.getContactPoints(bodyA=body_a, bodyB=body_b, physicsClientId=cid)


def contact_force_on_a(c) -> tuple:
    """World force on body A of one contact tuple: normal part plus friction with the sign rule
    s = sign((d1 x d2) . n): getContactPoints(bodyA=X) flips the normal toward X but not the friction
    directions (synergy_emulation.md, second probe)."""
    n, fn = c[7], c[9]
    f1, d1, f2, d2 = c[10], c[11], c[12], c[13]
    cx = d1[1] * d2[2] - d1[2] * d2[1]
    cy = d1[2] * d2[0] - d1[0] * d2[2]
    cz = d1[0] * d2[1] - d1[1] * d2[0]
    s = 1.0 if cx * n[0] + cy * n[1] + cz * n[2] >= 0.0 else -1.0
    return (fn * n[0] + s * (f1 * d1[0] + f2 * d2[0]),
            fn * n[1] + s * (f1 * d1[1] + f2 * d2[1]),
            fn * n[2] + s * (f1 * d1[2] + f2 * d2[2]))


def min_distance(cid: int, body_a: int, body_b: int, max_distance: float = 0.0) -> float:
    """Smallest signed distance between two bodies (negative = penetration); inf beyond max_distance."""
    pts = pb.getClosestPoints(body_a, body_b, max_distance, physicsClientId=cid)
    return min((p[8] for p in pts), default=float('inf'))


def set_gravity(cid: int, g) -> None:
    pb.setGravity(float(g[0]), float(g[1]), float(g[2]), physicsClientId=cid)


class HandBody:
    """A hand URDF loaded into a client with the measured settings, plus its fixed-base gravity copy.

    Joint and link indices are pybullet's; `joint_index[name]`, `link_index[link name]` map names.
    The base (palm) is servoed by a fixed constraint whose pivot is the palm *link* frame (not its COM).
    """

    gravity_in_engine = False     # the emulator adds gravity_torques (eq. 6)

    def __init__(self, cid: int, model, base_pose: Pose, friction: dict | None = None,
                 base_servo: str = 'force', force_limit: float = BASE_FORCE_LIMIT,
                 torque_limit: float = BASE_TORQUE_LIMIT, hand_pair_filter: bool = True):
        # the measured settings (synergy_emulation.md) applied in their order on one loaded body: read
        # as one list, not split into helpers that each need the body, the client and the model
        if base_servo not in ('force', 'constraint'):
            raise ValueError(f"base_servo must be 'force' or 'constraint', got {base_servo!r}")
        if not (force_limit > 0 and torque_limit > 0):
            raise ValueError(f'base servo force_limit and torque_limit must be > 0, got {force_limit!r}, '
                             f'{torque_limit!r}')
        self.force_limit, self.torque_limit = float(force_limit), float(torque_limit)
        self.cid = cid
        self.model = model
        self.base_servo = base_servo
        flags = pb.URDF_USE_INERTIA_FROM_FILE
        try:
            com_pose = self._com_pose_guess(base_pose)
            self.body = pb.loadURDF(str(model.urdf_path), com_pose[0], com_pose[1], flags=flags,
                                    physicsClientId=cid)
        except pb.error as e:
            raise PhysicsError(f'pybullet cannot load {model.urdf_path}: {e}') from e
        self.joint_index, self.link_index = {}, {model.base_link: -1}
        self.movable = []                      # pybullet indices of non-fixed joints, in index order
        for i in range(pb.getNumJoints(self.body, physicsClientId=cid)):
            info = pb.getJointInfo(self.body, i, physicsClientId=cid)
            name, link = info[1].decode(), info[12].decode()
            self.joint_index[name] = i
            self.link_index[link] = i
            if info[2] != pb.JOINT_FIXED:
                self.movable.append(i)
        self.link_name = {v: k for k, v in self.link_index.items()}
        dyn = pb.getDynamicsInfo(self.body, -1, physicsClientId=cid)
        self.com_offset = tuple(dyn[3])        # base COM in the palm link frame (inertial rpy is 0)
        if any(abs(x) > 1e-9 for x in dyn[4][:3]):
            raise PhysicsError('the hand base inertial frame must not be rotated (rpy 0)')
        self._servo_init(model)
        self.base_constraint = None
        self.reset_base(base_pose)
        # velocity motors off: the joints are torque driven (setting 5)
        pb.setJointMotorControlArray(self.body, self.movable, pb.VELOCITY_CONTROL,
                                     forces=[0.0] * len(self.movable), physicsClientId=cid)
        for link, mu in (friction if friction is not None else model.link_friction).items():
            if link in self.link_index:
                pb.changeDynamics(self.body, self.link_index[link], lateralFriction=mu, physicsClientId=cid)
        # hand links in their own collision group, masked against it: pairs of hand links never enter the
        # broadphase (self-collision is off anyway; sorting and filtering those pairs cost ~7 % of a grasp)
        for li in (self.link_index.values() if hand_pair_filter else ()):
            pb.setCollisionFilterGroupMask(self.body, li, HAND_COLLISION_GROUP, -1 ^ HAND_COLLISION_GROUP,
                                           physicsClientId=cid)
        if base_servo == 'constraint':
            neg = tuple(-x for x in self.com_offset)
            self.base_constraint = pb.createConstraint(
                self.body, -1, -1, -1, pb.JOINT_FIXED, [0, 0, 0], parentFramePosition=neg,
                childFramePosition=base_pose.position.tolist(),
                childFrameOrientation=base_pose.quaternion.tolist(), physicsClientId=cid)
            pb.changeConstraint(self.base_constraint, maxForce=BASE_MAX_FORCE, physicsClientId=cid)
        # rolling pairs: JOINT_GEAR coupling matched -> underactuated half (setting 3)
        self.gears = []
        for m, u in model.matched_to.items():
            im, iu = self.joint_index[m], self.joint_index[u]
            axis = model.joints[m].axis.tolist()
            c = pb.createConstraint(self.body, im, self.body, iu, pb.JOINT_GEAR, axis, [0, 0, 0], [0, 0, 0],
                                    physicsClientId=cid)
            pb.changeConstraint(c, gearRatio=-1.0, maxForce=GEAR_MAX_FORCE, erp=GEAR_ERP, physicsClientId=cid)
            self.gears.append(c)
        # gravity copy: fixed base at the origin, gravity rotated into the palm frame per call (setting 6)
        self.gcid = pb.connect(pb.DIRECT)
        self.gbody = pb.loadURDF(str(model.urdf_path), useFixedBase=True, flags=flags,
                                 physicsClientId=self.gcid)
        self._g_quat = None

    # ---- base -------------------------------------------------------------------------------------
    def _com_pose_guess(self, pose: Pose):
        return pose.position.tolist(), pose.quaternion.tolist()

    def _com_of(self, pose: Pose):
        off = pose.rotation() @ list(self.com_offset)
        return (pose.position + off).tolist(), pose.quaternion.tolist()

    def _servo_init(self, model) -> None:
        import numpy as np
        frames = model.forward_kinematics()
        masses, coms, inertias = [], [], []
        for name, lk in model.links.items():
            t = frames[name]
            masses.append(lk.mass)
            coms.append(t[:3, :3] @ lk.com + t[:3, 3])
            inertias.append(t[:3, :3] @ lk.inertia @ t[:3, :3].T)
        m = float(sum(masses))
        c = sum(mi * ci for mi, ci in zip(masses, coms)) / m
        J = sum(i + mi * (np.dot(r - c, r - c) * np.eye(3) - np.outer(r - c, r - c))
                for mi, r, i in zip(masses, coms, inertias))
        self._mass = m
        self._inertia = float(np.linalg.eigvalsh(J).max())   # one scalar: stable for every axis
        w, wr, z = BASE_OMEGA, BASE_OMEGA_ROT, BASE_ZETA
        self._kp, self._kd = m * w * w, m * 2.0 * z * w
        self._kpr, self._kdr = self._inertia * wr * wr, self._inertia * 2.0 * z * wr
        self._target = None
        self._v_ff = (0.0, 0.0, 0.0)
        self._w_ff = (0.0, 0.0, 0.0)
        self._int = [0.0] * 6

    def reset_base(self, pose: Pose) -> None:
        """Teleport the palm link frame to pose (set-up only, never during a trial) with zero velocity."""
        pos, orn = self._com_of(pose)
        pb.resetBasePositionAndOrientation(self.body, pos, orn, physicsClientId=self.cid)
        pb.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0], physicsClientId=self.cid)
        self._target = (tuple(pose.position.tolist()), tuple(pose.quaternion.tolist()))
        self._v_ff = self._w_ff = (0.0, 0.0, 0.0)
        self._int = [0.0] * 6

    def move_base(self, position, quaternion) -> None:
        """Move the servo target of the palm link frame to (position, quaternion); called once per
        substep along a path, the difference to the previous target is the feed-forward velocity."""
        if self.base_servo == 'constraint':
            pb.changeConstraint(self.base_constraint, jointChildPivot=position,
                                jointChildFrameOrientation=quaternion, maxForce=BASE_MAX_FORCE,
                                physicsClientId=self.cid)
            return
        p1, q1 = tuple(position), tuple(quaternion)
        if self._target is not None:
            p0, q0 = self._target
            inv = 1.0 / PHYSICS_DT
            self._v_ff = tuple((b - a) * inv for a, b in zip(p0, p1))
            e = _quat_error(q1, q0)
            self._w_ff = (e[0] * inv, e[1] * inv, e[2] * inv)
        self._target = (p1, q1)

    def servo_base(self) -> None:
        """Apply this substep's servo wrench on the palm (force mode; forces are cleared by each step)."""
        if self.base_servo != 'force' or self._target is None:
            return
        cid, body = self.cid, self.body
        pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=cid)
        lin, ang = pb.getBaseVelocity(body, physicsClientId=cid)
        p_t, q_t = self._target
        off = quat_rotate(q_t, self.com_offset)
        it = self._int
        dt = PHYSICS_DT
        er = _quat_error(q_t, orn)
        e = [p_t[i] + off[i] - pos[i] for i in range(3)]
        # PID with the integral updated first (i_new = i + e dt), bounded below; same numbers unsaturated
        force = [self._kp * (e[i] + BASE_KI * (it[i] + e[i] * dt)) + self._kd * (self._v_ff[i] - lin[i])
                 for i in range(3)]
        torque = [self._kpr * (er[i] + BASE_KI * (it[3 + i] + er[i] * dt))
                  + self._kdr * (self._w_ff[i] - ang[i]) for i in range(3)]
        fn = math.sqrt(force[0] * force[0] + force[1] * force[1] + force[2] * force[2])
        if fn > self.force_limit:            # saturated: scale to the bound, hold the integral
            s = self.force_limit / fn
            force = [f * s for f in force]
        else:
            for i in range(3):
                it[i] += e[i] * dt
        tn = math.sqrt(torque[0] * torque[0] + torque[1] * torque[1] + torque[2] * torque[2])
        if tn > self.torque_limit:
            s = self.torque_limit / tn
            torque = [t * s for t in torque]
        else:
            for i in range(3):
                it[3 + i] += er[i] * dt
        force[2] -= self._mass * GRAVITY
        pb.applyExternalForce(body, -1, force, pos, pb.WORLD_FRAME, physicsClientId=cid)
        pb.applyExternalTorque(body, -1, torque, pb.WORLD_FRAME, physicsClientId=cid)
        self._v_ff = self._w_ff = (0.0, 0.0, 0.0)

    def base_pose_raw(self) -> tuple:
        """(position, quaternion) of the palm link frame in the world, as tuples."""
        pos, orn = pb.getBasePositionAndOrientation(self.body, physicsClientId=self.cid)
        m = pb.getMatrixFromQuaternion(orn)
        ox, oy, oz = self.com_offset
        return ((pos[0] - m[0] * ox - m[1] * oy - m[2] * oz,
                 pos[1] - m[3] * ox - m[4] * oy - m[5] * oz,
                 pos[2] - m[6] * ox - m[7] * oy - m[8] * oz), orn)

    def base_velocity(self) -> tuple:
        return pb.getBaseVelocity(self.body, physicsClientId=self.cid)

    # ---- joints -----------------------------------------------------------------------------------
    def joint_states(self, indices) -> tuple:
        return pb.getJointStates(self.body, indices, physicsClientId=self.cid)

    def joint_positions_velocities(self, indices) -> tuple:
        """(q, dq) tuples of the joints at indices (joint_states' first two columns)."""
        q, dq, _, _ = zip(*pb.getJointStates(self.body, indices, physicsClientId=self.cid))
        return q, dq

    def reset_joints(self, q: dict) -> None:
        for name, v in q.items():
            pb.resetJointState(self.body, self.joint_index[name], float(v), 0.0, physicsClientId=self.cid)

    def apply_torques(self, indices, torques) -> None:
        pb.setJointMotorControlArray(self.body, indices, pb.TORQUE_CONTROL, forces=torques,
                                     physicsClientId=self.cid)

    def position_motor(self, index: int, target: float, force: float, max_velocity: float,
                       gain: float = 0.1) -> None:
        pb.setJointMotorControl2(self.body, index, pb.POSITION_CONTROL, targetPosition=target, force=force,
                                 maxVelocity=max_velocity, positionGain=gain, physicsClientId=self.cid)

    def compensate_gravity(self, on: bool) -> None:
        """pybullet does not compensate gravity itself: the emulator adds gravity_torques (eq. 6)."""

    def gravity_torques(self, q_all, base_quat) -> tuple:
        """G(q) for every movable joint (index order), the palm oriented by base_quat."""
        if base_quat != self._g_quat:
            m = pb.getMatrixFromQuaternion(base_quat)     # row-major R; palm-frame gravity = R^T g
            set_gravity(self.gcid, (m[6] * GRAVITY, m[7] * GRAVITY, m[8] * GRAVITY))
            self._g_quat = base_quat
        n = len(q_all)
        return pb.calculateInverseDynamics(self.gbody, q_all, [0.0] * n, [0.0] * n, physicsClientId=self.gcid)

    # ---- links and contacts -------------------------------------------------------------------------
    def link_frames(self, indices) -> tuple:
        """Cached (computeForwardKinematics=0) link frames: for each index (position, quaternion)."""
        st = pb.getLinkStates(self.body, indices, computeForwardKinematics=0, physicsClientId=self.cid)
        return [(s[4], s[5]) for s in st]

    def contacts(self) -> tuple:
        return pb.getContactPoints(bodyA=self.body, physicsClientId=self.cid)

    def jacobian(self, link: int, q_all, local=(0.0, 0.0, 0.0)) -> tuple:
        """pybullet's own Jacobian (base DOFs first, in the base COM frame): for tests only."""
        n = len(q_all)
        return pb.calculateJacobian(self.body, link, list(local), list(q_all), [0.0] * n, [0.0] * n,
                                    physicsClientId=self.cid)

    def close(self) -> None:
        disconnect(self.gcid)


def _quat_error(qa, qb) -> tuple:
    """Rotation vector (world frame, small-angle: 2 vec(qa qb^-1), shortest way) taking qb to qa."""
    ax, ay, az, aw = qa
    bx, by, bz, bw = -qb[0], -qb[1], -qb[2], qb[3]
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    w = aw * bw - ax * bx - ay * by - az * bz
    s = 2.0 if w >= 0.0 else -2.0
    return (s * x, s * y, s * z)


def quat_rotate(q, v) -> tuple:
    """Rotate vector v by unit quaternion q (x, y, z, w), plain Python (tiny fixed-size maths)."""
    x, y, z, w = q
    # t = 2 q_vec x v ; v' = v + w t + q_vec x t
    tx = 2.0 * (y * v[2] - z * v[1])
    ty = 2.0 * (z * v[0] - x * v[2])
    tz = 2.0 * (x * v[1] - y * v[0])
    return (v[0] + w * tx + (y * tz - z * ty),
            v[1] + w * ty + (z * tx - x * tz),
            v[2] + w * tz + (x * ty - y * tx))


def finite(*values) -> bool:
    return all(math.isfinite(v) for v in values)


def aabb(cid: int, body: int) -> tuple:
    return pb.getAABB(body, physicsClientId=cid)
