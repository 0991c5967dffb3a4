"""The approach rule shared by the planner's filter and the task: the paper's line, the entry leg and
the slid top grasp under the shelf's top; the checked offsets follow the flown path."""

import numpy as np
import pytest

from softhand_planner.scene.approach import SLIDE_DROP, ApproachRule
from softhand_sim.poses import Pose
from softhand_sim.world.scenes import H_DOWN, H_FORWARD, build_scene


@pytest.fixture(scope='module')
def shelf_rule():
    return ApproachRule.for_scene(build_scene('shelf', objects=[]))


def test_open_scene_keeps_the_papers_line():
    rule = ApproachRule.for_scene(build_scene('table', objects=[]))
    top = Pose((0.6, 0.0, 0.45), H_DOWN)
    pre, g = rule.path(top)
    np.testing.assert_allclose(pre.position, top.position + (0, 0, 0.10), atol=1e-12)   # 10 cm up along -z_H
    assert g is top or np.allclose(g.position, top.position)
    assert not rule.slid(top.rotation()[None])[0]


def test_front_grasp_deep_in_the_shelf_enters_level_to_its_pre_grasp(shelf_rule):
    g = Pose((1.0, 0.05, 0.6), H_FORWARD)              # palm toward +x, pre-grasp at x 0.9: inside
    path = shelf_rule.path(g)
    assert len(path) == 3
    entry, pre, _ = (p.position for p in path)
    np.testing.assert_allclose(pre, (0.9, 0.05, 0.6), atol=1e-12)
    assert entry[0] == pytest.approx(shelf_rule.entry) and entry[0] < 0.8       # in front of the shelf
    np.testing.assert_allclose(entry[1:], pre[1:], atol=1e-12)                    # level, straight in
    # a grasp whose pre-grasp is already in front of the shelf has no entry leg
    assert len(shelf_rule.path(Pose((0.70, 0.0, 0.6), H_FORWARD))) == 2


def test_top_grasp_under_the_shelf_top_slides_in_then_drops(shelf_rule):
    g = Pose((0.95, -0.1, 0.72), H_DOWN)
    assert shelf_rule.slid(g.rotation()[None])[0]
    start, above, grasp = (p.position for p in shelf_rule.path(g))
    np.testing.assert_allclose(above, g.position + (0, 0, SLIDE_DROP), atol=1e-12)
    assert start[2] == pytest.approx(above[2]) and start[0] == pytest.approx(shelf_rule.entry)
    assert np.allclose(grasp, g.position)
    # the hand never rises above `drop` over the grasp, in the approach or in the retreat
    out = shelf_rule.retreat(g, 0.04)
    assert len(out) == 1 and out[0].position[2] == pytest.approx(g.position[2] + 0.04)
    assert out[0].position[0] == pytest.approx(shelf_rule.entry)


def test_checked_offsets_follow_the_flown_path(shelf_rule):
    grasps = [Pose((0.95, -0.1, 0.72), H_DOWN), Pose((1.0, 0.05, 0.6), H_FORWARD),
              Pose((0.70, 0.0, 0.6), H_FORWARD)]
    T = np.array([g.matrix() for g in grasps])
    off = shelf_rule.offsets(T, 0.01)
    for k, g in enumerate(grasps):
        path = [p.position - g.position for p in shelf_rule.path(g)]
        np.testing.assert_allclose(off[k, -1], path[0], atol=1e-12)        # ends at the first pose
        steps = np.linalg.norm(np.diff(np.vstack([[0, 0, 0], off[k]]), axis=0), axis=1)
        assert steps.max() <= 0.01 + 1e-12                                   # no gap wider than a step
        for p in path:                                                       # every waypoint is checked
            assert np.min(np.linalg.norm(np.vstack([[0, 0, 0], off[k]]) - p, axis=1)) < 1e-12


def test_bad_rules_are_refused():
    with pytest.raises(ValueError):
        ApproachRule(distance=float('nan'))
    with pytest.raises(ValueError):
        ApproachRule(slide=(0.0, 0.0, 1.0))                 # a slide must be horizontal
    with pytest.raises(ValueError):
        ApproachRule(drop=-0.01)
    with pytest.raises(ValueError):
        ApproachRule().offsets(np.eye(4)[None], step=0.0)
