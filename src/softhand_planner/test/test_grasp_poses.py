"""Candidates: frame rules, 5 mm offset, determinism, and an independent pybullet collision check."""

import math

import numpy as np
import pybullet as p
import pytest

from softhand_planner.candidates import collision, grasp_poses, mvbb
from softhand_sim.hand.model import load_hand_model
from softhand_sim.poses import Pose
from softhand_sim.world import objects as o


@pytest.fixture(scope='module')
def hand():
    return load_hand_model('softhand')


def _cands(name, hand, seed=0, **kw):
    obj = o.get_object(name)
    pts = obj.surface_points(3000, seed=seed)
    boxes = mvbb.decompose(pts)
    return obj, boxes, grasp_poses.candidates(obj, hand, seed=seed, boxes=boxes, points=pts, **kw)


def _unrolled(c, obj):
    """The candidate's frame with the added roll, finger shift and lift undone (the paper's frame +
    variation; the variation rotates about the box axis, so undo the lift first)."""
    up = obj.rest_pose().rotation().T @ np.array([0.0, 0.0, 1.0])
    t = grasp_poses._rot_z(c.pose.matrix(), -c.roll)
    t[:3, 3] = c.pose.position - c.lift * up + c.finger_shift * c.pose.rotation()[:, 1]
    return t


def test_candidate_frames_follow_the_rules(hand):
    obj, boxes, cands = _cands('hammer', hand)
    assert 0 < len(cands) <= 80
    pts = obj.surface_points(3000, seed=0)
    down = obj.rest_pose().rotation().T @ np.array([0.0, 0.0, -1.0])
    kinds = set()
    for c in cands:
        r = c.pose.rotation()
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-9)
        box = grasp_poses.round_box_upright(boxes[c.box_index], pts, down)   # the box it planned on
        a = box.axes[:, box.longest]
        if c.lift and (c.x_t or c.alpha_t):
            continue                  # lifted then varied: the lift turned with alpha_t
        t = _unrolled(c, obj)
        assert abs(t[:3, 0] @ a) == pytest.approx(1.0, abs=1e-9)          # x along the longest side
        # undo the variation: H is 5 mm (or the backed-off standoff) outside the face, from the box centre
        d = (box.center - t[:3, 3])
        d -= (d @ a) * a
        z = t[:3, 2]
        k = int(np.argmax(np.abs(box.axes.T @ z)))
        assert abs(d @ z) == pytest.approx(box.extents[k] / 2 + c.standoff, abs=1e-9)
        assert 0.005 - 1e-12 <= c.standoff <= 0.005 + grasp_poses.MAX_STANDOFF + 1e-12
        assert np.linalg.norm(d - (d @ z) * z) < 1e-9                        # z points at the centre
        kinds.add((round(c.roll, 3), c.finger_shift))
    assert len(kinds) >= 3          # the added rolls and finger shifts are there


def test_paper_nominal_pose_comes_first_and_the_additions_can_be_switched_off(hand):
    _, boxes, cands = _cands('tomato_soup_can', hand, rolls=False, finger_shifts=(0.0,), samples_per_box=5)
    assert all(c.roll == 0.0 and c.finger_shift == 0.0 for c in cands)
    _, _, full = _cands('tomato_soup_can', hand, samples_per_box=5)
    assert full[0].score == max(c.score for c in full)


@pytest.mark.parametrize('name', ['cracker_box', 'tomato_soup_can', 'sugar_box', 'wood_block', 'mug'])
def test_upright_objects_get_side_grasps_at_mid_height(hand, name):
    """The thumb stands 15 mm proud of the palm: a side grasp backs off instead of sliding off the box's
    end into the ground (the fault that left tall objects without a single simulated candidate)."""
    obj, _, cands = _cands(name, hand, samples_per_box=20)
    rest = obj.rest_pose().matrix()
    ground = grasp_poses.SupportCheck(hand, obj.rest_pose())
    height = obj.extents[2] if obj.rest_pose().rotation()[2, 2] > 0.99 else None
    side = 0
    for c in cands:
        t = rest @ c.pose.matrix()
        assert ground.ok(c.pose.matrix())                                  # never into the support
        if abs(t[2, 2]) < 0.1:                                             # approach horizontal
            side += 1
            if c.x_t == 0.0 and height is not None:
                # at the box centre's height or lifted clear; with the fingers rolled up, the finger
                # shift lowers H (the box centre toward the fingers)
                assert t[2, 3] >= rest[2, 3] - 0.01 - c.finger_shift * max(0.0, t[2, 1])
    assert side >= 1


@pytest.mark.parametrize('name', ['book', 'soap_bar', 'gelatin_box'])
def test_no_candidate_of_a_flat_object_comes_from_below(hand, name):
    obj, _, cands = _cands(name, hand, samples_per_box=20)
    rest = obj.rest_pose().matrix()
    assert cands
    for c in cands:
        t = rest @ c.pose.matrix()
        assert t[2, 2] < 0.5                       # approach never upward, out of the support
        assert grasp_poses.SupportCheck(hand, obj.rest_pose()).lowest(c.pose.matrix()) >= -0.002


def test_same_seed_same_candidates(hand):
    _, _, a = _cands('soap_bar', hand, seed=4, samples_per_box=10)
    _, _, b = _cands('soap_bar', hand, seed=4, samples_per_box=10)
    _, _, c = _cands('soap_bar', hand, seed=5, samples_per_box=10)
    assert [x.pose.as_list() for x in a] == [x.pose.as_list() for x in b]
    assert [x.pose.as_list() for x in a] != [x.pose.as_list() for x in c]


def _pybullet_hand(cid, hand, T_obj_base):
    """The hand's shapes as static pybullet bodies (an independent collision engine)."""
    bodies = []
    for s in hand.collision_geometry():
        assert s.kind == 'box'
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[x / 2 for x in s.size], physicsClientId=cid)
        pose = Pose.from_matrix(T_obj_base @ s.T_base_shape)
        bodies.append(p.createMultiBody(0, col, -1, pose.position.tolist(), pose.quaternion.tolist(),
                                        physicsClientId=cid))
    return bodies


@pytest.mark.parametrize('name', ['cracker_box', 'hammer', 'tomato_soup_can'])
def test_candidates_are_collision_free_by_pybullet(hand, name):
    obj, _, cands = _cands(name, hand, samples_per_box=8)
    cid = p.connect(p.DIRECT)
    try:
        body = obj.spawn(cid, Pose(), visual=False)
        inv = np.linalg.inv(hand.T_base_grasp)
        for c in cands[:12]:
            hb = _pybullet_hand(cid, hand, c.pose.matrix() @ inv)
            d = min((pt[8] for b in hb for pt in p.getClosestPoints(body, b, 0.01, physicsClientId=cid)),
                    default=1.0)
            assert d > -5e-4, f'candidate {c} penetrates {name} by {-d * 1e3:.2f} mm'
            for b in hb:
                p.removeBody(b, physicsClientId=cid)
        # a pose known to collide: H at the object's centre
        bad = np.linalg.inv(hand.T_base_grasp)
        hb = _pybullet_hand(cid, hand, bad)
        assert any(pt[8] < 0 for b in hb for pt in p.getClosestPoints(body, b, 0.0, physicsClientId=cid))
        checker = grasp_poses.PoseChecker(hand, obj.mesh)
        assert not checker.free(np.eye(4))
    finally:
        p.disconnect(cid)


def test_collider_links_and_environment_boxes(hand):
    col = collision.HandCollider.from_model(hand)
    floor = collision.Target.from_boxes([((1.0, 1.0, 0.02), np.eye(4))])
    assert col.collides(np.eye(4), floor)
    up = np.eye(4)
    up[2, 3] = 0.5
    assert not col.collides(up, floor)
    assert 'palm_link' in col.colliding_links(np.eye(4), floor)
    with pytest.raises(collision.CollisionError):
        col.collides(np.full((4, 4), np.nan), floor)


def test_bad_inputs(hand):
    obj = o.get_object('soap_bar')
    with pytest.raises(grasp_poses.GraspPoseError):
        grasp_poses.candidates(obj, hand, n_boxes=0)
    with pytest.raises(grasp_poses.GraspPoseError):
        grasp_poses.candidates(obj, hand, approach=(0, 0, 0))


def test_a_round_section_is_turned_so_a_face_looks_up(hand):
    """The lying marker's MVBB has an arbitrary angle about its axis; at 45 deg every face tilted the
    palm into the support and the marker had no candidate. A square prism keeps its true faces."""
    obj, boxes, cands = _cands('large_marker', hand, samples_per_box=10)
    assert cands
    pts = obj.surface_points(3000, seed=0)
    down = obj.rest_pose().rotation().T @ np.array([0.0, 0.0, -1.0])
    b = grasp_poses.round_box_upright(boxes[0], pts, down)
    short = [k for k in range(3) if k != b.longest]
    assert max(abs(b.axes[:, k] @ down) for k in short) == pytest.approx(1.0, abs=1e-6)
    assert np.linalg.det(b.axes) == pytest.approx(1.0, abs=1e-9)
    idx = boxes[0].indices
    local = (pts[idx] - b.center) @ b.axes
    assert np.all(np.abs(local) <= b.extents / 2 + 1e-9)                 # still bounds its points
    wood = o.get_object('wood_block')
    wpts = wood.surface_points(3000, seed=0)
    wb = mvbb.decompose(wpts)[0]
    assert grasp_poses.round_box_upright(wb, wpts, down) is wb


def test_a_ball_is_grasped_palm_down_and_holds(hand):
    """A sphere's MVBB is a cube at an arbitrary angle (the competition ball's faces tilted the palm
    34 deg off the vertical, and none of its grasps held): the round box is turned so that a face
    looks up, the first candidates from above put the palm straight down, and the one with the ball
    under the finger roots lifts the 1 kg ball in a real trial. A cube keeps its true faces."""
    import dataclasses

    from softhand_sim.emulator.grasp_trial import grasp_trial

    obj = o.get_object('competition_ball')
    pts = obj.surface_points(3000, seed=0)
    down = obj.rest_pose().rotation().T @ np.array([0.0, 0.0, -1.0])
    box = mvbb.decompose(pts)[0]
    level = grasp_poses.round_box_level(box, pts, down)
    assert abs(level.axes[:, 2] @ down) == pytest.approx(1.0, abs=1e-9)
    assert level.longest != 2                                    # x_H lies across the approach
    assert np.linalg.det(level.axes) == pytest.approx(1.0, abs=1e-9)
    local = (pts[box.indices] - level.center) @ level.axes
    assert np.all(np.abs(local) <= level.extents / 2 + 1e-6)
    cands = grasp_poses.candidates(obj, hand, seed=0)
    world_z = [float((obj.rest_pose().rotation() @ c.pose.rotation())[2, 2]) for c in cands[:12]]
    assert min(world_z) < -0.999                                  # z_H (into the palm) points down
    wrap = next(c for c in cands if c.finger_shift == pytest.approx(0.04) and c.face == 0)
    assert grasp_trial(hand, dataclasses.replace(obj, friction=1.0), wrap.pose).success
    cpts = o.get_object('rubiks_cube').surface_points(3000, seed=0) @ _rot_x(0.4).T   # on an edge
    tilted = mvbb.decompose(cpts)[0]
    assert grasp_poses.round_box_level(tilted, cpts, down) is tilted   # the refit would grow: kept


def _rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def test_a_tall_box_from_above_gets_the_pinch_and_it_holds(hand):
    """The cracker box (158 x 60 x 210 mm) from above: the approach runs along its longest side, where
    the paper's x_H cannot lie across it. The pinch face puts z_H down onto the top, x_H along the
    158 mm side and the fingers across the 60 mm one; it leads the candidates a default build tries
    (with the up-roll, fingers over the top from a side), and with the box's thin side under the
    finger roots it holds in a real trial."""
    from softhand_planner.database.candidate_set import planner_candidates
    from softhand_sim.emulator.grasp_trial import grasp_trial

    obj = o.get_object('cracker_box')
    rest = obj.rest_pose().matrix()
    cands = grasp_poses.candidates(obj, hand, samples_per_box=80, seed=0)
    pinch = [c for c in cands if c.face == grasp_poses.FACE_PINCH]
    assert pinch
    for c in pinch:
        t = rest @ c.pose.matrix()
        assert t[2, 2] <= -math.cos(grasp_poses.ALPHA_MAX) + 1e-9       # palm down, up to the variation
        if c.roll == 0.0 and c.alpha_t == 0.0:
            assert abs(c.pose.rotation()[:, 0] @ [1.0, 0.0, 0.0]) > 0.99    # x_H along the 158 mm side
    six = [rest @ p.matrix() for p, _, _ in planner_candidates(obj, hand, 6, 0)]
    assert six[0][2, 2] < -0.9
    # the rest from above too, but for the up-roll: palm on a side, fingers up over the top
    assert all(t[2, 2] < -0.9 or t[2, 1] > 0.5 for t in six)
    assert sum(t[2, 2] < -0.9 for t in six) >= 4
    shifted = [c for c in pinch if c.finger_shift == 0.065 and c.roll in (0.0, math.pi) and c.x_t == 0.0]
    assert any(grasp_trial(hand, obj, c.pose).success for c in shifted)


def test_a_rod_gets_its_quarter_rolls_first_and_a_wide_pinch_its_edge_shift(hand):
    """The marker lying down (one box, 18 mm across) is a rod: the first candidates a small budget
    tries lay the fingers along it, and the first of them lifts it in a real trial. The upright wood
    block's top is 85 mm across: its pinch gets the shift that puts the near edge THUMB_CLEAR past H,
    within the first six, and that pose holds. The cracker box's 60 and 158 mm spans get neither."""
    from softhand_planner.database.candidate_set import planner_candidates
    from softhand_sim.emulator.grasp_trial import grasp_trial

    marker, _, cands = _cands('large_marker', hand)
    assert [abs(c.roll) for c in cands[:6]] == pytest.approx([math.pi / 2] * 6)
    assert grasp_trial(hand, marker, cands[0].pose).success
    _, _, clamp = _cands('large_clamp', hand)               # several boxes: not a rod, however thin
    assert clamp[0].roll == 0.0
    block = o.get_object('wood_block')
    edge = 0.085 / 2 + grasp_poses.THUMB_CLEAR
    six = planner_candidates(block, hand, 6, 0)
    cands = grasp_poses.candidates(block, hand, seed=0, samples_per_box=40)
    by_pose = {tuple(c.pose.position): c for c in cands}
    wide = [by_pose[tuple(p.position)] for p, _, _ in six
            if by_pose[tuple(p.position)].finger_shift == pytest.approx(edge, abs=1e-3)]
    assert wide and all(c.face == grasp_poses.FACE_PINCH for c in wide)
    assert grasp_trial(hand, block, wide[0].pose).success
    _, _, box = _cands('cracker_box', hand)
    assert {round(c.finger_shift, 3) for c in box} <= {0.0, 0.04, 0.065}
