"""The ball task's rules in the pick machine (competition.md task 1): top-most ball first, a ball under
another after the others, +1 per ball in the box and -0.5 per ball dropped outside both boxes."""

import numpy as np
import pytest

from softhand_sim.poses import Pose
from softhand_sim.world.scenes import H_DOWN, build_scene
from softhand_task.machine.shelf_task import Observation, PlanReply, ShelfTask, State, TaskGeometry
from softhand_task.machine.task_types import BALL_RULES, SHELF_RULES, PickRules

GEOM = TaskGeometry.from_scene(build_scene('balls', objects=[]))
START = np.array([0.6, 0.3, 0.06])   # inside the start box, on its bottom
IN_BOX = np.array([0.6, -0.3, 0.06])
FLOOR = np.array([0.6, 0.0, 0.05])   # between the boxes
PALM = Pose((0.6, 0.0, 0.6), H_DOWN)


def _obs(t, balls):
    return Observation(t, t, PALM, {k: Pose(v) for k, v in balls.items()})


def _first_request(balls):
    task = ShelfTask(GEOM)
    task.start()
    for k in range(3):
        cmd = task.update(_obs(0.01 * k, balls))
        if cmd.request is not None:
            return task, cmd.request
    raise AssertionError('no planner request')


def test_ball_geometry_is_the_start_box_and_the_box_beside_it():
    assert GEOM.rules is BALL_RULES
    assert GEOM.in_pick(START) and not GEOM.in_pick(IN_BOX) and GEOM.in_box(IN_BOX)
    assert not GEOM.in_pick(FLOOR) and not GEOM.in_box(FLOOR)
    assert GEOM.ceiling is None and GEOM.pick_hi[2] == pytest.approx(0.25)
    # the hand parks above the start box's rim, and is put there from below
    assert not GEOM.is_safe((0.6, 0.3, 0.3)) and GEOM.is_safe((0.6, 0.3, 0.4))
    assert GEOM.safe_point((0.6, 0.3, 0.2)) == pytest.approx((0.6, 0.3, 0.35))
    assert GEOM.box_drop_point() == pytest.approx((0.6, -0.3, 0.45))


def test_the_top_most_ball_goes_first_and_a_buried_one_comes_last():
    low, high = START + (-0.1, -0.05, 0.0), START + (0.1, 0.05, 0.09)
    under = high + (0.03, 0.0, -0.08)                      # 3 cm beside the high ball's centre, below it
    task, req = _first_request({'low': low, 'high': high, 'under': under})
    assert req.object_id == 'high'
    assert task._remaining(_obs(0.1, {'low': low, 'high': high, 'under': under})) == ['high', 'low', 'under']
    # once the high ball is gone, the one under it is free
    assert task._remaining(_obs(0.2, {'low': low, 'high': IN_BOX, 'under': under})) == ['under', 'low']


def test_a_dropped_ball_costs_half_a_point_and_the_held_one_nothing():
    task, req = _first_request({'a': START, 'b': START + (0.1, 0.0, 0.0), 'c': START + (-0.1, 0.0, 0.0)})
    task.on_plan(PlanReply(req.request_id, (Pose(START + (0.0, 0.0, 0.05), H_DOWN),), ('#1',)))
    task.update(_obs(0.1, {'a': START, 'b': START + (0.1, 0.0, 0.0), 'c': START + (-0.1, 0.0, 0.0)}))
    assert task.state == State.PARKING
    held = task.current_object
    # the held ball in the air is not dropped; one ball in the box, one on the floor
    others = [k for k in ('a', 'b', 'c') if k != held]
    task.update(_obs(0.2, {held: np.array([0.6, 0.0, 0.5]), others[0]: IN_BOX, others[1]: FLOOR}))
    assert task.score == 0.5
    task.update(_obs(0.3, {held: IN_BOX + (0.1, 0.0, 0.0), others[0]: IN_BOX, others[1]: FLOOR}))
    assert task.score == 1.5


def test_scores_are_whole_numbers_when_they_can_be():
    assert SHELF_RULES.score(5, 0) == 25 and isinstance(SHELF_RULES.score(5, 0), int)
    assert BALL_RULES.score(12, 1) == 11.5
    assert PickRules(points_placed=1.0, points_lost=0.5).score(2, 0) == 2


def test_a_scene_without_a_pick_space_is_refused_clearly():
    with pytest.raises(ValueError, match="scene 'table' has no shelf or start region"):
        TaskGeometry.from_scene(build_scene('table', objects=[]))
