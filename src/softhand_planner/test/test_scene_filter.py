"""The scene filter against the competition shelf: a wall-blocked grasp and a grasp whose approach
crosses the lip are dropped, a free one is kept, results are in the world frame and ranked."""

import math

import numpy as np
import pytest

from softhand_planner.database.grasp_db import StoredGrasp
from softhand_planner.scene.approach import ApproachRule
from softhand_planner.scene.hand_boxes import obb_overlap
from softhand_planner.scene.scene_filter import SceneFilter, SceneFilterError
from softhand_sim.hand.model import load_hand_model
from softhand_sim.poses import Pose
from softhand_sim.world.scenes import H_DOWN, H_FORWARD, shelf_scene


@pytest.fixture(scope='module')
def hand():
    return load_hand_model('softhand')


@pytest.fixture(scope='module')
def shelf():
    return shelf_scene(objects=[])


OBJECT = Pose((0.95, 0.0, 0.55), (0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)))  # yawed 90 deg


def stored(k, world_pose, quality):
    """A database grasp (object frame) that lands at world_pose when the object is at OBJECT."""
    return StoredGrasp('box', k, OBJECT.inverse() * world_pose, True, quality)


# H_FORWARD: palm normal (approach) along world +x, fingers up (world z), thumb side toward world +y.
FREE = Pose((0.90, 0.0, 0.62), H_FORWARD)
WALL = Pose((0.90, 0.20, 0.62), H_FORWARD)      # the hand reaches through the left side wall (y 0.25)
LIP = Pose((0.90, 0.0, 0.558), H_FORWARD)      # free at the grasp, but 2 cm low: the approach hits the lip


def test_drops_wall_and_lip_keeps_free(hand, shelf):
    flt = SceneFilter(hand, shelf.fixture_boxes())
    out = flt.filter([stored(0, WALL, 0.9), stored(1, LIP, 0.8), stored(2, FREE, 0.5)], OBJECT)
    assert [g.candidate_index for g in out] == [2]
    g = out[0]
    np.testing.assert_allclose(g.pose.position, FREE.position, atol=1e-9)          # world frame
    assert g.pose.quaternion @ FREE.quaternion == pytest.approx(1.0, abs=1e-9) or \
        g.pose.quaternion @ FREE.quaternion == pytest.approx(-1.0, abs=1e-9)
    np.testing.assert_allclose((g.base_pose * Pose.from_matrix(hand.T_base_grasp)).matrix(), FREE.matrix(),
                               atol=1e-9)
    # without the approach check the lip grasp is fine: it is the approach that drops it
    near = SceneFilter(hand, shelf.fixture_boxes(), approach_distance=0.0)
    kept = near.filter([stored(1, LIP, 0.8), stored(0, WALL, 0.9)], OBJECT)
    assert {g.candidate_index for g in kept} == {1}


def test_closed_hand_is_checked(hand, shelf):
    # palm 4 cm in front of the back wall: the open hand (15 mm in front of H) is clear, the closed
    # fingers (44 mm) reach into the wall
    pose = Pose((1.1 - 0.03, 0.0, 0.62), H_FORWARD)
    flt = SceneFilter(hand, shelf.fixture_boxes(), approach_distance=0.0)
    assert not flt.filter([stored(0, pose, 1.0)], OBJECT)
    flt_open_only = SceneFilter(hand, shelf.fixture_boxes(), approach_distance=0.0, closed_sigma=0.0)
    assert flt_open_only.filter([stored(0, pose, 1.0)], OBJECT)


def test_ranked_by_quality_and_rotation(hand, shelf):
    turned = Pose(FREE.position, (Pose((0, 0, 0), H_FORWARD) * Pose((0, 0, 0), (0, 0, 1, 0))).quaternion)
    turned = Pose((0.90, 0.05, 0.70), turned.quaternion)   # half a turn about the approach axis, still free
    grasps = [stored(0, turned, 0.8), stored(1, FREE, 0.6)]
    flt = SceneFilter(hand, shelf.fixture_boxes())
    assert [g.candidate_index for g in flt.filter(grasps, OBJECT)] == [0, 1]        # quality only
    ranked = flt.filter(grasps, OBJECT, palm_pose=Pose((0, 0, 0.65), H_FORWARD))
    assert [g.candidate_index for g in ranked] == [1, 0]                              # 0.6 vs 0.8 - 0.5
    assert ranked[0].rotation_distance == pytest.approx(0.0, abs=1e-6)
    assert ranked[1].rotation_distance == pytest.approx(math.pi, abs=1e-6)
    assert len(flt.filter(grasps, OBJECT, max_results=1)) == 1
    assert flt.filter([], OBJECT) == []


def test_fingers_that_close_through_the_lip_come_last(hand, shelf):
    """A grasp from above just behind the lip: the open hand passes over it and the closed fingers curl
    in front of it, but half way they go through it (and in a rehearsal they stop on it). It stays
    offered, after a swept grasp of lower quality."""
    over_lip = Pose((0.80, 0.0, 0.59), H_DOWN)
    flt = SceneFilter(hand, shelf.fixture_boxes(), approach_distance=0.0)
    t = np.array([over_lip.matrix(), FREE.matrix()])
    assert flt.free_mask(t).tolist() == [True, True]
    assert flt.swept_mask(t).tolist() == [False, True]
    out = flt.filter([stored(0, over_lip, 0.9), stored(1, FREE, 0.5)], OBJECT)
    assert [(g.candidate_index, g.swept) for g in out] == [(1, True), (0, False)]
    # open all the way (sigma 0) the sweep is the open hand: nothing to flag
    assert SceneFilter(hand, shelf.fixture_boxes(), closed_sigma=0.0).swept_mask(t).tolist() == [True, True]


def test_open_hand_free_is_the_filters_open_check(hand, shelf):
    """The offline candidates' support-plane check (hand_boxes.open_hand_free) is the open-hand check
    the scene filter makes: a database row's provenance covers only this kernel."""
    from softhand_planner.scene.hand_boxes import open_hand_free

    rng = np.random.default_rng(5)
    t = np.array([Pose((rng.uniform(0.7, 1.05), rng.uniform(-0.3, 0.3), rng.uniform(0.45, 0.75)),
                       rng.normal(size=4)).matrix() for _ in range(150)])
    free = open_hand_free(hand, shelf.fixture_boxes(), t)
    assert 10 < free.sum() < 140
    both = SceneFilter(hand, shelf.fixture_boxes(), approach_distance=0.0, closed_sigma=0.0).free_mask(t)
    assert np.array_equal(free, both)


def test_numpy_agrees_with_fcl(hand, shelf):
    rng = np.random.default_rng(3)
    poses = []
    for _ in range(150):
        p = (rng.uniform(0.7, 1.05), rng.uniform(-0.3, 0.3), rng.uniform(0.45, 0.75))
        q = rng.normal(size=4)
        poses.append(Pose(p, q))
    t = np.array([p.matrix() for p in poses])
    fast = SceneFilter(hand, shelf.fixture_boxes()).free_mask(t)
    ref = SceneFilter(hand, shelf.fixture_boxes(), backend='fcl').free_mask(t)
    assert 10 < fast.sum() < 140
    assert np.array_equal(fast, ref)


def test_obb_overlap_basic():
    eye = np.eye(3)[None]
    h = np.array([[0.5, 0.5, 0.5]])
    c = np.array([[0.0, 0.0, 0.0]])
    assert obb_overlap(c, eye, h, c + [[0.99, 0, 0]], eye, h)[0]
    assert not obb_overlap(c, eye, h, c + [[1.01, 0, 0]], eye, h)[0]
    r45 = Pose((0, 0, 0), (0, 0, math.sin(math.pi / 8), math.cos(math.pi / 8))).rotation()[None]
    # a 45 deg box reaches sqrt(2)/2 along x: overlaps at 1.2, not at 1.22
    assert obb_overlap(c, eye, h, c + [[1.2, 0, 0]], r45, h)[0]
    assert not obb_overlap(c, eye, h, c + [[1.22, 0, 0]], r45, h)[0]


def test_bad_input(hand, shelf):
    with pytest.raises(SceneFilterError, match='approach'):
        SceneFilter(hand, shelf.fixture_boxes(), approach_step=0.0)
    with pytest.raises(SceneFilterError, match='backend'):
        SceneFilter(hand, shelf.fixture_boxes(), backend='gpu')
    with pytest.raises(SceneFilterError, match='positive'):
        SceneFilter(hand, [((0.1, -0.1, 0.1), np.eye(4))])
    with pytest.raises(SceneFilterError, match='Pose'):
        SceneFilter(hand, shelf.fixture_boxes()).filter([FREE], [0, 0, 0])


def test_batched_closed_hand_matches_the_model(hand):
    """The per-grasp closed hand (batched forward kinematics) equals the model's own geometry."""
    from softhand_planner.scene.hand_boxes import BatchedHandBoxes

    inv = np.linalg.inv(hand.T_base_grasp)
    qs = [hand.free_closure(s) for s in (0.0, 0.4, 1.0)]
    qs[1] = {k: v * 0.7 for k, v in qs[1].items()}
    bt = BatchedHandBoxes(hand, inv)
    got = bt.poses(bt.angles(qs))
    for q, boxes in zip(qs, got):
        want = [inv @ s.T_base_shape for s in hand.collision_geometry(q)]
        assert np.allclose(boxes, np.array(want), atol=1e-12)


def test_closed_hand_checked_in_the_stored_configuration(hand, shelf):
    """A top grasp of a 3 cm flat object on the shelf bottom: the FREE-closed fingers reach 4.4 cm
    below the palm, into the bottom; the configuration the trial stored (fingers stopped by the object)
    does not. Without a stored configuration the filter falls back to the free closure."""
    top = Pose((0.93, 0.0, 0.5 + 0.03 + 0.009), (1.0, 0.0, 0.0, 0.0))         # palm down, 9 mm above
    assert abs(top.rotation()[2, 2] + 1.0) < 1e-12                         # H's z points down
    flt = SceneFilter(hand, shelf.fixture_boxes(), approach_distance=0.0)
    assert not flt.free_mask(top.matrix()[None])[0]
    held = {k: 0.08 * v for k, v in hand.free_closure(1.0).items()}          # stopped early by the object
    assert flt.free_mask(top.matrix()[None], [held])[0]
    assert not flt.free_mask(top.matrix()[None], [None])[0]
    g_with = StoredGrasp('box', 0, OBJECT.inverse() * top, True, 0.5, closed_q=held)
    g_without = StoredGrasp('box', 1, OBJECT.inverse() * top, True, 0.9)
    kept = flt.filter([g_with, g_without], OBJECT)
    assert [g.candidate_index for g in kept] == [0]
    fcl = SceneFilter(hand, shelf.fixture_boxes(), approach_distance=0.0, backend='fcl')
    assert [g.candidate_index for g in fcl.filter([g_with, g_without], OBJECT)] == [0]


def test_a_neighbour_blocks_the_grasp_it_stands_in(hand, shelf):
    from softhand_planner.scene.scene_filter import object_obstacles
    # a cracker box standing 8 cm to the left of the free grasp, where the open hand's side reaches
    box_pose = Pose((0.95, 0.08, 0.5 + 0.105 + 0.002))
    grasps = [stored(2, FREE, 0.5)]
    assert SceneFilter(hand, shelf.fixture_boxes()).filter(grasps, OBJECT)
    obstacles = object_obstacles({'cracker_box': box_pose, 'box': OBJECT}, exclude='box')
    assert len(obstacles) >= 1
    assert not SceneFilter(hand, shelf.fixture_boxes() + obstacles).filter(grasps, OBJECT)
    # far away (the other end of the shelf) it is no obstacle
    far = object_obstacles({'cracker_box': Pose((1.05, -0.2, 0.607))})
    assert SceneFilter(hand, shelf.fixture_boxes() + far).filter(grasps, OBJECT)
    # pressing into a neighbour is allowed as far as the clearance says
    grown = object_obstacles({'cracker_box': box_pose}, clearance=0.02)
    assert all(np.all(s >= 0.02) for s, _ in grown)


def test_a_top_grasp_under_the_shelf_top_is_slid_in_and_must_be_able_to_rise(hand, shelf):
    """Palm down on a 21 cm box's top (the shelf's top 30 cm above its floor): the paper's line from
    10 cm above runs through the shelf's top, the shelf's slid approach (level in, 3 cm down) does not;
    raised the 5 cm that carry an object over the lip (the shelf scene's lift) its back stays under the
    top, raised 6.5 cm it would not: no grasp then."""
    top = Pose((0.95, 0.0, 0.5 + 0.21 + 0.005), H_DOWN)
    g = [stored(0, top, 0.7)]
    assert not SceneFilter(hand, shelf.fixture_boxes()).filter(g, OBJECT)
    slid = ApproachRule.for_scene(shelf)
    assert shelf.lift == pytest.approx(0.05)
    assert SceneFilter(hand, shelf.fixture_boxes(), approach=slid).filter(g, OBJECT)
    assert SceneFilter(hand, shelf.fixture_boxes(), approach=slid, lift=shelf.lift).filter(g, OBJECT)
    assert not SceneFilter(hand, shelf.fixture_boxes(), approach=slid, lift=0.065).filter(g, OBJECT)
    fcl = SceneFilter(hand, shelf.fixture_boxes(), approach=slid, lift=0.065, backend='fcl')
    assert not fcl.filter(g, OBJECT)
    fcl_ok = SceneFilter(hand, shelf.fixture_boxes(), approach=slid, lift=shelf.lift, backend='fcl')
    assert fcl_ok.filter(g, OBJECT)
    # a front grasp deep in the shelf whose entry runs through the lip: the entry leg is checked too
    low = [stored(1, Pose((1.0, 0.0, 0.57), H_FORWARD), 0.5)]   # palm base 6 cm below H, under the lip's top
    assert SceneFilter(hand, shelf.fixture_boxes()).filter(low, OBJECT)        # grasp and pre-grasp free
    assert not SceneFilter(hand, shelf.fixture_boxes(), approach=slid).filter(low, OBJECT)
    with pytest.raises(SceneFilterError, match='lift'):
        SceneFilter(hand, shelf.fixture_boxes(), lift=-0.1)


def test_disputed_grasps_come_after_the_others_within_each_group():
    from types import SimpleNamespace as G

    from softhand_planner.scene.disputed import disputed_last

    kept = [G(candidate_index=k) for k in (5, 3, 8, 1, 7)]          # the first three clear of the neighbours
    stored = [G(candidate_index=k, disputed=k in (5, 7)) for k in (1, 3, 5, 7, 8)]
    ranked, clear = disputed_last(kept, 3, stored)
    assert [g.candidate_index for g in ranked] == [3, 8, 5, 1, 7] and clear == 3
    assert disputed_last(kept, 3, [G(candidate_index=1)])[0] is kept   # one engine's labels: unchanged
