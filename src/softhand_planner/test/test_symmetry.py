"""A ball's grasps at every turn about the vertical (softhand_planner.scene.symmetry)."""

import math

import numpy as np
import pytest

from softhand_planner.database.grasp_db import StoredGrasp
from softhand_planner.scene.approach import ApproachRule
from softhand_planner.scene.scene_filter import SceneFilter
from softhand_planner.scene.symmetry import BALL_TURNS, symmetric_grasps, turned
from softhand_sim.hand.model import load_hand_model
from softhand_sim.poses import Pose
from softhand_sim.world.objects import get_object
from softhand_sim.world.scenes import H_DOWN, build_scene


def _yawed(yaw: float) -> np.ndarray:
    return np.array((0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)))


def _palm_down(yaw: float, r: float) -> Pose:
    """H above a ball of radius r at the object frame's origin, fingers turned yaw from world +x, the
    ball 4 cm toward the fingers."""
    turn = Pose((0.0, 0.0, 0.0), _yawed(yaw))
    return turn * Pose((-0.04, 0.0, r + 0.002), H_DOWN)


def test_every_grasp_comes_at_every_turn_about_the_vertical_with_its_index():
    g = StoredGrasp('ball_070', 7, _palm_down(0.3, 0.035), True, 0.6)
    out = turned([g])
    assert len(out) == BALL_TURNS and out[0] is g
    assert {x.candidate_index for x in out} == {7}
    p0 = g.pose.position
    for k, x in enumerate(out):
        p = x.pose.position
        assert p[2] == pytest.approx(p0[2]) and np.hypot(*p[:2]) == pytest.approx(np.hypot(*p0[:2]))
        # the approach keeps its tilt from the vertical; the turn is k steps of 360 / BALL_TURNS
        assert x.pose.rotation()[2, 2] == pytest.approx(g.pose.rotation()[2, 2])
        yaw = math.atan2(p[1], p[0]) - math.atan2(p0[1], p0[0])
        assert math.remainder(yaw - 2 * math.pi * k / BALL_TURNS, 2 * math.pi) == pytest.approx(0, abs=1e-9)


def test_only_a_ball_is_turned():
    g = StoredGrasp('x', 0, _palm_down(0.0, 0.035), True, 0.5)
    assert len(symmetric_grasps(get_object('ball_070'), [g])) == BALL_TURNS
    assert symmetric_grasps(get_object('cracker_box'), [g]) == [g]


def test_a_ball_against_the_wall_is_grasped_with_the_fingers_along_it():
    """Fingers pointing into the start box's wall: blocked; a turn of the same grasp fits."""
    scene = build_scene('balls', objects=[])
    hand = load_hand_model('softhand')
    start = scene.regions['start']
    r = 0.05
    ball = Pose((0.5 * (start.x[0] + start.x[1]), start.y[1] - r - 0.01, start.z + r))
    into_wall = StoredGrasp('ball_100', 3, _palm_down(math.pi / 2, r), True, 0.6)
    f = SceneFilter(hand, scene.fixture_boxes(), clearance=-0.003, approach=ApproachRule.for_scene(scene),
                    lift=scene.lift)
    assert f.filter([into_wall], ball) == []
    kept = f.filter(turned([into_wall]), ball)
    assert kept and all(g.candidate_index == 3 for g in kept)
    for g in kept:   # the fingers (y of H) run along the wall, not into it
        assert abs(g.pose.rotation()[1, 1]) < 0.9
