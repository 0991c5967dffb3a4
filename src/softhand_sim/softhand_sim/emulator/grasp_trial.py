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

``GraspTrialWorld`` keeps one pybullet world (plane, hand, current object) and resets it between
trials with saveState/restoreState (reloading a world costs ~50 ms a trial).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import numpy as np

from softhand_sim.emulator.hand_emulator import HandEmulator, SimulationExploded
from softhand_sim.engine import physics
from softhand_sim.hand.model import HandModel, load_hand_model
from softhand_sim.poses import Pose

PARK_POSE = Pose((0.0, 0.0, 2.0))     # where the hand waits between trials, far from the plane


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
    """One pybullet world (plane, hand, object) reused across trials.

    hand: hand name, URDF path or HandModel. client: an existing client id, taken over (the world resets
    it with resetSimulation whenever the object changes); default a new DIRECT client owned and closed by
    this world, with `solver_iterations`. emulator_kwargs go to HandEmulator.
    """

    def __init__(self, hand, *, client: int | None = None, gui: bool = False, plane_friction: float = 0.5,
                 settings: TrialSettings | None = None, solver_iterations: int = physics.SOLVER_ITERATIONS,
                 **emulator_kwargs):
        self.model = hand if isinstance(hand, HandModel) else load_hand_model(hand)
        self.settings = settings or TrialSettings()
        self._own_client = client is None
        self.cid = physics.make_client(gui=gui, solver_iterations=solver_iterations) if client is None \
            else int(client)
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
        physics.reset_world(self.cid, self._solver_iterations)
        self.plane = physics.load_plane(self.cid, self._plane_friction)
        self.emulator = HandEmulator(self.cid, self.model, PARK_POSE, **self._emulator_kwargs)
        self._obj_body = None
        self._state = None
        if obj is None:
            return
        self._obj_body = obj.spawn(self.cid, obj.rest_pose())
        for _ in range(300):                 # let the object settle on the plane (0.3 s)
            physics.step(self.cid)
        self._rest_z = float(physics.body_pose(self.cid, self._obj_body).position[2])
        self._state = physics.save_state(self.cid)

    def _prepare(self, obj) -> None:
        key = (getattr(obj, 'id', None), id(obj) if getattr(obj, 'id', None) is None else None)
        if key != self._obj_key or self._state is None:
            self._build(obj)
            self._obj_key = key
        physics.restore_state(self.cid, self._state)

    def run(self, obj, grasp: Pose, *, seed: int = 0, shake: bool = False, on_step=None) -> TrialResult:
        """One trial of `grasp` (pose of H in the object frame) on `obj` (ObjectSpec-like).

        on_step(phase, emulator), if given, is called after every control step; phase is one of
        'settle', 'close', 'lift', 'hold', 'shake' (for measurements such as hold jitter)."""
        wall0 = time.perf_counter()
        st = self.settings
        self._prepare(obj)
        em, cid, body = self.emulator, self.cid, self._obj_body
        # restoreState resets pybullet, not the emulator's clock: its wrist paths run on absolute time,
        # so a reused world would differ from a fresh one in the last digits; from 0 it is bit-identical
        em.reset_clock()
        obj_pose = obj.rest_pose()
        base = obj_pose * grasp * Pose.from_matrix(self.model.T_base_grasp).inverse()
        t_start = em.time
        acc = {'pen': 0.0}

        def result(success, reason, shake_ok=None, exploded=False, contact_count=0, slip=0.0, closed_q=None):
            hand_rise = float(em.base_pose().position[2] - base.position[2])
            rise = float(physics.body_pose(cid, body).position[2] - self._rest_z)
            return TrialResult(bool(success), rise, hand_rise, rise - (hand_rise - st.threshold), float(slip),
                               int(contact_count), acc['pen'], em.time - t_start, time.perf_counter() - wall0,
                               shake_ok, reason, float(em.tendon_force[0]) if em.tendon_force else 0.0,
                               exploded, closed_q)

        if _hand_lowest_z(self.model, base) < -0.002:
            return result(False, 'hand_in_ground: the open hand intersects the plane at this grasp')
        em.set_base_pose(base)
        em.reset_state()
        depth = -physics.min_distance(cid, em.body_id, body)
        if depth > st.max_start_penetration:
            acc['pen'] = depth
            return result(False, f'hand_in_object: the open hand overlaps the object by '
                                 f'{depth * 1000:.1f} mm')

        def steps(duration, stop=None, phase=''):
            n = max(1, int(round(duration / em.control_dt)))
            for _ in range(n):
                em.control_step()
                if on_step is not None:
                    on_step(phase, em)
                cs = physics.contact_points(cid, em.body_id, body)
                for c in cs:
                    acc['pen'] = max(acc['pen'], -c[8])
                if not all(abs(v) < 100.0 for v in physics.body_position(cid, body)):   # NaN fails too
                    raise SimulationExploded('the object left the world (non-finite or > 100 m)')
                if stop is not None and stop(cs):
                    return True
            return False

        def palm_coords():       # the object's CoM in the palm frame, R^T (p - o), plain tuples per step
            o, (x, y, z, w) = em.hand.base_pose_raw()
            p = physics.body_position(cid, body)
            return np.array(physics.quat_rotate((-x, -y, -z, w), (p[0] - o[0], p[1] - o[1], p[2] - o[2])))

        try:
            steps(st.settle_time, phase='settle')
            em.command_synergy(st.sigma)
            t_close = em.time

            def closed(_cs):
                if em.time - t_close < st.close_min_time:
                    return False
                _, dq = em.underactuated_state()
                return float(np.abs(dq).max()) < st.still_joint_speed
            steps(st.close_time, closed, 'close')
            n_contacts = len(physics.contact_points(cid, em.body_id, body))
            names, q_now, _, _ = em.joint_state()
            closed_q = {n: float(v) for n, v in zip(names, q_now) if n not in self.model.actuated}
            p_grasp = palm_coords()
            lift = Pose(base.position + [0.0, 0.0, st.lift_height], base.quaternion)
            em.command_wrist(lift, st.lift_time)

            def lagging(_cs):
                hand_rise = em.hand.base_pose_raw()[0][2] - base.position[2]
                rise = physics.body_position(cid, body)[2] - self._rest_z
                return hand_rise - rise > st.threshold
            if steps(st.lift_time, lagging, 'lift'):
                return result(False, 'dropped: the object lagged the hand by more than the threshold',
                              contact_count=n_contacts, slip=float(np.linalg.norm(palm_coords() - p_grasp)),
                              closed_q=closed_q)
            still = {'since': None, 'prev': palm_coords()}

            def held(_cs):
                if lagging(_cs):
                    return True
                p = palm_coords()
                v = float(np.linalg.norm(p - still['prev'])) / em.control_dt
                still['prev'] = p
                if v > st.still_speed:
                    still['since'] = None
                elif still['since'] is None:
                    still['since'] = em.time
                return still['since'] is not None and em.time - still['since'] >= st.still_time
            steps(st.hold_time, held, 'hold')
            # the paper's measurements end here, at the end of the lift and hold (before any shake)
            slip = float(np.linalg.norm(palm_coords() - p_grasp))
            r = result(False, '', contact_count=n_contacts, slip=slip, closed_q=closed_q)
            if r.lift_margin <= 0:
                r.reason = 'dropped during the hold'
                return r
            r.success, r.reason = True, 'held'
            if shake:
                ang = float(np.random.default_rng(seed).uniform(0, math.pi))
                d = np.array([math.cos(ang), math.sin(ang), 0.0]) * st.shake_amplitude
                half = st.shake_period / 2
                legs = [(sgn * d, half) for _ in range(st.shake_cycles) for sgn in (1.0, -1.0)]
                for off, dur in legs + [(0.0 * d, half + 0.1)]:   # back to the lift pose, then settle
                    em.command_wrist(Pose(lift.position + off, lift.quaternion), half)
                    if steps(dur, lagging, phase='shake'):
                        break                       # dropped: the outcome is certain
                after = result(True, '', closed_q=closed_q)
                r.shake_survived = bool(after.lift_margin > 0)
                r.reason = 'held' if r.shake_survived else 'held; dropped during the shake'
                r.sim_time, r.wall_time = after.sim_time, after.wall_time
            return r
        except SimulationExploded as e:
            self._obj_key = None           # rebuild the world for the next trial
            return result(False, f'exploded: {e}', exploded=True)

    def close(self) -> None:
        if self.emulator is not None:
            self.emulator.close()
        if self._own_client:
            physics.disconnect(self.cid)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def grasp_trial(hand, obj, grasp: Pose, *, seed: int = 0, shake: bool = False, client: int | None = None,
                settings: TrialSettings | None = None, world: GraspTrialWorld | None = None,
                **emulator_kwargs) -> TrialResult:
    """Run one grasp trial. hand: name, URDF path or HandModel; obj: ObjectSpec-like (spawn, rest_pose,
    mass, id); grasp: pose of the grasp frame H in the object frame. Pass `world` to reuse one."""
    if world is not None:
        return world.run(obj, grasp, seed=seed, shake=shake)
    with GraspTrialWorld(hand, client=client, settings=settings, **emulator_kwargs) as w:
        return w.run(obj, grasp, seed=seed, shake=shake)
