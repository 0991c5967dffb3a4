"""Candidates: frame rules, 5 mm offset, determinism, and an independent pybullet collision check."""

import numpy as np
import pybullet as p
import pytest

from softhand_planner import collision, grasp_poses, mvbb
from softhand_sim import objects as o
from softhand_sim.hand_model import load_hand_model
from softhand_sim.poses import Pose


@pytest.fixture(scope='module')
def hand():
    return load_hand_model('softhand')


def _cands(name, hand, seed=0, **kw):
    obj = o.get_object(name)
    pts = obj.surface_points(3000, seed=seed)
    boxes = mvbb.decompose(pts)
    return obj, boxes, grasp_poses.candidates(obj, hand, seed=seed, boxes=boxes, points=pts, **kw)


def test_candidate_frames_follow_the_rules(hand):
    obj, boxes, cands = _cands('hammer', hand)
    assert 0 < len(cands) <= 80
    for c in cands:
        r = c.pose.rotation()
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-9)
        box = boxes[c.box_index]
        a = box.axes[:, box.longest]
        assert abs(r[:, 0] @ a) == pytest.approx(1.0, abs=1e-9)          # x along the longest side
        # undo the variation: H is 5 mm outside the face, measured from the box centre
        d = (box.center - c.pose.position)
        d -= (d @ a) * a
        z = r[:, 2]
        k = int(np.argmax(np.abs(box.axes.T @ z)))
        assert abs(d @ z) == pytest.approx(box.extents[k] / 2 + 0.005, abs=1e-9)
        assert np.linalg.norm(d - (d @ z) * z) < 1e-9                        # z points at the centre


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
