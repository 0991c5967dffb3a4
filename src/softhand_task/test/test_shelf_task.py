"""The shelf state machine, driven by a small kinematic world: every transition, timeouts, retries."""

import math

import numpy as np
import pytest

from softhand_sim.poses import Pose
from softhand_sim.world.scenes import H_FORWARD, build_scene
from softhand_task.machine.shelf_task import (
    Command,
    Observation,
    PlanReply,
    ShelfTask,
    State,
    TaskConfig,
    TaskError,
    TaskGeometry,
    interpolate,
    min_jerk,
    slerp,
)

GEOM = TaskGeometry.from_scene(build_scene('shelf', objects=[]))
DT = 0.01


class World:
    """Kinematic stand-in for simulator and planner: the palm follows the target, a closed hand near an
    object carries it, an opened hand drops it straight down (into the box, on the shelf or the floor).
    Knobs make grasps slip, the planner stay silent, fail or answer nothing."""

    def __init__(self, objects=None, n_grasps=3):
        self.objects = objects or {'a': np.array([0.90, -0.10, 0.56]), 'b': np.array([0.95, 0.10, 0.56]),
                                   'c': np.array([1.00, 0.00, 0.56])}
        self.palm = Pose((0.0, 0.0, 0.65), H_FORWARD)
        self.t = 0.0
        self.wall = 0.0
        self.sigma = 0.0
        self.held = None
        self.offset = None
        self.n_grasps = n_grasps
        self.no_grasps = set()         # objects the planner has no grasp for
        self.slip = {}                 # object -> number of grasps that fail to lift it
        self.slip_in_move = set()      # objects dropped while moving to the box
        self.slip_in_withdraw = set()  # objects dropped on the way out of the shelf
        self.sag = {}                  # object -> fraction of the hand's rise it follows (compliant hold)
        self.stuck = set()             # objects that stay in the open hand
        self.last_resort = set()       # objects whose grasps knock a neighbour over (a rehearsal said)
        self.cling = set()             # objects that stay in the open hand until its palm faces down
        self.planner_silent = 0        # first n requests never answered
        self.planner_errors = 0        # next n requests answered with an error
        self.planner_delay = 0.05      # wall s before an answer
        self.follow = True
        self.pending = []
        self.requests = []
        self.reset = False
        self.clock_frozen = False

    def grasps(self, oid):
        if oid in self.no_grasps:
            return []
        p = self.objects[oid]
        # palm facing +x, 3 cm in front of the object's centre, variations in height
        return [Pose(p + (-0.03, 0.0, 0.01 * k), H_FORWARD) for k in range(self.n_grasps)]

    def obs(self):
        return Observation(self.t, self.wall, self.palm,
                           {k: Pose(v) for k, v in self.objects.items()}, self.reset)

    def apply(self, task: ShelfTask, cmd: Command):
        if cmd.request is not None:
            self.requests.append(cmd.request)
            if self.planner_silent > 0:
                self.planner_silent -= 1
            else:
                self.pending.append((self.wall + self.planner_delay, cmd.request))
        for due, req in list(self.pending):
            if self.wall >= due:
                self.pending.remove((due, req))
                if self.planner_errors > 0:
                    self.planner_errors -= 1
                    task.on_plan(PlanReply(req.request_id, error='service /plan_grasps not available'))
                else:
                    task.on_plan(PlanReply(req.request_id, tuple(self.grasps(req.object_id)),
                                           last_resort=req.object_id in self.last_resort))
        if cmd.palm_target is not None and self.follow:
            self.palm = cmd.palm_target
        if cmd.synergy is not None:
            closing = cmd.synergy > 0.8 and self.sigma <= 0.8
            self.sigma = cmd.synergy
            if closing and self.held is None:
                for k, p in self.objects.items():
                    if np.linalg.norm(p - self.palm.position) < 0.06:
                        if self.slip.get(k, 0) > 0:
                            self.slip[k] -= 1
                        else:
                            self.held, self.offset = k, p - self.palm.position
                            self.grab_z = (self.palm.position[2], p[2])
                        break
        if self.held is not None:
            k = self.held
            self.objects[k] = self.palm.position + self.offset
            if k in self.sag:
                self.objects[k][2] = self.grab_z[1] + self.sag[k] * (self.palm.position[2] - self.grab_z[0])
            palm_down = self.palm.rotation()[2, 2] < -0.9
            opened = self.sigma < 0.3 and k not in self.stuck and (k not in self.cling or palm_down)
            in_move = k in self.slip_in_move and task.state == 'moving' and self.palm.position[1] > 0.3
            in_withdraw = (k in self.slip_in_withdraw and task.state == 'withdrawing'
                           and self.palm.position[0] < 0.75)
            if opened or in_move or in_withdraw:
                self.slip_in_move.discard(k)
                self.slip_in_withdraw.discard(k)
                self.held = None
                self._fall(k)
        if not self.clock_frozen:
            self.t += DT
        self.wall += DT

    def _fall(self, k):
        p = self.objects[k]
        if GEOM.in_box((p[0], p[1], 0.1)):
            p[2] = 0.05
        elif GEOM.in_pick((p[0], p[1], 0.6)):
            p[2] = 0.56
        else:
            p[2] = 0.03


def run(task, world, max_steps=40000, start=True, until=None):
    if start:
        assert task.start()[0]
    cmds = []
    for _ in range(max_steps):
        cmd = task.update(world.obs())
        cmds.append((task.state, cmd))
        world.apply(task, cmd)
        if task.finished or (until is not None and until(task)):
            break
    return cmds


def states_visited(task):
    return [to for _, _, to, _ in task.transitions]


def test_all_objects_placed_through_every_state_in_order():
    task, world = ShelfTask(GEOM), World()
    run(task, world)
    assert task.state == State.DONE
    assert task.score == 15
    assert task.placed() == ['a', 'b', 'c']
    assert all(GEOM.in_box(p) for p in world.objects.values())
    first = states_visited(task)[:11]
    assert first == ['select', 'parking', 'aligning', 'approaching', 'grasping', 'lifting', 'withdrawing',
                     'moving', 'releasing', 'verifying', 'select']
    assert [r['result'] for r in task.summary()] == ['placed'] * 3
    assert all(r['attempts'] == 1 and r['time'] > 0 for r in task.summary())
    assert 'no object left' in task.reason


def test_front_most_object_first():
    task, world = ShelfTask(GEOM), World()
    run(task, world)
    picked = [w.split(':')[0] for _, _, to, w in task.transitions if to == 'parking']
    assert picked == ['a', 'b', 'c']   # x = 0.90, 0.95, 1.00


def test_same_inputs_same_run():
    a, b = ShelfTask(GEOM), ShelfTask(GEOM)
    ca, cb = run(a, World()), run(b, World())
    assert a.transitions == b.transitions
    assert len(ca) == len(cb)
    for (_, x), (_, y) in zip(ca, cb):
        assert (x.palm_target is None) == (y.palm_target is None)
        if x.palm_target is not None:
            assert x.palm_target.as_list() == y.palm_target.as_list()


def test_approach_is_a_straight_line_and_the_hand_turns_only_at_the_safe_pose():
    task, world = ShelfTask(GEOM), World()
    cmds = run(task, world, until=lambda t: t.state == State.GRASPING)
    appr = [c.palm_target.position for s, c in cmds if s == State.APPROACHING]
    a, b = appr[0], appr[-1]
    d = (b - a) / np.linalg.norm(b - a)
    for p in appr:
        assert np.linalg.norm(np.cross(p - a, d)) < 1e-6
    assert np.allclose(d, [1.0, 0.0, 0.0], atol=1e-6)   # along the palm normal z of H (= +x)
    for s, c in cmds:
        if s in (State.ALIGNING, State.APPROACHING):
            assert np.allclose(np.abs(c.palm_target.quaternion), np.abs(H_FORWARD), atol=1e-9)
        if s == State.PARKING:
            assert c.palm_target.position[0] <= GEOM.safe_at + 1e-9


def test_motion_clock_caps_a_sim_time_jump():
    cfg = TaskConfig()
    task, world = ShelfTask(GEOM, cfg), World()
    run(task, world, until=lambda t: t.state == State.PARKING)
    before = task.update(world.obs()).palm_target
    world.t += 0.5                        # the task was starved: sim time jumped
    after = task.update(world.obs()).palm_target
    step = np.linalg.norm(after.position - before.position)
    assert 0.0 < step <= cfg.v_max * cfg.max_motion_step * 1.875 + 1e-9   # min-jerk peak speed 15/8


def test_failed_grasp_is_retried_with_the_next_grasp():
    task, world = ShelfTask(GEOM), World()
    world.slip = {'a': 1}
    run(task, world)
    rec = task.records['a']
    assert rec.result == 'placed' and rec.attempts == 2
    assert rec.failures and 'not lifted' in rec.failures[0]
    assert 'recovering' in states_visited(task)
    assert np.linalg.norm(rec.tried[0].position - rec.tried[1].position) > 0.005   # a different grasp
    assert task.score == 15


def test_gives_up_after_max_attempts_and_names_it():
    task, world = ShelfTask(GEOM, TaskConfig(max_attempts=2)), World(n_grasps=5)
    world.slip = {'b': 99}
    run(task, world)
    assert task.state == State.DONE
    assert task.records['b'].result == 'gave up' and task.records['b'].attempts == 2
    assert task.score == 10
    assert 'gave up: b' in task.reason


def test_runs_out_of_grasps():
    task, world = ShelfTask(GEOM, TaskConfig(max_attempts=5)), World(n_grasps=2)
    world.slip = {'c': 99}
    run(task, world)
    assert task.records['c'].attempts == 2
    assert task.state == State.DONE
    assert 'no feasible grasp' in task.reason and 'c (2 grasp(s) tried' in task.reason


def test_no_feasible_grasp_for_any_object_stops_and_says_why():
    task, world = ShelfTask(GEOM), World()
    world.no_grasps = {'a', 'b', 'c'}
    run(task, world)
    assert task.state == State.DONE
    assert task.score == 0
    assert 'no feasible grasp for any remaining object' in task.reason
    assert 'collision-free grasp' in task.reason
    assert [r['result'] for r in task.summary()] == ['no grasp'] * 3
    assert [r.object_id for r in world.requests] == ['a', 'b', 'c']


def test_infeasible_object_is_asked_again_after_a_placement():
    task, world = ShelfTask(GEOM), World()
    world.no_grasps = {'a'}
    run(task, world)
    assert task.placed() == ['b', 'c']
    asked = [r.object_id for r in world.requests]
    assert asked.count('a') == 3   # in each of the three rounds
    assert task.records['a'].result == 'no grasp'


def test_dropped_while_moving_counts_and_object_is_lost():
    task, world = ShelfTask(GEOM), World()
    world.slip_in_move = {'a'}
    run(task, world)
    rec = task.records['a']
    assert any('dropped' in f for f in rec.failures)
    assert rec.result in ('lost', 'placed')
    # the drop happened at y > 0.3, i.e. over or near the box: by the simulator's state only
    assert (rec.result == 'placed') == GEOM.in_box(world.objects['a'])


def test_stuck_object_fails_verification_then_is_retried():
    task, world = ShelfTask(GEOM), World()
    world.stuck = {'a'}
    run(task, world, max_steps=9000, until=lambda t: t.records['a'].failures)
    assert 'not in the box after release' in task.records['a'].failures[0]
    assert task.state == State.RECOVERING


def test_blocked_hand_times_out_in_parking():
    cfg = TaskConfig()
    task, world = ShelfTask(GEOM, cfg), World()
    world.follow = False                      # the arm never moves
    cmds = run(task, world, max_steps=2000, until=lambda t: t.records and t.records['a'].failures)
    assert 'could not reach the safe pose' in task.records['a'].failures[0]
    parking = sum(1 for s, _ in cmds if s == State.PARKING)
    path_time = task.transitions[1][0]
    assert parking * DT >= cfg.settle_timeout and path_time < 1.0


def test_settle_time_counts_from_the_path_end_when_sim_time_runs_ahead():
    task, world = ShelfTask(GEOM), World()
    run(task, world, until=lambda t: t.state == State.PARKING)
    for _ in range(400):                      # the simulator runs 4x faster than the task ticks
        world.t += 3 * DT
        cmd = task.update(world.obs())
        world.apply(task, cmd)
        if task.state != State.PARKING:
            break
    assert task.state == State.ALIGNING
    assert not task.records['a'].failures


def test_planner_slow_then_back_recovers():
    cfg = TaskConfig(planner_timeout=2.0)
    task, world = ShelfTask(GEOM, cfg), World()
    world.planner_silent = 2                  # a restarting planner drops two requests
    run(task, world)
    assert task.state == State.DONE and task.score == 15
    assert [r.object_id for r in world.requests[:3]] == ['a', 'a', 'a']


def test_late_reply_to_an_abandoned_request_is_ignored():
    cfg = TaskConfig(planner_timeout=1.0)
    task, world = ShelfTask(GEOM, cfg), World()
    world.planner_delay = 1.5                # every answer arrives after the timeout
    run(task, world, max_steps=600)
    assert task.state == State.FAILED
    assert 'planner silent' in task.reason
    assert len(world.requests) == cfg.planner_retries + 1


def test_a_slow_reply_with_progress_is_waited_for_and_a_silent_one_is_not():
    """planner_timeout detects a silent peer: it counts from the last sign of progress, not the request."""
    cfg = TaskConfig(planner_timeout=1.0)
    task, world = ShelfTask(GEOM, cfg), World()
    world.planner_delay = 5.0                # the reply comes 5 s after the request ...
    run(task, world, until=lambda t: t.awaiting_plan is not None)
    rid = task.awaiting_plan
    while task.state == State.SELECT and world.wall < 10.0:
        task.plan_progress(rid, world.wall)      # ... with progress all along (a rehearsal stepping)
        task.plan_progress(rid + 7, world.wall + 99.0)   # another request's progress: ignored
        run(task, world, start=False, max_steps=1)
    assert task.state == State.PARKING
    assert len(world.requests) == 1                               # never timed out and asked again
    # without progress the same slow reply is given up after planner_timeout
    task2, world2 = ShelfTask(GEOM, cfg), World()
    world2.planner_delay = 5.0
    run(task2, world2, until=lambda t: len(world2.requests) > 1)
    assert len(world2.requests) == 2


def test_planner_never_answers_fails_within_a_bound():
    cfg = TaskConfig(planner_timeout=3.0, planner_retries=2)
    task, world = ShelfTask(GEOM, cfg), World()
    world.planner_silent = 10 ** 6
    run(task, world, max_steps=100000)
    assert task.state == State.FAILED
    assert 'planner silent for 3 s on a' in task.reason
    assert world.wall <= (cfg.planner_retries + 1) * cfg.planner_timeout + 0.5
    assert task.records['a'].result == 'not tried'


def test_planner_errors_are_retried_after_a_delay_then_fail():
    cfg = TaskConfig(planner_retry_delay=0.5, planner_retries=3)
    task, world = ShelfTask(GEOM, cfg), World()
    world.planner_errors = 2
    run(task, world)
    assert task.state == State.DONE and task.score == 15
    gap = world.requests[1]
    assert gap.object_id == 'a'
    task2, world2 = ShelfTask(GEOM, cfg), World()
    world2.planner_errors = 99
    run(task2, world2, max_steps=5000)
    assert task2.state == State.FAILED and 'not available' in task2.reason
    assert len(world2.requests) == cfg.planner_retries + 1


def test_the_machine_waits_for_the_planner_through_a_retry_delay():
    """waits_for_planner (a lock-step node holds the world meanwhile) from the request through an error
    and the retry delay until the reply, and no longer once an attempt starts."""
    cfg = TaskConfig(planner_retry_delay=0.5)
    task, world = ShelfTask(GEOM, cfg), World()
    world.planner_errors = 1
    seen = []
    run(task, world, until=lambda t: seen.append((t.state, t.waits_for_planner)) or t.state == State.PARKING)
    waiting = [w for st, w in seen if st == State.SELECT]
    assert len(waiting) > 10 and all(waiting[1:])   # from the first request on, through error and retry
    assert len(world.requests) == 2 and not task.waits_for_planner


def test_simulator_reset_is_noticed():
    task, world = ShelfTask(GEOM), World()
    run(task, world, until=lambda t: t.state == State.MOVING)
    world.t = 0.0                           # the clock went back
    cmd = task.update(world.obs())
    assert task.state == State.FAILED and 'reset' in task.reason
    assert cmd.palm_target is None and cmd.request is None
    assert task.records['a'].result == 'interrupted'
    assert task.update(world.obs()).palm_target is None    # it stays stopped


def test_simulator_reset_with_a_monotonic_clock_is_noticed_by_the_hand_jump():
    task, world = ShelfTask(GEOM), World()
    run(task, world, until=lambda t: t.state == State.WITHDRAWING)
    world.palm = Pose((0.0, 0.0, 0.65), H_FORWARD)     # back at the start; the clock keeps going
    world.t += DT
    task.update(world.obs())
    assert task.state == State.FAILED and 'hand jumped' in task.reason


def test_simulator_reset_flag_from_the_node():
    task, world = ShelfTask(GEOM), World()
    run(task, world, until=lambda t: t.state == State.APPROACHING)
    world.reset = True
    task.update(world.obs())
    assert task.state == State.FAILED and 'reset' in task.reason


def test_simulator_that_stops_advancing_fails_the_task():
    cfg = TaskConfig(sim_timeout=2.0)
    task, world = ShelfTask(GEOM, cfg), World()
    run(task, world, until=lambda t: t.state == State.ALIGNING)
    world.clock_frozen = True
    run(task, world, start=False, max_steps=1000)
    assert task.state == State.FAILED and 'did not advance' in task.reason


def test_waits_for_start_then_for_a_scene():
    task, world = ShelfTask(GEOM), World()
    for _ in range(50):
        cmd = task.update(world.obs())
        assert cmd.palm_target is None and cmd.request is None
        world.apply(task, cmd)
    assert task.state == State.WAIT
    assert task.start() == (True, 'task started')
    # a second start while it waits for a scene is refused: it was started already (it once said
    # "task started" to every call)
    assert task.start() == (False, 'task already started: it waits for the first scene')
    task.update(world.obs())
    assert task.state == State.SELECT
    assert task.start()[0] is False
    empty = ShelfTask(GEOM, TaskConfig(sim_timeout=1.0))
    empty.start()
    for k in range(300):
        empty.update(Observation(0.01 * k, 0.01 * k, None, {}))
    assert empty.state == State.FAILED and 'no objects in the scene' in empty.reason


def test_bad_input_and_config_are_refused():
    with pytest.raises(TaskError):
        TaskConfig(max_attempts=0)
    with pytest.raises(TaskError):
        TaskConfig(t_approach=float('nan'))
    with pytest.raises(TaskError):
        TaskConfig(planner_timeout=0.0)
    task = ShelfTask(GEOM)
    with pytest.raises(TaskError):
        task.update(Observation(float('nan'), 0.0, None, {}))
    with pytest.raises(TaskError):
        task.update({'t': 0.0})
    with pytest.raises(TaskError):
        TaskGeometry.from_scene(build_scene('table', objects=[]))


def test_geometry_of_the_competition_shelf():
    assert GEOM.pick_lo[0] == pytest.approx(0.82) and GEOM.pick_hi[2] == pytest.approx(0.798)
    assert GEOM.box_hi[2] == pytest.approx(0.3)
    assert GEOM.in_box((0.3, 0.65, 0.1)) and not GEOM.in_box((0.3, 0.65, 0.4))
    assert GEOM.in_pick((0.9, 0.0, 0.6)) and not GEOM.in_pick((0.5, 0.0, 0.6))
    assert GEOM.safe_at < GEOM.pick_lo[0] - 0.25 and (GEOM.safe_axis, GEOM.safe_sign) == (0, -1.0)


def test_interpolation_helpers():
    assert min_jerk(0.0) == 0.0 and min_jerk(1.0) == 1.0 and min_jerk(0.5) == pytest.approx(0.5)
    assert min_jerk(-1.0) == 0.0 and min_jerk(2.0) == 1.0
    qa = np.array([0.0, 0.0, 0.0, 1.0])
    qb = np.array([0.0, 0.0, math.sin(0.5), math.cos(0.5)])   # 1 rad about z
    q = slerp(qa, qb, 0.5)
    assert q == pytest.approx([0.0, 0.0, math.sin(0.25), math.cos(0.25)])
    assert slerp(qa, -qb, 0.5) == pytest.approx(q)            # the short way round
    p = interpolate(Pose((0, 0, 0)), Pose((1, 2, 3), qb), 0.25)
    assert p.position == pytest.approx([0.25, 0.5, 0.75])


def _recovering_legs(cmds):
    """The commands of each recovering stretch, with the state before it."""
    legs, cur, before = [], None, None
    for s, c in cmds:
        if s == State.RECOVERING:
            if cur is None:
                cur = []
                legs.append((before, cur))
            cur.append(c)
        else:
            cur, before = None, s
    return legs


def test_a_failed_lift_sets_the_object_down_and_opens_on_a_ramp():
    task, world = ShelfTask(GEOM), World()
    world.slip = {'a': 1}
    legs = _recovering_legs(run(task, world))
    assert legs and legs[0][0] == State.LIFTING
    cmds = legs[0][1]
    grasp_z = 0.56 + 0.0   # the world's grasps of 'a': 0.56 + 0.01 k; the first one is tried first
    closed = [c for c in cmds if c.synergy > 0.9]
    assert closed, 'the hand stays closed while it goes back down'
    assert min(c.palm_target.position[2] for c in closed) == pytest.approx(grasp_z, abs=1e-6)
    sig = [c.synergy for c in cmds]
    assert sig[-1] == 0.0
    assert max(abs(a - b) for a, b in zip(sig, sig[1:])) < 0.1   # a ramp, not a step
    assert all(x >= y - 1e-9 for x, y in zip(sig, sig[1:]))       # only opening


@pytest.mark.parametrize('where', ['withdrawing', 'moving'])
def test_a_drop_after_leaving_the_grasp_goes_on_out_never_back_into_the_shelf(where):
    task, world = ShelfTask(GEOM), World()
    if where == 'withdrawing':
        world.slip_in_withdraw = {'a'}
    else:
        world.slip_in_move = {'a'}
    legs = _recovering_legs(run(task, world))
    assert legs and legs[0][0] == State(where)
    xs = [c.palm_target.position[0] for c in legs[0][1]]
    assert max(xs) <= xs[0] + 1e-9                     # never back toward the shelf
    assert xs[-1] <= GEOM.safe_at + 1e-9                 # and out at the safe distance
    assert task.records['a'].failures and 'dropped' in task.records['a'].failures[0]


def _hand_points():
    from softhand_sim.hand import hand_urdf_path
    from softhand_sim.hand.model import load_hand_model
    return load_hand_model(hand_urdf_path('softhand')).extent_points()


def test_a_sagging_object_is_lifted_on_until_it_clears_the_lip():
    cfg = TaskConfig()
    task, world = ShelfTask(GEOM, cfg, hand_points=_hand_points()), World()
    world.sag = {'a': 0.5}            # rises half as much as the hand: 3.5 cm for the 7 cm lift
    cmds = run(task, world, until=lambda t: t.state == State.WITHDRAWING)
    grasp_z = 0.56
    top = max(c.palm_target.position[2] for s, c in cmds if s == State.LIFTING)
    assert cfg.lift < top - grasp_z <= cfg.lift_max + 1e-9            # 3.5 cm after 7: on to 10
    assert world.objects['a'][2] - grasp_z >= cfg.lip_clear - 1e-6
    assert any('more' in why for _, frm, to, why in task.transitions if frm == to == 'lifting')
    task2, world2 = ShelfTask(GEOM, cfg, hand_points=_hand_points()), World()
    world2.sag = {'a': 0.7}           # 4.9 cm after 7, needs 5: a few mm more
    cmds = run(task2, world2, until=lambda t: t.state == State.WITHDRAWING)
    top = max(c.palm_target.position[2] for s, c in cmds if s == State.LIFTING)
    assert cfg.lift < top - grasp_z < cfg.lift_max
    assert world2.objects['a'][2] - grasp_z >= cfg.lip_clear - 1e-6


def test_a_front_grasp_rises_only_where_the_hand_has_room_under_the_shelf_top():
    """The planner checked the closed hand raised by lip_clear: a front grasp rises that much without
    hand points, and with them as far as the whole hand's top stays under the shelf's top (a tall
    object's grasp: no higher than lip_clear), never less than lip_clear."""
    from softhand_task.machine.shelf_task import LIFT_TOLERANCE
    cfg = TaskConfig()
    pts = _hand_points()

    def rise(task, z):
        world = World(objects={'a': np.array([0.95, 0.0, z])})
        cmds = run(task, world, until=lambda t: t.state == State.WITHDRAWING)
        return max(c.palm_target.position[2] for s, c in cmds if s == State.LIFTING) - z

    assert rise(ShelfTask(GEOM, cfg), 0.56) == pytest.approx(cfg.lip_clear + LIFT_TOLERANCE, abs=1e-9)
    assert rise(ShelfTask(GEOM, cfg, hand_points=pts), 0.56) == pytest.approx(cfg.lift, abs=1e-9)
    top = float(np.max(pts @ Pose((0, 0, 0), H_FORWARD).rotation()[2]))   # the reach above H
    z_tall = GEOM.pick_hi[2] - top - 0.06                        # 6 cm of room over the hand
    with_points = ShelfTask(GEOM, cfg, hand_points=pts)
    assert rise(with_points, z_tall) == pytest.approx(0.06 - LIFT_TOLERANCE, abs=1e-6)
    z_taller = GEOM.pick_hi[2] - top - 0.02
    with_points = ShelfTask(GEOM, cfg, hand_points=pts)
    assert rise(with_points, z_taller) == pytest.approx(cfg.lip_clear + LIFT_TOLERANCE, abs=1e-9)


def test_a_top_grasp_with_the_hands_points_rises_to_its_back_under_the_shelf_top():
    """From above the hand's back (its points, not the palm_back constant) sets the room."""
    from softhand_sim.world.scenes import H_DOWN
    from softhand_task.machine.shelf_task import LIFT_TOLERANCE
    cfg, pts = TaskConfig(), _hand_points()
    back = float(np.max(pts @ Pose((0, 0, 0), H_DOWN).rotation()[2]))   # above H, palm down
    assert 0.015 < back < cfg.palm_back
    z = GEOM.pick_hi[2] - back - 0.06
    task, world = ShelfTask(GEOM, cfg, hand_points=pts), World(objects={'a': np.array([0.95, 0.0, z - 0.02])})
    world.grasps = lambda oid: [Pose(world.objects[oid] + (0.0, 0.0, 0.02), H_DOWN)]
    cmds = run(task, world, until=lambda t: t.state == State.WITHDRAWING)
    up = max(c.palm_target.position[2] for s, c in cmds if s == State.LIFTING) - z
    assert up == pytest.approx(0.06 - LIFT_TOLERANCE, abs=1e-6)


def test_a_top_grasp_slides_in_under_the_shelf_top_and_lifts_no_higher_than_it_allows():
    """Palm down on the top of a tall object: the hand comes level from in front of the shelf 3 cm above
    the grasp, goes down, lifts at most to palm_back under the shelf's top, and leaves level."""
    from softhand_planner.scene.approach import SLIDE_DROP
    from softhand_sim.world.scenes import H_DOWN

    cfg = TaskConfig()
    task, world = ShelfTask(GEOM, cfg), World(objects={'a': np.array([0.95, 0.0, 0.70])})
    world.grasps = lambda oid: [Pose(world.objects[oid] + (0.0, 0.0, 0.02), H_DOWN)]
    grasp_z = 0.72
    cmds = run(task, world, until=lambda t: t.state == State.MOVING)
    appr = [c.palm_target.position for s, c in cmds if s == State.APPROACHING]
    assert max(p[2] for p in appr) == pytest.approx(grasp_z + SLIDE_DROP, abs=1e-9)
    level = [p for p in appr if p[0] < 0.95 - 1e-6]
    assert level and all(abs(p[2] - (grasp_z + SLIDE_DROP)) < 1e-9 for p in level)   # level, then down
    up = max(c.palm_target.position[2] for s, c in cmds if s in (State.LIFTING, State.WITHDRAWING))
    room = GEOM.pick_hi[2] - cfg.palm_back - grasp_z
    assert up - grasp_z == pytest.approx(min(cfg.lift, room), abs=1e-9) and room < cfg.lift
    out = [c.palm_target.position for s, c in cmds if s == State.WITHDRAWING]
    assert all(abs(p[2] - up) < 1e-9 for p in out)                    # out of the shelf level
    assert out[-1][0] <= GEOM.safe_at + 1e-9


def test_an_object_clinging_to_the_open_hand_is_shaken_off_palm_down():
    cfg = TaskConfig()
    task, world = ShelfTask(GEOM, cfg), World(objects={'a': np.array([0.90, 0.0, 0.56])})
    world.cling = {'a'}
    run(task, world)
    assert task.placed() == ['a'] and task.records['a'].attempts == 1
    assert any('clings' in why for _, _, to, why in task.transitions if to == 'releasing')
    # an object that never lets go is given up after release_rounds more rounds, not forever
    task2, world2 = ShelfTask(GEOM, cfg), World(objects={'a': np.array([0.90, 0.0, 0.56])})
    world2.stuck = {'a'}
    run(task2, world2)
    rounds = [why for _, _, to, why in task2.transitions if to == 'releasing' and 'clings' in why]
    assert len(rounds) == cfg.release_rounds
    assert task2.records['a'].result != 'placed' and 'not in the box' in task2.records['a'].failures[0]


def test_a_last_resort_grasp_waits_until_no_other_object_has_one():
    """The front-most object 'a' only has a last-resort grasp (marginal, or tipping a neighbour): 'b'
    and 'c' go first, 'a' last; once deferred, 'a' is asked after the others in the later rounds, so it
    is asked (and rehearsed) twice, not once per round."""
    task, world = ShelfTask(GEOM, TaskConfig()), World()
    world.last_resort = {'a'}
    run(task, world)
    assert task.state == State.DONE and task.score == 15
    attempts = [to for _, frm, to, why in task.transitions if to == 'parking']
    order = [why.split(':')[0] for _, frm, to, why in task.transitions if to == 'parking']
    assert len(attempts) == 3 and order[-1] == 'a' and order[0] != 'a', order
    asked = [r.object_id for r in world.requests]
    assert asked.count('a') == 2 and asked[0] == 'a', asked
