"""The MuJoCo World: an MjSpec edited as bodies are spawned (mujoco_spawn), compiled when it is next
stepped or read.

Settings that grasped (a probe of the same hand and grasp-and-lift, MuJoCo 4.0): 1 ms steps, the Newton
solver with 100 iterations, 50 line-search iterations and tolerance 1e-8, elliptic friction cones with
impratio 100 (pyramidal cones let the phalanges slide over a rim; under pybullet's friction rule
impratio 10 let two of the bench grid's twelve grasps creep out of the hand), condim 3, the default
solimp and a 5 ms contact time constant (CONTACT_SOLREF). Sparse constraint Jacobians: a contact row
touches one finger's chain and the object, so the solver's J^T D J costs less than dense (the same
labels). Hand geoms never touch each other (contype/conaffinity bits; pybullet's self-collision is off
too).
Friction: pybullet's product of two geoms' coefficients, through MuJoCo's priorities and explicit pairs
(mujoco_friction). With ``sleep`` (the scene worlds: a shelf's or a box's objects at rest), bodies that
come to rest sleep and cost nothing until something awake touches them or their pose is set; the hand
never sleeps, and every restored state starts with every body awake, so a restart gives the same run
whatever slept before it. Grasp trials keep every body awake (their labels). Contacts are handed out
in pybullet's tuple layout (engine/world.py) so the contact-torque map reads one format; a contact's
force in its frame (normal, tangent 1, tangent 2; the normal from geom 1 to geom 2) acts on geom 2,
the opposite on geom 1.
"""

from __future__ import annotations

import math

import mujoco as mj
import numpy as np

from softhand_sim.engine.mujoco_spawn import MujocoSpawning, _Body, wxyz, xyzw
from softhand_sim.poses import Pose

PHYSICS_DT = 0.001
GRAVITY = -9.81
SOLVER_ITERATIONS = 100
LS_ITERATIONS = 50
TOLERANCE = 1e-8
IMPRATIO = 100.0   # friction stiffer than the normal: soft friction creeps where pybullet holds
# rad/s: MuJoCo clamps no joint speed, so a pinched phalanx's contact spike may pass pybullet's 100 rad/s
# clamp for a substep or two and settle (the shelf's book, seed 0: 102 rad/s, then a sane rehearsal);
# a blow-up diverges past this within a few substeps, and the emulator's saturation rule catches one
# that stays near it
VELOCITY_CAP = 1000.0
_NO_CONTACTS = ()


class MujocoWorld(MujocoSpawning):
    """A MuJoCo model and data as a World (engine/world.py). Bodies are added to the MjSpec
    (MujocoSpawning) and the model is recompiled (state kept) at the next step or query; handles are
    small integers."""

    engine = 'mujoco'
    physics_dt = PHYSICS_DT
    velocity_cap = VELOCITY_CAP

    def __init__(self, integrator: str = 'implicitfast', iterations: int = SOLVER_ITERATIONS,
                 sleep: bool = False):
        self.integrator, self.iterations, self.sleep = integrator, int(iterations), bool(sleep)
        self.reset()

    # ---- model life cycle ---------------------------------------------------------------------------
    def reset(self, solver_iterations: int | None = None) -> None:
        """An empty world (solver_iterations is pybullet's; MuJoCo keeps its measured settings)."""
        spec = mj.MjSpec()
        spec.compiler.degree = False
        spec.compiler.autolimits = True
        o = spec.option
        o.timestep = PHYSICS_DT
        o.gravity = [0.0, 0.0, GRAVITY]
        o.integrator = {'euler': mj.mjtIntegrator.mjINT_EULER,
                        'implicitfast': mj.mjtIntegrator.mjINT_IMPLICITFAST}[self.integrator]
        o.solver = mj.mjtSolver.mjSOL_NEWTON
        o.iterations, o.ls_iterations, o.tolerance = self.iterations, LS_ITERATIONS, TOLERANCE
        o.cone = mj.mjtCone.mjCONE_ELLIPTIC
        o.jacobian = mj.mjtJacobian.mjJAC_SPARSE
        o.impratio = IMPRATIO
        if self.sleep:
            o.enableflags |= int(mj.mjtEnableBit.mjENBL_SLEEP)
        self.spec, self.model, self.data = spec, None, None
        self._bodies, self._hands, self._states = {}, [], {}
        self._friction_geoms, self._friction_pairs = [], set()
        self._next, self._dirty, self._stale = 0, True, True
        self.geom_handle = np.zeros(0, dtype=int)
        self._geom_handle_list = []
        self.diverged = False

    def _handle(self) -> int:
        h = self._next
        self._next += 1
        return h

    def compiled(self):
        """(model, data), recompiled first when bodies were added."""
        if self._dirty:
            self._compile()
        return self.model, self.data

    def _compile(self) -> None:
        self._apply_friction()
        if self.model is None:
            self.model = self.spec.compile()
            self.data = mj.MjData(self.model)
        else:
            self.model, self.data = self.spec.recompile(self.model, self.data)
        m = self.model
        self.geom_handle = np.full(m.ngeom, -1, dtype=int)
        for h, b in self._bodies.items():
            for g in b.geoms:
                self.geom_handle[m.geom(g).id] = h
            if b.free:
                b.bid = m.body(b.name).id
                jid = m.body_jntadr[b.bid]
                b.qadr, b.dadr = int(m.jnt_qposadr[jid]), int(m.jnt_dofadr[jid])
        self._geom_handle_list = self.geom_handle.tolist()
        for hand in self._hands:
            hand.resolve(m, self.data)
        self._qfrc = self.data.qfrc_applied   # a view, valid while this data lives
        self._dirty = False
        mj.mj_forward(m, self.data)
        self._stale = False

    def _kinematics(self) -> None:
        """Geom and body frames for the current qpos (after resets, before the next step)."""
        m, d = self.compiled()
        if self._stale:
            mj.mj_kinematics(m, d)
            self._stale = False

    def set_solver_iterations(self, iterations: int) -> None:
        """pybullet's knob; MuJoCo's Newton solver keeps its iterations (it stops once converged)."""

    def close(self) -> None:
        self.model = self.data = None

    # ---- stepping and state -------------------------------------------------------------------------
    def step(self) -> None:
        if self._dirty:
            self._compile()
        d = self.data
        for hand in self._hands:
            hand.pre_step()
        t = d.time
        mj.mj_step(self.model, d)
        self._qfrc.fill(0.0)                  # torques last one step, as in pybullet
        self._stale = False
        if d.time <= t:                       # MuJoCo reset a bad state itself (mjWARN_BADQACC)
            self.diverged = True              # the run is garbage

    def save_state(self) -> int:
        m, d = self.compiled()
        spec = mj.mjtState.mjSTATE_INTEGRATION | mj.mjtState.mjSTATE_WARMSTART
        arr = np.empty(mj.mj_stateSize(m, spec))
        mj.mj_getState(m, d, arr, spec)
        key = len(self._states) + 1
        while key in self._states:
            key += 1
        self._states[key] = (spec, arr, [h.snapshot() for h in self._hands])
        return key

    def restore_state(self, state: int) -> None:
        m, d = self.compiled()
        spec, arr, hands = self._states[state]
        if self.sleep:   # the state holds no sleep: wake every body (a reset), then set the state
            mj.mj_resetData(m, d)
        mj.mj_setState(m, d, arr, spec)
        for h, snap in zip(self._hands, hands):
            h.restore(snap)
        d.warning[mj.mjtWarning.mjWARN_BADQACC].number = 0
        self.diverged = False
        # the state holds no contacts, forces or accelerations: without this, what is read before the
        # next step (contact forces, qacc) would be the previous trial's, and a reused world would
        # drift from a fresh one in the 7th digit, enough to flip a marginal grasp's label
        mj.mj_forward(m, d)
        self._stale = False

    def remove_state(self, state: int) -> None:
        self._states.pop(state, None)

    def drop_stale_contacts(self) -> None:
        """Nothing to drop: MuJoCo finds its contacts afresh every step."""

    # ---- bodies -------------------------------------------------------------------------------------
    def hand_body(self, model, base_pose: Pose, friction=None, base_servo: str = 'force', **kwargs):
        """The hand of model at base_pose (mujoco_hand.MujocoHand: the palm welded to a mocap target,
        rolling pairs as joint equalities, gravity compensated by the engine)."""
        from softhand_sim.engine.mujoco_hand import MujocoHand
        h = self._handle()
        self._bodies[h] = _Body(f'hand{h}', False)
        hand = MujocoHand(self, h, model, base_pose, friction, base_servo)
        self._hands.append(hand)
        self._dirty = True
        self._compile()
        return hand

    # ---- body queries -------------------------------------------------------------------------------
    def _frame(self, body: int) -> tuple:
        """(position, quaternion xyzw) of a free body's own frame from qpos (current, not last step's)."""
        self.compiled()
        b = self._bodies[body]
        if body in (h.body for h in self._hands):
            return next(h for h in self._hands if h.body == body).base_pose_raw()
        q = self.data.qpos[b.qadr:b.qadr + 7]
        return (float(q[0]), float(q[1]), float(q[2])), xyzw(q[3:7])

    def body_frame_pose(self, body: int) -> Pose:
        p, q = self._frame(body)
        return Pose(p, q)

    def body_pose(self, body: int) -> Pose:
        """The base inertial frame (centre of mass, principal axes where given), as pybullet reports it."""
        b = self._bodies[body]
        frame = self.body_frame_pose(body)
        return frame if b.local_inertial is None else frame * b.local_inertial

    def body_position(self, body: int) -> tuple:
        b = self._bodies[body]
        if b.local_inertial is None or not np.any(b.local_inertial.position):
            return self._frame(body)[0]
        return tuple(self.body_pose(body).position.tolist())

    def body_velocity(self, body: int) -> tuple:
        """(linear, angular) world velocity of the body frame (MuJoCo's free joint: angular is local)."""
        self.compiled()
        b = self._bodies[body]
        v = self.data.qvel[b.dadr:b.dadr + 6]
        r = Pose((0, 0, 0), self._frame(body)[1]).rotation()
        return tuple(v[:3].tolist()), tuple((r @ v[3:6]).tolist())

    def reset_body_frame(self, body: int, pose: Pose) -> None:
        self.compiled()
        b = self._bodies[body]
        d = self.data
        d.qpos[b.qadr:b.qadr + 3] = pose.position
        d.qpos[b.qadr + 3:b.qadr + 7] = wxyz(pose.quaternion)
        d.qvel[b.dadr:b.dadr + 6] = 0.0
        self._stale = True

    def reset_body(self, body: int, pose: Pose) -> None:
        """Place the base inertial frame (as body_pose reads it) at pose, at rest."""
        b = self._bodies[body]
        self.reset_body_frame(body, pose if b.local_inertial is None else pose * b.local_inertial.inverse())

    def remove_body(self, body: int) -> None:
        b = self._bodies.pop(body)
        if b.free:
            self.spec.delete(self.spec.body(b.name))
        else:
            for g in b.geoms:
                self.spec.delete(self.spec.geom(g))
        self._dirty = True

    def aabb(self, body: int) -> tuple:
        """World axis-aligned bounds of a body's geoms (from their bounding boxes)."""
        self._kinematics()
        m, d = self.model, self.data
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for g in np.flatnonzero(self.geom_handle == body):
            r = d.geom_xmat[g].reshape(3, 3)
            c = d.geom_xpos[g] + r @ m.geom_aabb[g, :3]
            e = np.abs(r) @ m.geom_aabb[g, 3:]
            lo, hi = np.minimum(lo, c - e), np.maximum(hi, c + e)
        return tuple(lo.tolist()), tuple(hi.tolist())

    # ---- contacts -----------------------------------------------------------------------------------
    def _contacts_of(self, body_a: int, body_b: int | None = None) -> list:
        """The last step's contacts of body_a (with body_b), body_a as A, as (geom of A, other handle,
        position, normal toward A, d1, d2, fn, f1, f2, distance). A is geom 2: the frame force acts on it;
        A is geom 1: minus that, written with n and d1 flipped and f2 negated, so that (d1 x d2) . n
        stays +1 (pybullet's sign rule then gives s = 1). Plain Python: a dozen contacts, where numpy's
        per-call cost exceeds the arithmetic."""
        m, d = self.compiled()
        if d.ncon == 0:
            return []
        con = d.contact
        gh = self._geom_handle_list
        sel = [(i, g1, g2) for i, (g1, g2) in enumerate(con.geom.tolist())
               if gh[g1] == body_a or gh[g2] == body_a]
        if body_b is not None:
            sel = [c for c in sel if gh[c[1]] == body_b or gh[c[2]] == body_b]
        if not sel:
            return []
        frame, pos, dist = con.frame.tolist(), con.pos.tolist(), con.dist.tolist()
        adr, efc = con.efc_address.tolist(), d.efc_force.tolist()
        out = []
        for i, g1, g2 in sel:
            fr, e = frame[i], adr[i]
            fn, f1, f2 = (efc[e], efc[e + 1], efc[e + 2]) if e >= 0 else (0.0, 0.0, 0.0)
            if gh[g2] == body_a:
                out.append((g2, gh[g1], pos[i], (fr[0], fr[1], fr[2]), (fr[3], fr[4], fr[5]),
                            (fr[6], fr[7], fr[8]), fn, f1, f2, dist[i]))
            else:
                out.append((g1, gh[g2], pos[i], (-fr[0], -fr[1], -fr[2]), (-fr[3], -fr[4], -fr[5]),
                            (fr[6], fr[7], fr[8]), fn, f1, -f2, dist[i]))
        return out

    def contact_points(self, body_a: int, body_b: int | None = None, link_of_geom=None) -> tuple:
        """The last step's contacts of body_a (with body_b), pybullet's tuple layout, body_a as A."""
        return tuple((0, body_a, o, -1 if link_of_geom is None else link_of_geom[g], -1, tuple(p), tuple(p),
                      n, ds, fn, f1, d1, f2, d2)
                     for g, o, p, n, d1, d2, fn, f1, f2, ds in self._contacts_of(body_a, body_b))

    def contact_generalized_forces(self) -> np.ndarray:
        """J^T f over the last step's contact rows (nv): the generalized forces of the contacts alone. The
        solver orders its rows equality, friction, limits, contacts; one C product over the last."""
        if self._dirty:
            self._compile()
        m, d = self.model, self.data
        first = d.ne + d.nf + d.nl
        if d.nefc == first:
            return np.zeros(m.nv)
        f = d.efc_force.copy()
        f[:first] = 0.0
        out = np.empty(m.nv)
        mj.mj_mulJacTVec(m, d, out, f)
        return out

    def min_distance(self, body_a: int, body_b: int, max_distance: float = 0.0) -> float:
        """Smallest signed distance between the geoms of two bodies (negative = penetration); inf beyond
        max_distance."""
        self._kinematics()
        m, d = self.model, self.data
        ga = np.flatnonzero(self.geom_handle == body_a)
        gb = np.flatnonzero(self.geom_handle == body_b)
        cap = max_distance + 1e-6
        best = min((mj.mj_geomDistance(m, d, int(i), int(j), cap, None) for i in ga for j in gb),
                   default=math.inf)
        return best if best <= max_distance else math.inf
