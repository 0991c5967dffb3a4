import numpy as np
import pybullet as pb
import pytest

from softhand_sim.hand import hand_urdf_path, softhand, write_urdf
from softhand_sim.hand.model import HandModelError, load_hand_model
from softhand_sim.poses import Pose


@pytest.fixture(scope='module')
def hand():
    return load_hand_model('softhand')


def test_free_closure_clamps_and_matches_partners(hand, tmp_path):
    q = hand.free_closure(1.0)
    assert set(q) == set(hand.underactuated) | set(hand.matched)
    assert q['soft_hand_thumb_abd_joint'] == pytest.approx(1.5708)          # saturates at its limit
    assert q['soft_hand_index_inner_joint'] == pytest.approx(0.6628, abs=1e-3)  # team values: 0.663
    for mm, u in hand.matched_to.items():
        assert q[mm] == q[u]
    assert hand.free_closure(7.0) == hand.free_closure(1.0)                 # documented clamp
    assert all(v == pytest.approx(0.0) for v in hand.free_closure(-1.0).values())
    with pytest.raises(HandModelError, match='finite'):
        hand.free_closure(float('nan'))
    text = softhand.generate(softhand.SoftHandParams.original_2016())
    old = load_hand_model(write_urdf(text, 'h2016', tmp_path))
    assert old.free_closure(1.0)['soft_hand_ring_outer_joint'] == pytest.approx(0.439, abs=5e-4)


def test_grasp_frame_on_palm_inner_surface(hand):
    t = hand.T_base_grasp
    r = t[:3, :3]
    assert np.allclose(r.T @ r, np.eye(3)) and np.linalg.det(r) == pytest.approx(1.0)
    assert np.cross(r[:, 2], r[:, 0]) == pytest.approx(r[:, 1])            # y = z x x
    palm = next(s for s in hand.collision_geometry() if s.link == 'palm_link')
    half = np.asarray(palm.size) / 2
    local = np.linalg.inv(palm.T_base_shape) @ np.append(t[:3, 3], 1.0)
    normal = palm.T_base_shape[:3, :3].T @ r[:, 2]
    axis = int(np.argmax(np.abs(normal)))
    assert abs(normal[axis]) == pytest.approx(1.0)
    assert local[axis] * np.sign(normal[axis]) == pytest.approx(half[axis])   # on the outward face
    assert np.abs(np.delete(local[:3], axis)).max() < 1e-9                   # at its centre
    # the fingers lie along +y_H and close toward +z_H
    tip_open = next(s for s in hand.collision_geometry() if s.link == 'middle_distal').T_base_shape[:3, 3]
    tip_closed = next(s for s in hand.collision_geometry(hand.free_closure(0.6))
                      if s.link == 'middle_distal').T_base_shape[:3, 3]
    h_open = np.linalg.inv(t) @ np.append(tip_open, 1)
    h_closed = np.linalg.inv(t) @ np.append(tip_closed, 1)
    assert h_open[1] > 0.1 and h_closed[2] > h_open[2] + 0.03


@pytest.mark.parametrize('name', ['softhand', 'threefinger'])
def test_numpy_kinematics_match_pybullet(name):
    m = load_hand_model(name)
    rng = np.random.default_rng(1)
    q = {n: float(rng.uniform(*m.limits[n])) for n in m.movable_joints}
    fk = m.forward_kinematics(q)
    cid = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(m.urdf_path), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE,
                           physicsClientId=cid)
        link_of = {}
        for i in range(pb.getNumJoints(body, physicsClientId=cid)):
            info = pb.getJointInfo(body, i, physicsClientId=cid)
            pb.resetJointState(body, i, q[info[1].decode()], physicsClientId=cid)
            link_of[info[12].decode()] = i
        pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=cid)
        com = m.links[m.base_link].com
        base = Pose(pos, orn).matrix() @ Pose(-com).matrix()
        for link, i in link_of.items():
            st = pb.getLinkState(body, i, computeForwardKinematics=1, physicsClientId=cid)
            t = np.linalg.inv(base) @ Pose(st[4], st[5]).matrix()
            assert np.abs(t - fk[link]).max() < 1e-6, link
    finally:
        pb.disconnect(cid)


def test_collision_geometry_kinds_and_frames(hand):
    shapes = hand.collision_geometry()
    assert len(shapes) == 20 and {s.kind for s in shapes} == {'box'}
    assert all(s.T_base_shape.shape == (4, 4) and len(s.size) == 3 for s in shapes)
    with pytest.raises(HandModelError, match='unknown joint'):
        hand.collision_geometry({'no_such_joint': 0.1})


def test_bad_urdfs_raise_clear_errors(tmp_path):
    p = tmp_path / 'plain.urdf'
    p.write_text('<robot name="r"><link name="a"/></robot>')
    with pytest.raises(HandModelError, match='AdaptiveSynergy'):
        load_hand_model(p)
    p.write_text('<robot')
    with pytest.raises(HandModelError, match='not valid XML'):
        load_hand_model(p)
    with pytest.raises(HandModelError, match='cannot read'):
        load_hand_model(tmp_path / 'missing.urdf')
    text = hand_urdf_path('threefinger').read_text().replace('finger_a_distal_joint" class', 'nope" class')
    p.write_text(text)
    with pytest.raises(HandModelError, match='unknown joint'):
        load_hand_model(p)


def test_extent_points_bound_the_open_and_the_closed_hand(hand):
    """In H: the open fingers and thumb reach 11-14 cm across the palm plane; closing curls them toward
    +z_H (in front of the palm), so the closed hand alone reaches less far in the plane and farther
    along z_H; both together bound both."""
    both = hand.extent_points()
    open_, closed = hand.extent_points((0.0,)), hand.extent_points((1.0,))
    assert both.shape == (len(open_) + len(closed), 3) and np.all(np.isfinite(both))
    assert 0.1 < open_[:, 0].max() < 0.2 and 0.1 < open_[:, 1].max() < 0.2
    assert closed[:, 0].max() < open_[:, 0].max() - 0.03
    assert closed[:, 2].max() > open_[:, 2].max() + 0.02
    assert np.all(both.max(axis=0) == np.maximum(open_.max(axis=0), closed.max(axis=0)))
