"""The pick-from-shelf state machine (competition task 2; paper Sect. 7.2, online phase).

Plain Python, no rclpy: the task node feeds it observations (sim time, wall time, the pose of the grasp
frame H, the objects' poses from the simulator's scene, service replies) and executes what it returns
(a target pose of H, a synergy command, a request to the planner). Every pose is of the grasp frame H
(z out of the palm toward the object, y along the fingers) in the world frame; the node converts to the
hand base with the hand model's T_base_grasp.

One attempt, after the 2016 team's machine (reference competition.md):

    wait -> select -> parking -> aligning -> approaching -> grasping -> lifting -> withdrawing
         -> moving -> releasing -> verifying -> select ...

- select: remaining objects (still on the shelf, not given up), front-most first; ask the planner for
  each until one has a grasp not tried yet. None for any: done, saying why.
- parking: rotate to the grasp orientation at a safe pose in front of the shelf (x <= safe_x).
- aligning: straight to the pre-grasp, ``standoff`` behind the grasp along -z of H; for a top grasp
  under the shelf's top (softhand_planner.scene.approach, the planner's rule too) in front of the shelf,
  raised ``SLIDE_DROP`` above the grasp.
- approaching: straight line to the grasp (a slid top grasp: level into the shelf, then down).
  grasping: close. lifting: +``lift`` in world z, at least what the planner checked (``lip_clear``) and
  more only where the whole hand (``hand_points``; without them a top grasp's ``palm_back``) has room
  under the shelf's top; the object must have risen with the hand, and a sagging object is lifted on
  (within that room and ``lift_max``) until it clears the shelf's lip. withdrawing: back along the
  approach line (a slid grasp: level), out to the safe pose (raised).
- moving: above the box; the object counts as dropped when more than ``drop_distance`` from the palm.
- releasing: open, then shake along the palm normal so the object falls. verifying: the simulator's
  scene must show the object at rest inside the box: +5.
- recovering (after a failed grasp): a raised hand in the shelf first sets the object back down at
  the grasp; open on a ramp; back out of the shelf along the approach line (once withdrawing, straight
  on out, never back in); the object is tried again with its next grasp (grasps are remembered in
  the object frame, so a moved object does not get the same grasp twice) until ``max_attempts``.
- failed: the simulator reset (its clock went back, or the hand jumped: a reset puts it back at the
  start, farther than the servoed wrist can move between two observations), it stopped advancing,
  or the planner did not answer after bounded retries. Nothing waits without a bound.

Motion targets are min-jerk interpolations (position lerp, quaternion slerp) evaluated on a motion clock
that advances with sim time but at most ``max_motion_step`` per update, so a starved task moves slower,
never in jumps. Determinism: the same observations give the same commands.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from softhand_planner.scene.approach import SLIDE_DROP, ApproachRule
from softhand_sim.hand.model import axis_angle_matrix
from softhand_sim.poses import Pose, matrix_to_quat, min_jerk, rotation_angle
from softhand_sim.world.scenes import LIP_CLEAR
from softhand_task.machine.planner_exchange import (
    GiveUp,
    NoGraspLeft,
    PlannerExchange,
    PlanReply,
    PlanRequest,
)

LIFT_TOLERANCE = 0.003   # m a grasp from the front may rise above lip_clear: the shelf profile's planner
                         # clearance (-3 mm) lets the raised hand touch that much

POINTS_PER_OBJECT = 5   # competition scoring: +5 per object extracted and placed in the box


class State(StrEnum):
    WAIT = 'wait'
    SELECT = 'select'
    PARKING = 'parking'
    ALIGNING = 'aligning'
    APPROACHING = 'approaching'
    GRASPING = 'grasping'
    LIFTING = 'lifting'
    WITHDRAWING = 'withdrawing'
    MOVING = 'moving'
    RELEASING = 'releasing'
    VERIFYING = 'verifying'
    RECOVERING = 'recovering'
    DONE = 'done'
    FAILED = 'failed'


FINAL_STATES = (State.DONE, State.FAILED)
# states in which the hand holds (or is about to hold) the object
_CARRYING = (State.LIFTING, State.WITHDRAWING, State.MOVING)


class TaskError(ValueError):
    """Bad configuration or bad input to the state machine."""


@dataclass(frozen=True)
class TaskGeometry:
    """The fixed geometry the task needs, in the world frame (metres).

    shelf_lo/hi: the shelf's inner space (objects inside it are still to be picked); box_lo/hi: the box's
    inner space from its bottom to its rim; safe_x: the hand parks and turns at x <= safe_x, clear of the
    shelf front; drop_height: height of H above the box rim when releasing; slide / slide_entry: the
    scene's slid approach of top grasps (softhand_planner.scene.approach; None: none).
    """

    shelf_lo: tuple
    shelf_hi: tuple
    box_lo: tuple
    box_hi: tuple
    safe_x: float
    drop_height: float = 0.3
    slide: tuple | None = None
    slide_entry: float | None = None

    @classmethod
    def from_scene(cls, scene, clearance: float = 0.3, drop_height: float = 0.3) -> TaskGeometry:
        """From a softhand_sim.world.scenes Scene with 'shelf' and 'box' regions and 'box_*' fixtures.

        clearance: distance kept between H and the shelf front while turning (about the hand's length
        from palm centre to fingertip, 0.235 m, plus a margin)."""
        try:
            shelf, box = scene.regions['shelf'], scene.regions['box']
        except KeyError as exc:
            raise TaskError(f'scene {scene.name!r} has no {exc} region: not a shelf scene') from None
        rim = max(fx.pose.position[2] + 0.5 * fx.size[2] for fx in scene.fixtures
                  if fx.name.startswith('box_'))
        return cls((shelf.x[0], shelf.y[0], shelf.z), (shelf.x[1], shelf.y[1], shelf.z + shelf.height),
                   (box.x[0], box.y[0], box.z), (box.x[1], box.y[1], float(rim)),
                   float(shelf.x[0] - clearance), float(drop_height), scene.slide, scene.slide_entry)

    def in_shelf(self, p, margin: float = 0.03) -> bool:
        return _inside(p, self.shelf_lo, self.shelf_hi, margin)

    def in_box(self, p, margin: float = 0.0) -> bool:
        return _inside(p, self.box_lo, self.box_hi, margin)

    def box_drop_point(self) -> np.ndarray:
        lo, hi = np.asarray(self.box_lo), np.asarray(self.box_hi)
        return np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), hi[2] + self.drop_height])


def _inside(p, lo, hi, margin) -> bool:
    p = np.asarray(p, dtype=float)
    return bool(np.all(p >= np.asarray(lo) - margin) and np.all(p <= np.asarray(hi) + margin))


@dataclass(frozen=True)
class TaskConfig:
    """Timings (s of sim time unless marked wall), distances (m) and limits of the task."""

    max_attempts: int = 3          # grasps tried per object before giving it up
    standoff: float = 0.10         # pre-grasp distance behind the grasp, along -z of H
    lift: float = 0.07             # raise after closing (the 2016 machine: +7 cm)
    t_park: float = 1.0            # the 2016 timings: parking 1 s, approach 1.5 s, close 1 s,
    t_align: float = 1.0           # raise 0.5 s, move 1 s
    t_approach: float = 1.5
    t_close: float = 1.0
    t_hold: float = 0.3            # keep the hand closed still before lifting
    t_lift: float = 0.5
    t_withdraw: float = 1.5
    t_move: float = 2.0
    t_open: float = 0.6
    shakes: int = 2                # two 15 cm shakes (2016)
    shake_amplitude: float = 0.15
    t_shake: float = 0.3           # one leg of a shake
    release_rounds: int = 2        # an object still on the open hand after the shakes (a drill hooked
                                   # on the thumb): palm turned down and shaken again, this often
    cling_distance: float = 0.15   # m from the palm: the released object still clings to the hand
    settle_timeout: float = 1.5    # extra sim time for the palm to reach a motion's end
    verify_timeout: float = 3.0    # sim time for the released object to come to rest
    v_max: float = 0.4             # m/s and rad/s caps that stretch long motions
    w_max: float = 1.5
    drop_distance: float = 0.2     # object farther than this from the palm: dropped (2016 rule)
    lift_check: float = 0.025      # the object must rise at least this much with the hand
    lip_clear: float = LIP_CLEAR   # rise that carries the object over the shelf's lip;
    lift_max: float = 0.12         # a sagging object is lifted further, the hand at most this high
    palm_back: float = 0.040       # the hand's back above H from above (the palm is 38 mm thick): a top
                                   # grasp lifts no closer than this to the shelf's top
    reach_tol: float = 0.03        # palm within this distance (m) and
    reach_angle: float = 0.25      # this angle (rad) of a motion's end counts as arrived
    rest_speed: float = 0.02       # m/s: a released object slower than this is at rest
    sigma_open: float = 0.0
    sigma_closed: float = 1.0
    planner_timeout: float = 20.0  # wall s without a sign of progress on a planner request
    planner_retries: int = 3       # further tries after a timeout or an error, then fail
    planner_retry_delay: float = 2.0   # wall s between tries
    sim_timeout: float = 10.0      # wall s without sim time advancing while working: fail
    max_motion_step: float = 0.05  # s of motion time per update at most
    same_grasp_distance: float = 0.01  # object-frame grasps this close (m and 0.2 rad) are the same
    same_grasp_angle: float = 0.2
    reset_jump: float = 0.15       # the palm moved farther than this plus 1 m/s x dt between two
                                   # observations: the servoed wrist cannot, so the simulator was reset

    def __post_init__(self):
        for name, value in self.__dict__.items():
            if isinstance(value, float) and not math.isfinite(value):
                raise TaskError(f'{name} must be finite, got {value}')
        if self.max_attempts < 1:
            raise TaskError(f'max_attempts must be >= 1, got {self.max_attempts}')
        if self.release_rounds < 0:
            raise TaskError(f'release_rounds must be >= 0, got {self.release_rounds}')
        for name in ('t_park', 't_align', 't_approach', 't_close', 't_lift', 't_withdraw', 't_move',
                     't_open', 't_shake', 'v_max', 'w_max', 'planner_timeout', 'sim_timeout',
                     'max_motion_step', 'drop_distance'):
            if getattr(self, name) <= 0.0:
                raise TaskError(f'{name} must be > 0, got {getattr(self, name)}')
        if self.planner_retries < 0 or self.shakes < 0:
            raise TaskError('planner_retries and shakes must be >= 0')


@dataclass
class Observation:
    """What the node saw at one update: sim time t, wall (monotonic) time, the pose of H (None before
    the first wrist pose), every task object's pose from the simulator's scene, and whether the node
    noticed that the simulator was reset."""

    t: float
    wall: float
    palm: Pose | None
    objects: dict
    sim_reset: bool = False


@dataclass
class Command:
    """What the node executes now: H target (None: leave the hand alone), synergy (None: unchanged),
    and a planner request to send (answer it with ShelfTask.on_plan)."""

    palm_target: Pose | None = None
    synergy: float | None = None
    request: PlanRequest | None = None


class Result(StrEnum):
    """What became of one object (the summary's ``result``)."""

    NOT_TRIED = 'not tried'
    IN_PROGRESS = 'in progress'
    PLACED = 'placed'
    LOST = 'lost'                  # out of the shelf, not in the box
    GAVE_UP = 'gave up'            # still in the shelf after its attempts
    NO_GRASP = 'no grasp'          # never attempted: no feasible grasp
    INTERRUPTED = 'interrupted'    # the task failed during its attempt


_OPEN = (Result.NOT_TRIED, Result.IN_PROGRESS)


@dataclass
class ObjectRecord:
    """The task's account of one object, for the summary table."""

    object_id: str
    attempts: int = 0
    result: Result = Result.NOT_TRIED
    grasp: str = ''                # the grasp used last: rank in the planner's list and object-frame pose
    t_first: float | None = None   # sim time of the first attempt's start
    t_end: float | None = None
    failures: list = field(default_factory=list)
    tried: list = field(default_factory=list)   # grasps tried, as poses in the object frame

    @property
    def time(self) -> float:
        if self.t_first is None or self.t_end is None:
            return 0.0
        return self.t_end - self.t_first

    def as_dict(self) -> dict:
        return {'object': self.object_id, 'grasp': self.grasp, 'attempts': self.attempts,
                'result': str(self.result), 'time': round(self.time, 3), 'failures': list(self.failures)}


def ramp(a: float, b: float, s: float) -> float:
    """From a to b along the min-jerk scaling of s in [0, 1] (the synergy opening and closing)."""
    return a + (b - a) * min_jerk(s)


def slerp(qa, qb, s: float) -> np.ndarray:
    """Spherical interpolation of unit quaternions (x, y, z, w), the short way round."""
    qa = np.asarray(qa, dtype=float)
    qb = np.asarray(qb, dtype=float)
    d = float(np.dot(qa, qb))
    if d < 0.0:
        qb, d = -qb, -d
    if d > 0.9995:
        q = qa + s * (qb - qa)
    else:
        th = math.acos(d)
        q = (math.sin((1.0 - s) * th) * qa + math.sin(s * th) * qb) / math.sin(th)
    return q / np.linalg.norm(q)


def interpolate(a: Pose, b: Pose, s: float) -> Pose:
    return Pose((1.0 - s) * a.position + s * b.position, slerp(a.quaternion, b.quaternion, s))


def _palm_down(p: Pose) -> np.ndarray:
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
class _Segment:
    start: Pose
    goal: Pose
    duration: float


class _Path:
    """Straight segments through waypoints, min-jerk on each, on the motion clock."""

    def __init__(self, start: Pose, waypoints, cfg: TaskConfig):
        self.segments = []
        prev = start
        for goal, nominal in waypoints:
            dist = float(np.linalg.norm(goal.position - prev.position))
            ang = rotation_angle(prev.quaternion, goal.quaternion)
            self.segments.append(_Segment(prev, goal, max(nominal, dist / cfg.v_max, ang / cfg.w_max)))
            prev = goal
        self.goal = prev
        self.duration = sum(s.duration for s in self.segments)

    def at(self, tau: float) -> Pose:
        for seg in self.segments:
            if tau < seg.duration:
                return interpolate(seg.start, seg.goal, min_jerk(tau / seg.duration))
            tau -= seg.duration
        return self.goal


@dataclass
class _Attempt:
    """The grasp being executed: H poses in the world."""

    object_id: str
    grasp: Pose
    approach: list             # H poses from the first (outside, or the pre-grasp) to the grasp
    safe: Pose
    object_start: np.ndarray   # object position when the attempt began (for the lift check)
    slid: bool = False         # a top grasp slid in under the shelf's top (ApproachRule.slid)
    up_max: float = math.inf   # m the hand may rise above the grasp (a top grasp: under the shelf's top)
    releases: int = 0          # extra release rounds (palm down) for an object clinging to the hand

    @property
    def pre(self) -> Pose:
        return self.approach[0]


class ShelfTask:
    """The state machine. Call update(obs) at every tick and execute the returned Command; answer each
    PlanRequest with on_plan(); start() leaves WAIT. summary(), score and reason report the run."""

    def __init__(self, geometry: TaskGeometry, config: TaskConfig | None = None, hand_points=None):
        """hand_points: (N, 3) points in H that bound the open and the closed hand
        (HandModel.extent_points), for the room a grasp has to rise under the shelf's top; None: a
        grasp from the front rises only what the planner checked (lip_clear), a top grasp to
        palm_back under the top."""
        self.geometry = geometry
        self.hand_points = (None if hand_points is None
                            else np.asarray(hand_points, dtype=float).reshape(-1, 3))
        self.cfg = config or TaskConfig()
        self.approach = ApproachRule(self.cfg.standoff, SLIDE_DROP, geometry.slide, geometry.slide_entry)
        self.state = State.WAIT
        self.reason = ''
        self.records: dict[str, ObjectRecord] = {}
        self.transitions: list = []   # (sim time, from, to, why)
        self.score = 0
        self._started = False
        self._obs: Observation | None = None
        self._last_t: float | None = None
        self._t_progress_wall: float | None = None
        self._state_t0 = 0.0          # sim time of entering the state
        self._clock = 0.0             # motion clock of the state
        self._path: _Path | None = None
        self._target: Pose | None = None
        self._sigma: float | None = None
        self._attempt: _Attempt | None = None
        self.exchange = PlannerExchange(self.cfg)   # select: the requests, replies and retries
        self._rest_since: float | None = None
        self._last_obj_pos: tuple | None = None   # verifying: (sim time, object position)
        self._wait_wall: float | None = None
        self._last_palm: Pose | None = None
        self._path_end_t: float | None = None   # sim time the current path's motion clock ended
        self._open_from = 0.0         # recovering: motion-clock time the opening ramp starts
        self._recover_sigma = 0.0     # recovering: synergy the ramp starts from

    # ---- inputs -----------------------------------------------------------------------------------
    def start(self) -> tuple[bool, str]:
        """Leave WAIT (the start service). Returns (accepted, message)."""
        if self.state != State.WAIT:
            return False, f'task already {self.state.value}'
        self._started = True
        return True, 'task started'

    def on_plan(self, reply: PlanReply) -> None:
        """The planner's reply to a PlanRequest (handled at the next update)."""
        if not isinstance(reply, PlanReply):
            raise TaskError(f'on_plan() needs a PlanReply, got {reply!r}')
        self.exchange.on_reply(reply)

    def plan_progress(self, request_id: int, wall: float) -> None:
        """A sign of progress on request_id at wall time ``wall`` (the planner at work, a rehearsal worker
        stepping): planner_timeout counts from the newest one, so only a silent peer times out, however
        long the work takes."""
        self.exchange.progress(request_id, wall)

    def abort(self, obs: Observation, reason: str) -> None:
        """End the task as failed for a reason the node saw (a peer gone silent)."""
        if self.state not in FINAL_STATES:
            self._fail(obs, reason)

    # ---- the step ---------------------------------------------------------------------------------
    def update(self, obs: Observation) -> Command:
        if not isinstance(obs, Observation) or not math.isfinite(obs.t) or not math.isfinite(obs.wall):
            raise TaskError(f'update() needs an Observation with finite t and wall, got {obs!r}')
        if self.state in FINAL_STATES:
            return Command(request=None)
        prev_t = self._last_t
        if obs.sim_reset or (prev_t is not None and obs.t < prev_t - 1e-6):
            self._fail(obs, f'simulator reset at sim time {obs.t:.2f} s (clock went back from '
                            f'{prev_t if prev_t is not None else 0.0:.2f} s): stopping')
            return Command()
        dt = 0.0 if prev_t is None else obs.t - prev_t
        if (self.state != State.WAIT and obs.palm is not None and self._last_palm is not None
                and dt < 0.5):
            jump = float(np.linalg.norm(obs.palm.position - self._last_palm.position))
            if jump > self.cfg.reset_jump + 1.0 * dt:
                self._fail(obs, f'simulator reset at sim time {obs.t:.2f} s (the hand jumped '
                                f'{jump:.2f} m): stopping')
                return Command()
        if obs.palm is not None:
            self._last_palm = obs.palm
        if self._t_progress_wall is None or dt > 0.0:
            self._t_progress_wall = obs.wall
        self._last_t = obs.t
        self._obs = obs
        self._clock += min(max(dt, 0.0), self.cfg.max_motion_step)

        if not self.records and obs.objects:
            self.records = {k: ObjectRecord(k) for k in sorted(obs.objects)}
        self.score = POINTS_PER_OBJECT * sum(self.geometry.in_box(p.position) for k, p in obs.objects.items()
                                             if k in self.records)
        if self._target is None and obs.palm is not None:
            self._target = obs.palm

        if self.state == State.WAIT:
            if self._started:
                # leave only with a scene and a palm pose; the simulator gets sim_timeout to give both
                if obs.objects and obs.palm is not None:
                    self._goto(State.SELECT, obs, 'started')
                elif self._wait_wall is None:
                    self._wait_wall = obs.wall
                elif obs.wall - self._wait_wall > self.cfg.sim_timeout:
                    missing = 'objects in the scene' if not obs.objects else 'a wrist pose'
                    self._fail(obs, f'no {missing} from the simulator in {self.cfg.sim_timeout:.0f} s')
            return Command()
        # sim time must advance while the machine works (the planner's wait is on wall time)
        if self.state != State.SELECT and obs.wall - self._t_progress_wall > self.cfg.sim_timeout:
            self._fail(obs, f'simulator time did not advance for {self.cfg.sim_timeout:.0f} s: stopping')
            return Command()

        request = getattr(self, '_do_' + self.state.value)(obs)
        if self.state in FINAL_STATES:
            return Command(synergy=self._sigma if self.state == State.DONE else None)
        target = self._path.at(self._clock) if self._path is not None else self._target
        if target is not None:
            self._target = target
        return Command(palm_target=self._target, synergy=self._sigma, request=request)

    # ---- reports ----------------------------------------------------------------------------------
    @property
    def started(self) -> bool:
        return self._started

    @property
    def finished(self) -> bool:
        return self.state in FINAL_STATES

    @property
    def awaiting_plan(self) -> int | None:
        """The id of the planner request the machine waits for (None: it waits for none)."""
        return self.exchange.awaiting

    @property
    def waits_for_planner(self) -> bool:
        """In SELECT with a planner request out or a retry due: nothing to do until the planner answers
        (a lock-step node holds the world meanwhile)."""
        return self.state == State.SELECT and self.exchange.waiting

    @property
    def current_object(self) -> str:
        return self._attempt.object_id if self._attempt is not None else ''

    def placed(self) -> list:
        """Objects the simulator's last scene shows inside the box."""
        if self._obs is None:
            return []
        return sorted(k for k, p in self._obs.objects.items() if k in self.records
                      and self.geometry.in_box(p.position))

    def summary(self) -> list:
        return [r.as_dict() for r in self.records.values()]

    # ---- transitions ------------------------------------------------------------------------------
    def _goto(self, state: State, obs: Observation, why: str = '', waypoints=None) -> None:
        self.transitions.append((obs.t, self.state.value, state.value, why))
        self.state = state
        self._state_t0 = obs.t
        self._clock = 0.0
        self._rest_since = None
        self._path_end_t = None
        if state == State.SELECT:
            self.exchange.end_round()
        start = self._target if self._target is not None else obs.palm
        self._path = _Path(start, waypoints, self.cfg) if waypoints and start is not None else None

    def _finish(self, obs, reason: str) -> None:
        self.reason = reason
        for r in self.records.values():
            if r.result in _OPEN:
                r.result = Result.NO_GRASP if r.result == Result.NOT_TRIED else Result.GAVE_UP
        self._goto(State.DONE, obs, reason)

    def _fail(self, obs, reason: str) -> None:
        self.reason = reason
        for r in self.records.values():
            if r.result == Result.IN_PROGRESS:
                r.result = Result.INTERRUPTED
                r.t_end = obs.t
        self._path = None
        self._goto(State.FAILED, obs, reason)

    def _arrived(self, obs) -> tuple[bool, bool]:
        """(finished, reached): the path is over and the palm is at its end, or the settle time ran out."""
        if self._path is None:
            return True, True
        if self._clock < self._path.duration:
            return False, False
        goal = self._path.goal
        if obs.palm is not None:
            close = (float(np.linalg.norm(obs.palm.position - goal.position)) <= self.cfg.reach_tol
                     and rotation_angle(obs.palm.quaternion, goal.quaternion) <= self.cfg.reach_angle)
        else:
            close = True
        if close:
            return True, True
        # the settle time counts from the path's end (sim time may run ahead of the motion clock)
        if self._path_end_t is None:
            self._path_end_t = obs.t
        return obs.t - self._path_end_t >= self.cfg.settle_timeout, False

    def _object_pos(self, obs, object_id):
        p = obs.objects.get(object_id)
        return None if p is None else p.position

    def _remaining(self, obs) -> list:
        """Objects still on the shelf and not given up, front-most (smallest x) first."""
        out = []
        for k, r in self.records.items():
            p = obs.objects.get(k)
            if p is None:
                if r.result in _OPEN:
                    r.result, r.t_end = Result.LOST, obs.t
                continue
            if self.geometry.in_box(p.position):
                if r.result != Result.PLACED:
                    r.result, r.t_end = Result.PLACED, obs.t
                continue
            if not self.geometry.in_shelf(p.position):
                if r.result in _OPEN:
                    r.result, r.t_end = Result.LOST, obs.t
                continue
            if r.attempts >= self.cfg.max_attempts:
                if r.result in _OPEN:
                    r.result, r.t_end = Result.GAVE_UP, obs.t
                continue
            out.append((float(p.position[0]), k))
        return [k for _, k in sorted(out)]

    # ---- select -----------------------------------------------------------------------------------
    def _do_select(self, obs):
        ex = self.exchange
        if ex.queue is None:   # a new round: every remaining object, front-most first
            ex.new_round(self._remaining(obs))
            if not ex.queue:
                self._finish(obs, f'no object left to try: {self._tally()}')
                return None
        out = ex.step(obs, lambda req, grasps, labels: self._choose(req, grasps, labels, obs) is not None)
        if isinstance(out, GiveUp):
            self._fail(obs, out.reason)
        elif isinstance(out, NoGraspLeft):
            why = ', '.join(f'{k} ({self._why_no_grasp(k)})' for k in out.object_ids)
            self._finish(obs, f'no feasible grasp for any remaining object: {why}')
        else:
            return out   # a PlanRequest to send, or None
        return None

    def _tally(self) -> str:
        by = {}
        for k, r in self.records.items():
            by.setdefault(r.result, []).append(k)
        return '; '.join(f'{res}: {", ".join(ks)}' for res, ks in sorted(by.items()))

    def _why_no_grasp(self, object_id) -> str:
        r = self.records[object_id]
        if r.tried:
            return f'{len(r.tried)} grasp(s) tried, no other feasible'
        return 'the planner found no collision-free grasp'

    def _choose(self, req: PlanRequest, grasps, labels, obs) -> _Attempt | None:
        """The first grasp not tried before (compared in the object frame); start the attempt."""
        rec = self.records[req.object_id]
        obj_now = obs.objects.get(req.object_id, req.object_pose)
        inv = req.object_pose.inverse()
        for rank, g in enumerate(grasps):
            local = inv * g
            if any(float(np.linalg.norm(local.position - t.position)) < self.cfg.same_grasp_distance
                   and rotation_angle(local.quaternion, t.quaternion) < self.cfg.same_grasp_angle
                   for t in rec.tried):
                continue
            # the object may have moved a little since the request: follow it
            g_now = obj_now * local
            rec.tried.append(local)
            rec.attempts += 1
            rec.result = Result.IN_PROGRESS
            if rec.t_first is None:
                rec.t_first = obs.t
            label = labels[rank] if rank < len(labels) and labels[rank] else f'#{rank + 1}'
            p = local.position
            rec.grasp = f'{label} @({p[0]:+.3f},{p[1]:+.3f},{p[2]:+.3f})'
            self._start_attempt(req.object_id, g_now, obs)
            return self._attempt
        return None

    def _start_attempt(self, object_id, grasp: Pose, obs) -> None:
        path = self.approach.path(grasp)
        safe_pos = path[0].position.copy()
        safe_pos[0] = min(safe_pos[0], self.geometry.safe_x)
        safe = Pose(safe_pos, grasp.quaternion)
        slid = bool(self.approach.slid(grasp.rotation()[None])[0])
        # the planner checked the closed hand raised by lip_clear (the scene's lift); a grasp rises more
        # only where the whole hand (open or closed) has room under the shelf's top; without the hand's
        # points a top grasp rises to palm_back under it, any other only lip_clear
        up_max = self.cfg.lip_clear + LIFT_TOLERANCE
        if self.hand_points is not None:
            top = float(np.max(self.hand_points @ grasp.rotation()[2])) + float(grasp.position[2])
            up_max = max(up_max, self.geometry.shelf_hi[2] - top - LIFT_TOLERANCE)
        elif slid:
            up_max = max(0.0, self.geometry.shelf_hi[2] - self.cfg.palm_back - float(grasp.position[2]))
        self._attempt = _Attempt(object_id, grasp, path, safe, obs.objects[object_id].position.copy(), slid,
                                 up_max)
        self._sigma = self.cfg.sigma_open
        self._goto(State.PARKING, obs, f'{object_id}: attempt {self.records[object_id].attempts}',
                   [(safe, self.cfg.t_park)])

    # ---- one attempt --------------------------------------------------------------------------------
    def _do_parking(self, obs):
        done, reached = self._arrived(obs)
        if done:
            if not reached:
                return self._failed_attempt(obs, 'could not reach the safe pose')
            self._goto(State.ALIGNING, obs, 'at the safe pose', [(self._attempt.pre, self.cfg.t_align)])
        return None

    def _do_aligning(self, obs):
        done, reached = self._arrived(obs)
        if done:
            if not reached:
                return self._failed_attempt(obs, 'could not reach the pre-grasp pose')
            # level in to the pre-grasp when it is inside the shelf, then the line to the grasp (a slid
            # top grasp: level in above it, then down the short drop)
            legs = self._attempt.approach[1:]
            times = [self.cfg.t_approach] * len(legs)
            if self._attempt.slid:
                times[-1] = self.cfg.t_lift
            self._goto(State.APPROACHING, obs, 'aligned', list(zip(legs, times)))
        return None

    def _do_approaching(self, obs):
        done, _ = self._arrived(obs)   # blocked short of the grasp: close anyway, the lift check decides
        if done:
            self._goto(State.GRASPING, obs, 'at the grasp')
            self._path = None
        return None

    def _do_grasping(self, obs):
        s = min(1.0, self._clock / self.cfg.t_close)
        self._sigma = ramp(self.cfg.sigma_open, self.cfg.sigma_closed, s)
        if self._clock >= self.cfg.t_close + self.cfg.t_hold:
            a = self._attempt
            pos = self._object_pos(obs, a.object_id)
            if pos is not None:
                a.object_start = pos.copy()
            top = translated(self._target, (0.0, 0.0, min(self.cfg.lift, a.up_max)))
            self._goto(State.LIFTING, obs, 'closed', [(top, self.cfg.t_lift)])
        return None

    def _holding(self, obs) -> tuple[bool, str]:
        pos = self._object_pos(obs, self._attempt.object_id)
        if pos is None:
            return False, 'object vanished from the scene'
        palm = obs.palm.position if obs.palm is not None else self._target.position
        d = float(np.linalg.norm(pos - palm))
        if d > self.cfg.drop_distance:
            return False, f'dropped ({d:.2f} m from the palm)'
        return True, ''

    def _do_lifting(self, obs):
        ok, why = self._holding(obs)
        if not ok:
            return self._failed_attempt(obs, why)
        done, _ = self._arrived(obs)
        if done:
            a = self._attempt
            rise = float(self._object_pos(obs, a.object_id)[2] - a.object_start[2])
            if rise < self.cfg.lift_check:
                return self._failed_attempt(obs, f'not lifted (rose {rise * 100:.1f} cm)')
            hand_up = float(self._target.position[2] - a.grasp.position[2])
            up_max = min(self.cfg.lift_max, a.up_max)
            if rise < self.cfg.lip_clear and hand_up < up_max - 1e-6:
                # the object sags in the compliant hand: lift on until it clears the lip
                extra = min(self.cfg.lip_clear - rise + 0.005, up_max - hand_up)
                self._goto(State.LIFTING, obs, f'rose {rise * 100:.1f} cm: {extra * 100:.1f} cm more',
                           [(translated(self._target, (0.0, 0.0, extra)), self.cfg.t_lift)])
                return None
            legs = self.approach.retreat(a.grasp, hand_up)
            last = legs[-1].position
            legs.append(Pose((a.safe.position[0], last[1], last[2]), a.safe.quaternion))
            self._goto(State.WITHDRAWING, obs, f'lifted {rise * 100:.1f} cm',
                       [(p, self.cfg.t_withdraw) for p in legs])
        return None

    def _do_withdrawing(self, obs):
        ok, why = self._holding(obs)
        if not ok:
            return self._failed_attempt(obs, why)
        done, _ = self._arrived(obs)
        if done:
            drop = Pose(self.geometry.box_drop_point(), self._target.quaternion)
            self._goto(State.MOVING, obs, 'out of the shelf', [(drop, self.cfg.t_move)])
        return None

    def _do_moving(self, obs):
        ok, why = self._holding(obs)
        if not ok:
            pos = self._object_pos(obs, self._attempt.object_id)
            if pos is not None and self.geometry.in_box(pos, margin=0.05):
                return self._release(obs, f'{why} over the box')
            return self._failed_attempt(obs, why)
        done, _ = self._arrived(obs)
        if done:
            return self._release(obs, 'over the box')
        return None

    def _release(self, obs, why, palm_down: bool = False):
        # open while still, then shake along the horizontal part of the palm normal (away from the palm);
        # palm_down: first turn the open hand so that its palm faces the floor, then shake sideways
        here = self._target
        legs = []
        if palm_down:
            here = Pose(here.position, _palm_down(here))
            legs.append((here, self.cfg.t_park))
        z = here.rotation()[:, 2].copy()
        if palm_down:
            z = here.rotation()[:, 0].copy()
        z[2] = 0.0
        n = float(np.linalg.norm(z))
        u = z / n if n > 1e-3 else np.array([1.0, 0.0, 0.0])
        back = translated(here, -self.cfg.shake_amplitude * u)
        legs.append((here, self.cfg.t_open))
        for _ in range(self.cfg.shakes):
            legs += [(back, self.cfg.t_shake), (here, self.cfg.t_shake)]
        self._goto(State.RELEASING, obs, why, legs)
        return None

    def _do_releasing(self, obs):
        s = min(1.0, self._clock / self.cfg.t_open)
        if self._attempt.releases == 0:
            self._sigma = ramp(self.cfg.sigma_closed, self.cfg.sigma_open, s)
        done, _ = self._arrived(obs)
        if done:
            self._sigma = self.cfg.sigma_open
            self._last_obj_pos = None
            self._goto(State.VERIFYING, obs, 'released')
        return None

    def _do_verifying(self, obs):
        a = self._attempt
        pos = self._object_pos(obs, a.object_id)
        rec = self.records[a.object_id]
        if pos is not None:
            last = self._last_obj_pos
            if last is None or obs.t > last[0]:
                if last is not None:
                    speed = float(np.linalg.norm(pos - last[1])) / (obs.t - last[0])
                    if speed > self.cfg.rest_speed:
                        self._rest_since = None
                    elif self._rest_since is None:
                        self._rest_since = last[0]
                self._last_obj_pos = (obs.t, pos.copy())
            at_rest = self._rest_since is not None and obs.t - self._rest_since >= 0.2
            if at_rest and self.geometry.in_box(pos):
                rec.result, rec.t_end = Result.PLACED, obs.t
                self._attempt = None
                self._goto(State.SELECT, obs, f'{a.object_id} in the box')
                return None
        if obs.t - self._state_t0 >= self.cfg.verify_timeout:
            if pos is not None and self.geometry.in_box(pos):
                rec.result, rec.t_end = Result.PLACED, obs.t
                self._attempt = None
                self._goto(State.SELECT, obs, f'{a.object_id} in the box (still moving)')
                return None
            palm = obs.palm.position if obs.palm is not None else self._target.position
            if (pos is not None and a.releases < self.cfg.release_rounds
                    and float(np.linalg.norm(pos - palm)) < self.cfg.cling_distance):
                a.releases += 1
                return self._release(obs, f'{a.object_id} clings to the open hand: palm down, shake again',
                                     palm_down=True)
            where = 'not in the scene' if pos is None else f'at ({pos[0]:.2f}, {pos[1]:.2f}, {pos[2]:.2f})'
            return self._failed_attempt(obs, f'not in the box after release: {where}')
        return None

    def _failed_attempt(self, obs, why):
        """Open and get out without driving into the shelf again.

        In the shelf (up to lifting) a raised hand first goes back down to the grasp height, so the
        object is set down instead of dropped and the opening fingers stay clear of the shelf top; then
        back along the approach line to the pre-grasp and out to the safe pose. Once withdrawing (the
        hand is on its way out), straight on out: going back to the pre-grasp would push the hand into
        the shelf and onto the dropped object. The hand opens on a ramp (t_open), never in one step."""
        a = self._attempt
        rec = self.records[a.object_id]
        rec.failures.append(why)
        here = self._target
        waypoints = []
        inside = self.state in (State.PARKING, State.ALIGNING, State.APPROACHING, State.GRASPING,
                                State.LIFTING)
        if self.state in (State.GRASPING, State.LIFTING):
            if float(np.linalg.norm(here.position - a.grasp.position)) > 1e-3:
                waypoints.append((a.grasp, self.cfg.t_lift))
            here = a.grasp
        open_leg = len(waypoints)
        waypoints.append((here, self.cfg.t_open))   # opening: the ramp runs on this leg
        if here.position[0] > self.geometry.safe_x + 1e-3:
            if inside:
                # back through the approach's poses (a slid grasp: up, then level out under the top)
                dz = 0.0 if a.slid else max(0.0, float(here.position[2] - a.grasp.position[2]))
                waypoints += [(translated(p, (0.0, 0.0, dz)), self.cfg.t_withdraw)
                              for p in reversed(a.approach[:-1])]
                waypoints.append((translated(a.safe, (0.0, 0.0, dz)), self.cfg.t_withdraw))
            else:
                out = here.position.copy()
                out[0] = self.geometry.safe_x
                waypoints.append((Pose(out, here.quaternion), self.cfg.t_withdraw))
        self._recover_sigma = self._sigma if self._sigma is not None else self.cfg.sigma_closed
        self._goto(State.RECOVERING, obs, f'{a.object_id}: {why}', waypoints)
        segs = self._path.segments if self._path is not None else []
        self._open_from = sum(seg.duration for seg in segs[:open_leg])
        return None

    def _do_recovering(self, obs):
        s = min(1.0, max(0.0, (self._clock - self._open_from) / self.cfg.t_open))
        self._sigma = ramp(self._recover_sigma, self.cfg.sigma_open, s)
        done, _ = self._arrived(obs)
        if done:
            oid = self._attempt.object_id
            rec = self.records[oid]
            pos = self._object_pos(obs, oid)
            if pos is not None and self.geometry.in_box(pos):
                rec.result, rec.t_end = Result.PLACED, obs.t
            elif rec.attempts >= self.cfg.max_attempts or pos is None or not self.geometry.in_shelf(pos):
                rec.t_end = obs.t
                in_shelf = pos is not None and self.geometry.in_shelf(pos)
                rec.result = Result.GAVE_UP if in_shelf else Result.LOST
            self._attempt = None
            self._goto(State.SELECT, obs, 'recovered')
        return None
