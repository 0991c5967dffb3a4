"""The paper's grasp trial (Sect. 7.2) as a function, and a reusable world for database builds.

Object on a plane under gravity, hand at the given grasp, close, lift 0.2 m over 1 s, hold. Success when
the object's CoM rose with the hand: object_rise >= hand_rise - 0.1 m (the 2016 scripts failed a grasp
when the hand rose more than 0.1 m more than the object). The trial stops early once the outcome is
certain: a failure as soon as the object lags the hand by more than the threshold (it cannot catch up),
a success once the lift is done and the object has been still in the hand for ``still_time``.
A grasp holds by contact and friction alone; nothing attaches the object to the hand. A grasp whose open
hand intersects the plane or overlaps the object by more than 5 mm is refused without simulating it
(the planner filters such candidates; simulating them only blows up the solver).

Measurements: success, object_rise, hand_rise, lift_margin and slip are taken at the end of the lift
and hold, *before* any shake; the shake (``shake=True``) only sets shake_survived (the object still
within the threshold of the hand after it). A grasp that drops the object during the shake is a
success that did not survive the shake. ``closed_q`` is the hand's joint configuration once closed on
the object (before the lift), for environment checks of the closed hand (the object stops the fingers).

``GraspTrialWorld`` keeps one physics world (plane, hand, current object) of either engine and resets it
between trials with a saved state (reloading a world costs ~50 ms a trial). pybullet's restoreState
restores the bodies but not the contact cache, so the state is saved with nothing touching and the contacts a
trial left are dropped before the next: a reused world repeats a fresh one bit for bit.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import numpy as np

from softhand_sim.emulator.hand_emulator import HandEmulator, SimulationExploded
from softhand_sim.engine import DEFAULT_ENGINE, as_world, make_world, physics
from softhand_sim.hand.model import HandModel, load_hand_model
from softhand_sim.poses import Pose

PARK_POSE = Pose((0.0, 0.0, 2.0))     # where the hand waits between trials, far from the plane
OBJECT_PARK = Pose((5.0, 5.0, 5.0))   # where the object waits in the saved state, far from both


@dataclass
class TrialSettings:
    settle_time: float = 0.05          # s, before closing
    close_time: float = 1.0            # s, at most; closing ends early once the fingers are still
    close_min_time: float = 0.55       # s, the tendon servo needs 0.5 s from 0 to 1
    still_joint_speed: float = 0.05    # rad/s, "fingers still"
    lift_height: float = 0.2           # m
    lift_time: float = 1.0             # s
    hold_time: float = 0.5             # s, at most
    still_time: float = 0.1            # s, object still relative to the palm: success is certain
    still_speed: float = 0.01          # m/s
    threshold: float = 0.1             # m, allowed lag of the object behind the hand
    max_start_penetration: float = 0.005   # m, deeper hand-object overlap at the start: refused
    sigma: float = 1.0                 # synergy command for the grasp
    shake_amplitude: float = 0.05      # m
    shake_period: float = 0.3          # s per back-and-forth
    shake_cycles: int = 2


@dataclass
class TrialResult:
    success: bool
    object_rise: float          # m, CoM height gain at the end
    hand_rise: float            # m
    lift_margin: float          # m, object_rise - (hand_rise - threshold): > 0 is a success
    slip: float                 # m, object CoM displacement in the palm frame from grasp to end
    contact_count: int          # hand-object contact points once the hand has closed
    peak_penetration: float     # m, deepest hand-object penetration seen
    sim_time: float             # s simulated
    wall_time: float            # s
    shake_survived: bool | None
    reason: str
    tendon_force: float = 0.0   # final tendon tension
    exploded: bool = False
    closed_q: dict | None = None  # {joint: rad} of the closed hand on the object, before the lift

    def as_dict(self) -> dict:
        return asdict(self)


def _hand_lowest_z(model: HandModel, base: Pose) -> float:
    """Lowest world z of the open hand's collision shapes at base (boxes exactly, others by radius)."""
    low = math.inf
    t_w = base.matrix()
    for s in model.collision_geometry():
        t = t_w @ s.T_base_shape
        if s.kind == 'box':
            half = np.asarray(s.size) / 2.0
            corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
            low = min(low, float((corners @ t[:3, :3].T + t[:3, 3])[:, 2].min()))
        else:
            r = s.size[0]
            half_len = s.size[1] / 2 if len(s.size) > 1 else 0.0
            ends = t[:3, 3] + np.outer([-1, 1], t[:3, 2] * half_len)
            low = min(low, float(ends[:, 2].min()) - r)
    return low


class GraspTrialWorld:
    """One physics world (plane, hand, object) reused across trials.

    hand: hand name, URDF path or HandModel. engine: 'pybullet' (default) or 'mujoco'. client: an
    existing World or pybullet client id, taken over (the world is emptied whenever the object changes);
    default a new world of `engine` owned and closed by this one, with `solver_iterations` (pybullet's;
    MuJoCo keeps its own settings). emulator_kwargs go to HandEmulator.
    """

    def __init__(self, hand, *, client: int | None = None, gui: bool = False, plane_friction: float = 0.5,
                 settings: TrialSettings | None = None, solver_iterations: int = physics.SOLVER_ITERATIONS,
                 engine: str = DEFAULT_ENGINE, **emulator_kwargs):
        self.model = hand if isinstance(hand, HandModel) else load_hand_model(hand)
        self.settings = settings or TrialSettings()
        self._own_client = client is None
        if client is None:
            kw = {'gui': gui, 'solver_iterations': solver_iterations} if engine == 'pybullet' else {}
            self.world = make_world(engine, **kw)
        else:
            self.world = as_world(client)
        self.engine = self.world.engine
        self.cid = getattr(self.world, 'cid', self.world)
        self._plane_friction = plane_friction
        self._solver_iterations = solver_iterations
        self._emulator_kwargs = emulator_kwargs
        self.emulator = None
        self._obj_key = None
        self._obj_body = None
        self._state = None
        self._rest_z = 0.0
        self._build(None)

    def _build(self, obj) -> None:
        """(Re)build the world in a fixed order (plane, hand, object) so that every trial of an object
        starts from the same saved state whatever ran before (determinism)."""
        if self.emulator is not None:
            self.emulator.close()
        w = self.world
        w.reset(self._solver_iterations)
        self.plane = w.load_plane(self._plane_friction)
        self.emulator = HandEmulator(w, self.model, PARK_POSE, **self._emulator_kwargs)
        self._obj_body = None
        self._state = None
        if obj is None:
            return
        self._obj_body = obj.spawn(w if w.engine != 'pybullet' else self.cid, obj.rest_pose())
        for _ in range(300):                 # let the object settle on the plane (0.3 s)
            w.step()
        self._settled = w.body_pose(self._obj_body)
        self._rest_z = float(self._settled.position[2])
        # the state is saved with nothing touching: a trial starts from contacts made afresh, never
        # from the contact cache (warm-start impulses) of whatever ran before
        w.reset_body(self._obj_body, OBJECT_PARK)
        w.drop_stale_contacts()
        self._state = w.save_state()

    def _prepare(self, obj) -> None:
        """The world as built: restored with every body apart, the previous trial's contacts dropped,
        then the object placed where it settled, at rest."""
        key = (getattr(obj, 'id', None), id(obj) if getattr(obj, 'id', None) is None else None)
        if key != self._obj_key or self._state is None:
            self._build(obj)
            self._obj_key = key
        w = self.world
        w.restore_state(self._state)
        w.drop_stale_contacts()
        w.reset_body(self._obj_body, self._settled)

    def run(self, obj, grasp: Pose, *, seed: int = 0, shake: bool = False, on_step=None) -> TrialResult:
        """One trial of `grasp` (pose of H in the object frame) on `obj` (ObjectSpec-like).

        on_step(phase, emulator), if given, is called after every control step; phase is one of
        'settle', 'close', 'lift', 'hold', 'shake' (for measurements such as hold jitter)."""
        wall0 = time.perf_counter()
        self._prepare(obj)
        # restoreState resets pybullet, not the emulator's clock: its wrist paths run on absolute time,
        # so a reused world would differ from a fresh one in the last digits; from 0 it is bit-identical
        self.emulator.reset_clock()
        base = obj.rest_pose() * grasp * Pose.from_matrix(self.model.T_base_grasp).inverse()
        trial = _Trial(self, base, on_step, wall0)
        refused = trial.refusal()
        if refused is not None:
            return refused
        try:
            trial.settle()
            trial.close_hand()
            if trial.lift():
                return trial.result(False, 'dropped: the object lagged the hand by more than the threshold',
                                    slip=trial.slip())
            r = trial.hold()
            if r.success and shake:
                trial.shake(r, seed)
            return r
        except SimulationExploded as e:
            self._obj_key = None           # rebuild the world for the next trial
            return trial.result(False, f'exploded: {e}', exploded=True, contact_count=0, slip=0.0,
                                closed_q=None)

    def close(self) -> None:
        if self.emulator is not None:
            self.emulator.close()
        if self._own_client:
            self.world.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _Trial:
    """One trial in a GraspTrialWorld, a method per phase: refusal (before simulating), settle,
    close_hand, lift, hold, shake. Each phase steps the emulator at most its settings' duration and
    stops early once its outcome is certain."""

    def __init__(self, world: GraspTrialWorld, base: Pose, on_step, wall0: float):
        self.world, self.st, self.em = world, world.settings, world.emulator
        self.w, self.body = world.world, world._obj_body
        self.base, self.on_step, self.wall0 = base, on_step, wall0
        self.t_start = self.em.time
        self.pen = 0.0                 # deepest penetration of the hand into the object so far
        self.n_contacts = 0
        self.closed_q = None
        self.p_grasp = None            # the object's CoM in the palm frame once closed
        self.lift_pose = None

    def result(self, success, reason, shake_ok=None, exploded=False, contact_count=None, slip=0.0,
               closed_q=...) -> TrialResult:
        em, st = self.em, self.st
        hand_rise = float(em.base_pose().position[2] - self.base.position[2])
        rise = float(self.w.body_pose(self.body).position[2] - self.world._rest_z)
        return TrialResult(bool(success), rise, hand_rise, rise - (hand_rise - st.threshold), float(slip),
                           int(self.n_contacts if contact_count is None else contact_count), self.pen,
                           em.time - self.t_start, time.perf_counter() - self.wall0, shake_ok, reason,
                           float(em.tendon_force[0]) if em.tendon_force else 0.0, exploded,
                           self.closed_q if closed_q is ... else closed_q)

    def refusal(self) -> TrialResult | None:
        """A grasp whose open hand is in the plane or in the object is refused without simulating it."""
        em = self.em
        if _hand_lowest_z(self.world.model, self.base) < -0.002:
            return self.result(False, 'hand_in_ground: the open hand intersects the plane at this grasp',
                               contact_count=0, closed_q=None)
        em.set_base_pose(self.base)
        em.reset_state()
        depth = -self.w.min_distance(em.body_id, self.body)
        if depth > self.st.max_start_penetration:
            self.pen = depth
            return self.result(False, f'hand_in_object: the open hand overlaps the object by '
                                      f'{depth * 1000:.1f} mm', contact_count=0, closed_q=None)
        return None

    def steps(self, duration, stop=None, phase='') -> bool:
        """Control steps for ``duration`` s of sim time; True when ``stop(contacts)`` ended them early."""
        em, w, body = self.em, self.w, self.body
        n = max(1, int(round(duration / em.control_dt)))
        for _ in range(n):
            em.control_step()
            if self.on_step is not None:
                self.on_step(phase, em)
            cs = w.contact_points(em.body_id, body)
            for c in cs:
                self.pen = max(self.pen, -c[8])
            if not all(abs(v) < 100.0 for v in w.body_position(body)):   # NaN fails too
                raise SimulationExploded('the object left the world (non-finite or > 100 m)')
            if stop is not None and stop(cs):
                return True
        return False

    def palm_coords(self) -> np.ndarray:
        """The object's CoM in the palm frame, R^T (p - o), from plain tuples (it runs every step)."""
        o, (x, y, z, w) = self.em.hand.base_pose_raw()
        p = self.w.body_position(self.body)
        return np.array(physics.quat_rotate((-x, -y, -z, w), (p[0] - o[0], p[1] - o[1], p[2] - o[2])))

    def slip(self) -> float:
        return float(np.linalg.norm(self.palm_coords() - self.p_grasp))

    def lagging(self, _cs=None) -> bool:
        """The object lags the hand by more than the threshold: it cannot catch up (a failure)."""
        hand_rise = self.em.hand.base_pose_raw()[0][2] - self.base.position[2]
        rise = self.w.body_position(self.body)[2] - self.world._rest_z
        return hand_rise - rise > self.st.threshold

    def settle(self) -> None:
        self.steps(self.st.settle_time, phase='settle')

    def close_hand(self) -> None:
        """Close at the synergy until the fingers stop; record the contacts and the closed hand."""
        em, st = self.em, self.st
        em.command_synergy(st.sigma)
        t_close = em.time

        def closed(_cs):
            if em.time - t_close < st.close_min_time:
                return False
            _, dq = em.underactuated_state()
            return float(np.abs(dq).max()) < st.still_joint_speed
        self.steps(st.close_time, closed, 'close')
        self.n_contacts = len(self.w.contact_points(em.body_id, self.body))
        names, q_now, _, _ = em.joint_state()
        self.closed_q = {n: float(v) for n, v in zip(names, q_now) if n not in self.world.model.actuated}
        self.p_grasp = self.palm_coords()

    def lift(self) -> bool:
        """Raise the hand ``lift_height`` in ``lift_time``; True when the object was dropped."""
        st = self.st
        self.lift_pose = Pose(self.base.position + [0.0, 0.0, st.lift_height], self.base.quaternion)
        self.em.command_wrist(self.lift_pose, st.lift_time)
        return self.steps(st.lift_time, self.lagging, 'lift')

    def hold(self) -> TrialResult:
        """Hold until the object has been still in the hand for still_time; the paper's measurements
        end here, before any shake."""
        em, st = self.em, self.st
        still = {'since': None, 'prev': self.palm_coords()}

        def held(_cs):
            if self.lagging(_cs):
                return True
            p = self.palm_coords()
            v = float(np.linalg.norm(p - still['prev'])) / em.control_dt
            still['prev'] = p
            if v > st.still_speed:
                still['since'] = None
            elif still['since'] is None:
                still['since'] = em.time
            return still['since'] is not None and em.time - still['since'] >= st.still_time
        self.steps(st.hold_time, held, 'hold')
        r = self.result(False, '', slip=self.slip())
        if r.lift_margin <= 0:
            r.reason = 'dropped during the hold'
            return r
        r.success, r.reason = True, 'held'
        return r

    def shake(self, r: TrialResult, seed: int) -> None:
        """Shake the held object (shake_cycles of shake_amplitude along a seeded horizontal direction)
        and set r.shake_survived; success, margin and slip stay as the hold measured them."""
        st = self.st
        ang = float(np.random.default_rng(seed).uniform(0, math.pi))
        d = np.array([math.cos(ang), math.sin(ang), 0.0]) * st.shake_amplitude
        half = st.shake_period / 2
        legs = [(sgn * d, half) for _ in range(st.shake_cycles) for sgn in (1.0, -1.0)]
        for off, dur in legs + [(0.0 * d, half + 0.1)]:   # back to the lift pose, then settle
            self.em.command_wrist(Pose(self.lift_pose.position + off, self.lift_pose.quaternion), half)
            if self.steps(dur, self.lagging, phase='shake'):
                break                       # dropped: the outcome is certain
        after = self.result(True, '', contact_count=0, slip=0.0)
        r.shake_survived = bool(after.lift_margin > 0)
        r.reason = 'held' if r.shake_survived else 'held; dropped during the shake'
        r.sim_time, r.wall_time = after.sim_time, after.wall_time


def grasp_trial(hand, obj, grasp: Pose, *, seed: int = 0, shake: bool = False, client: int | None = None,
                settings: TrialSettings | None = None, world: GraspTrialWorld | None = None,
                engine: str = DEFAULT_ENGINE, **emulator_kwargs) -> TrialResult:
    """Run one grasp trial. hand: name, URDF path or HandModel; obj: ObjectSpec-like (spawn, rest_pose,
    mass, id); grasp: pose of the grasp frame H in the object frame; engine: 'pybullet' or 'mujoco'.
    Pass `world` to reuse one."""
    if world is not None:
        return world.run(obj, grasp, seed=seed, shake=shake)
    with GraspTrialWorld(hand, client=client, settings=settings, engine=engine, **emulator_kwargs) as w:
        return w.run(obj, grasp, seed=seed, shake=shake)
