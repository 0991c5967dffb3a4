"""The shelf task's vocabulary: its states, the fixed geometry and the configuration it runs with, what
the node observes and executes at an update, and its account of each object (the summary). Plain
Python, no rclpy."""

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
