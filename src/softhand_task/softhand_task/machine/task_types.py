"""The pick task's vocabulary (the shelf's and the balls'): its states, the fixed geometry and rules, the
configuration it runs with, what the node observes and executes at an update, and its account of each
object (the summary). Plain Python, no rclpy."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from softhand_sim.poses import Pose
from softhand_sim.world.scenes import LIP_CLEAR
from softhand_task.machine.planner_exchange import PlanRequest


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


class TaskError(ValueError):
    """Bad configuration or bad input to the state machine."""


@dataclass(frozen=True)
class PickRules:
    """What a scene's task counts and the order it picks in (reference competition.md).

    first_along: the remaining objects are tried smallest coordinate along this world direction first
    (the shelf: front-most; the balls: top-most); bury_distance: an object whose centre is this close
    (m, horizontally) to the centre of a higher one still to be picked is buried and comes after the
    others (0: never);
    points_placed per object in the box, points_lost per object outside both the pick space and the box
    (the balls: -0.5 per ball dropped); upright_matters: a neighbour an attempt tips over counts
    against it (a standing book lying down has no grasp left; a ball has no upright)."""

    first_along: tuple = (1.0, 0.0, 0.0)
    bury_distance: float = 0.0
    points_placed: float = 5.0
    points_lost: float = 0.0
    upright_matters: bool = True

    def score(self, placed: int, lost: int) -> float | int:
        """The competition's score (a whole number as an int: 'score 25', 'score 11.5')."""
        value = self.points_placed * placed - self.points_lost * lost
        return int(value) if float(value).is_integer() else float(value)


SHELF_RULES = PickRules()                    # +5 per object in the box, front-most first
BALL_RULES = PickRules((0.0, 0.0, -1.0), 0.09, 1.0, 0.5, False)   # +1 / -0.5 per ball, top-most first
BALL_CLEARANCE = 0.1     # m of H above the start box's rim to park at (the open hand reaches 44 mm below H)
BALL_DROP_HEIGHT = 0.2   # m of H above the box's rim to release at (a ball hangs about 12 cm below H)


@dataclass(frozen=True)
class TaskGeometry:
    """The fixed geometry the task needs, in the world frame (metres), and its rules.

    pick_lo/hi: the space the objects are picked from (the shelf's inner space, the start box up to its
    rim; objects inside it are still to be picked); box_lo/hi: the box's inner space from its bottom to
    its rim; the hand parks and turns where it is clear of the pick space: coordinate safe_axis of H at
    or beyond safe_at in the direction safe_sign (the shelf: x <= its front less the hand's length; the
    balls: z >= the rim plus the hand's depth); ceiling: the height of the pick space's top (the
    shelf's; None: open above); drop_height: height of H above the box rim when releasing; slide /
    slide_entry: the scene's slid approach of top grasps (softhand_planner.scene.approach; None: none).
    """

    pick_lo: tuple
    pick_hi: tuple
    box_lo: tuple
    box_hi: tuple
    safe_axis: int
    safe_sign: float
    safe_at: float
    ceiling: float | None = None
    drop_height: float = 0.3
    slide: tuple | None = None
    slide_entry: float | None = None
    rules: PickRules = SHELF_RULES

    @classmethod
    def from_scene(cls, scene, clearance: float = 0.3, drop_height: float = 0.3) -> TaskGeometry:
        """From a softhand_sim.world.scenes Scene: the shelf's ('shelf' and 'box' regions) or the ball
        task's ('start' and 'box'), with 'box_*' fixtures.

        clearance: the distance kept between H and the shelf front while turning (about the hand's
        length from palm centre to fingertip, 0.235 m, plus a margin); the balls' hand parks
        BALL_CLEARANCE above the start box's rim and releases BALL_DROP_HEIGHT above the box's."""
        regions = scene.regions
        box = regions.get('box')
        pick = regions.get('shelf') or regions.get('start')
        if box is None or pick is None:
            raise TaskError(f'scene {scene.name!r} has no shelf or start region and box region: not a '
                            'pick-and-place scene')
        box_lo, box_hi = (box.x[0], box.y[0], box.z), (box.x[1], box.y[1], _rim(scene, 'box_'))
        if 'shelf' in regions:
            return cls((pick.x[0], pick.y[0], pick.z), (pick.x[1], pick.y[1], pick.z + pick.height),
                       box_lo, box_hi, 0, -1.0, float(pick.x[0] - clearance),
                       float(pick.z + pick.height), float(drop_height), scene.slide, scene.slide_entry)
        start_rim = _rim(scene, 'start_')
        return cls((pick.x[0], pick.y[0], pick.z), (pick.x[1], pick.y[1], start_rim), box_lo, box_hi,
                   2, 1.0, start_rim + BALL_CLEARANCE, None, BALL_DROP_HEIGHT, scene.slide,
                   scene.slide_entry, BALL_RULES)

    def in_pick(self, p, margin: float = 0.03) -> bool:
        return _inside(p, self.pick_lo, self.pick_hi, margin)

    def in_box(self, p, margin: float = 0.0) -> bool:
        return _inside(p, self.box_lo, self.box_hi, margin)

    def is_safe(self, p, tolerance: float = 0.0) -> bool:
        """H at p is clear of the pick space (within tolerance m)."""
        return self.safe_sign * (float(p[self.safe_axis]) - self.safe_at) >= -tolerance

    def safe_point(self, p) -> np.ndarray:
        """p, or p moved along the safe axis to safe_at when it is not clear of the pick space."""
        q = np.array(p, dtype=float)
        if not self.is_safe(q):
            q[self.safe_axis] = self.safe_at
        return q

    def at_level_of(self, p, ref) -> np.ndarray:
        """p with its safe-axis coordinate taken from ref (the way out ends level with the safe pose)."""
        q = np.array(p, dtype=float)
        q[self.safe_axis] = float(ref[self.safe_axis])
        return q

    def box_drop_point(self) -> np.ndarray:
        lo, hi = np.asarray(self.box_lo), np.asarray(self.box_hi)
        return np.array([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), hi[2] + self.drop_height])


def _rim(scene, prefix: str) -> float:
    """Height of the top of the fixtures named prefix* (an open box's rim)."""
    return float(max(fx.pose.position[2] + 0.5 * fx.size[2] for fx in scene.fixtures
                     if fx.name.startswith(prefix)))


def _inside(p, lo, hi, margin) -> bool:
    # plain floats: three comparisons, asked for every object at every step of the machine
    return all(float(a) - margin <= float(x) <= float(b) + margin for x, a, b in zip(p, lo, hi))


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


OPEN_RESULTS = (Result.NOT_TRIED, Result.IN_PROGRESS)   # the object's account is not closed yet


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
