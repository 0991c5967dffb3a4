"""collision.py: the hand's fcl shapes against object meshes and fixture boxes, checked against
pybullet's own narrow phase (an independent engine) on seeded random poses, primitive size
conventions, and bad input."""

import numpy as np
import pybullet as p
import pytest

from softhand_planner.candidates import collision
from softhand_sim.hand.model import CollisionShape, load_hand_model
from softhand_sim.poses import Pose
from softhand_sim.world import objects as o

YAW_30 = Pose((0, 0, 0), (0, 0, 0.2588190, 0.9659258)).rotation()
TOUCH = 1e-3    # m: poses closer than this to touching are left out of the agreement (tessellation)


@pytest.fixture(scope='module')
def hand():
    return load_hand_model('softhand')


@pytest.fixture()
def client():
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(cid)


def _hom(position, rotation=None) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = position
    if rotation is not None:
        t[:3, :3] = rotation
    return t


def _random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    return Pose((0, 0, 0), q / np.linalg.norm(q)).rotation()


class PybulletHand:
    """The hand's boxes as static pybullet bodies, moved together (no fcl involved)."""

    def __init__(self, cid, shapes):
        self.cid, self.shapes = cid, shapes
        self.bodies = []
        for s in shapes:
            assert s.kind == 'box'
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[x / 2 for x in s.size], physicsClientId=cid)
            self.bodies.append(p.createMultiBody(0, col, -1, [0, 0, 5], physicsClientId=cid))

    def place(self, T_world_base):
        for s, b in zip(self.shapes, self.bodies):
            pose = Pose.from_matrix(T_world_base @ s.T_base_shape)
            p.resetBasePositionAndOrientation(b, pose.position.tolist(), pose.quaternion.tolist(),
                                              physicsClientId=self.cid)

    def distance(self, other_body, reach=0.02) -> float:
        """Signed distance from the hand to a body (negative: penetration), reach if farther."""
        d = [pt[8] for b in self.bodies
             for pt in p.getClosestPoints(b, other_body, reach, physicsClientId=self.cid)]
        return min(d, default=reach)


def _agreement(collider, target, pb_hand, body, poses):
    hits = misses = 0
    for T in poses:
        pb_hand.place(T)
        d = pb_hand.distance(body)
        if abs(d) < TOUCH:
            continue
        fcl_says = collider.collides(T, target)
        assert fcl_says == (d < 0), f'fcl says {fcl_says}, pybullet distance {d * 1e3:.2f} mm at\n{T}'
        hits += fcl_says
        misses += not fcl_says
    return hits, misses


@pytest.mark.parametrize('name', ['soap_bar', 'tomato_soup_can', 'hammer'])
def test_hand_vs_mesh_agrees_with_pybullet(hand, client, name):
    obj = o.get_object(name)
    body = obj.spawn(client, Pose(), visual=False)
    collider = collision.HandCollider.from_model(hand)
    target = collision.Target.from_mesh(obj.mesh)
    pb_hand = PybulletHand(client, hand.collision_geometry())
    rng = np.random.default_rng(7)
    inv = np.linalg.inv(hand.T_base_grasp)
    lo, hi = obj.mesh.bounds
    poses = [_hom(rng.uniform(lo - 0.1, hi + 0.1), _random_rotation(rng)) @ inv for _ in range(150)]
    hits, misses = _agreement(collider, target, pb_hand, body, poses)
    assert hits >= 10 and misses >= 10, (hits, misses)     # both outcomes were really exercised


def test_known_poses_on_a_mesh(hand):
    obj = o.get_object('cracker_box')          # 158 x 60 x 210 mm, object frame at its centre
    collider = collision.HandCollider.from_model(hand)
    target = collision.Target.from_mesh(obj.mesh)
    inv = np.linalg.inv(hand.T_base_grasp)
    # H on the object's centre: the palm cuts through the box's faces
    assert collider.collides(inv, target)
    assert 'palm_link' in collider.colliding_links(inv, target)
    # facing the large -y face, approaching along +y: the open thumb stands 14.7 mm proud of the
    # palm, so H 20 mm out is free, 10 mm out only the thumb touches, 5 mm in the palm does too
    rot = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])        # x = x, y = -z, z = +y
    assert np.allclose(rot[:, 2], [0, 1, 0])
    face = -0.030

    def at(gap):
        return _hom((0, face - gap, 0), rot) @ inv

    assert not collider.collides(at(0.020), target)
    assert collider.colliding_links(at(0.020), target) == []
    assert collider.collides(at(0.010), target)
    assert {link.split('_')[0] for link in collider.colliding_links(at(0.010), target)} == {'thumb'}
    assert 'palm_link' in collider.colliding_links(at(-0.005), target)
    # far away: nothing
    assert not collider.collides(_hom((1.0, 1.0, 1.0)) @ inv, target)


def test_mesh_is_a_surface(hand):
    # documented: a shape wholly inside a mesh does not touch its surface
    obj = o.get_object('cracker_box')
    target = collision.Target.from_mesh(obj.mesh)
    ball = collision.HandCollider([CollisionShape('ball', 'sphere', (0.01,), np.eye(4))])
    assert not ball.collides(np.eye(4), target)
    assert ball.collides(_hom((0, 0.030, 0)), target)             # straddling the +y face
    assert not ball.collides(_hom((0, 0.045, 0)), target)


def test_hand_vs_environment_boxes_agrees_with_pybullet(hand, client):
    # a shelf: a board, a back wall and a side wall, in the world frame
    fixtures = [((0.80, 0.40, 0.02), _hom((0, 0, 0.30))),
                ((0.80, 0.02, 0.60), _hom((0, 0.21, 0.30))),
                ((0.02, 0.40, 0.60), _hom((0.41, 0, 0.30), YAW_30))]
    target = collision.Target.from_boxes(fixtures)
    bodies = []
    for size, T in fixtures:
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[s / 2 for s in size], physicsClientId=client)
        pose = Pose.from_matrix(T)
        bodies.append(p.createMultiBody(0, col, -1, pose.position.tolist(), pose.quaternion.tolist(),
                                        physicsClientId=client))
    for q in (None, hand.free_closure(1.0)):             # open and closed hand
        shapes = hand.collision_geometry(q)
        collider = collision.HandCollider(shapes)
        pb_hand = PybulletHand(client, shapes)
        rng = np.random.default_rng(11)
        hits = misses = 0
        for _ in range(120):
            T = _hom(rng.uniform((-0.5, -0.25, 0.0), (0.5, 0.25, 0.6)), _random_rotation(rng))
            pb_hand.place(T)
            d = min(pb_hand.distance(b) for b in bodies)
            if abs(d) < TOUCH:
                continue
            assert collider.collides(T, target) == (d < 0), d
            hits += d < 0
            misses += d > 0
        assert hits >= 10 and misses >= 10, (hits, misses)
        for b in pb_hand.bodies:
            p.removeBody(b, physicsClientId=client)
    # a known pair: hand 0.2 m above the board is free, resting its palm on it is not
    collider = collision.HandCollider.from_model(hand)
    assert not collider.collides(_hom((0, -0.05, 0.55)), collision.Target.from_boxes(fixtures[:1]))
    assert collider.collides(_hom((0, -0.05, 0.25)), collision.Target.from_boxes(fixtures[:1]))


def test_closed_hand_is_checked_with_its_own_geometry(hand):
    q = hand.free_closure(1.0)
    open_ = collision.HandCollider.from_model(hand)
    closed = collision.HandCollider.from_model(hand, q)
    # a 5 mm cube where the closed index fingertip is: the closed hand touches it, the open one not
    tip = next(s for s in hand.collision_geometry(q) if s.link == 'index_distal')
    cube = collision.Target.from_boxes([((0.005, 0.005, 0.005), tip.T_base_shape)])
    assert 'index_distal' in closed.colliding_links(np.eye(4), cube)
    assert not open_.collides(np.eye(4), cube)


@pytest.mark.parametrize('kind, size, clear', [
    ('sphere', (0.05,), 0.05),
    ('capsule', (0.02, 0.10), 0.05 + 0.02),      # half the cylindrical length, then the cap
    ('cylinder', (0.02, 0.10), 0.05),
    ('box', (0.04, 0.06, 0.10), 0.05),
])
def test_primitive_size_conventions(kind, size, clear):
    floor = collision.Target.from_boxes([((1.0, 1.0, 0.02), np.eye(4))])      # top face at z = 0.01
    shape = collision.HandCollider([CollisionShape('s', kind, size, np.eye(4))])
    assert not shape.collides(_hom((0, 0, 0.01 + clear + 0.002)), floor)
    assert shape.collides(_hom((0, 0, 0.01 + clear - 0.002)), floor)


@pytest.mark.parametrize('make, msg', [
    (lambda: collision.primitive_geometry('cone', (0.1, 0.2)), 'unknown shape kind'),
    (lambda: collision.primitive_geometry(['box'], (0.1, 0.2, 0.3)), 'unknown shape kind'),
    (lambda: collision.primitive_geometry('box', (0.1, 0.2)), '3 finite positive'),
    (lambda: collision.primitive_geometry('sphere', (-0.1,)), 'finite positive'),
    (lambda: collision.primitive_geometry('capsule', (0.1, float('nan'))), 'finite positive'),
    (lambda: collision.primitive_geometry('box', ('a', 'b', 'c')), 'numbers'),
    (lambda: collision.mesh_geometry(np.zeros((3, 3)), np.zeros((0, 3))), 'faces'),
    (lambda: collision.mesh_geometry(np.full((3, 3), np.nan), [[0, 1, 2]]), 'not finite'),
    (lambda: collision.mesh_geometry(np.eye(3), [[0, 1, 3]]), 'index vertices'),
    (lambda: collision.mesh_geometry('mesh', [[0, 1, 2]]), 'numeric'),
    (lambda: collision.HandCollider([]), 'at least one'),
    (lambda: collision.Target().add_primitive('box', (1, 1, 1), np.eye(3)), '4x4'),
    (lambda: collision.Target.from_boxes([((1, 1, 1), np.full((4, 4), np.inf))]), '4x4'),
])
def test_bad_input_is_a_clear_error(make, msg):
    with pytest.raises(collision.CollisionError, match=msg):
        make()


def test_bad_hand_pose_is_a_clear_error(hand):
    collider = collision.HandCollider.from_model(hand)
    target = collision.Target.from_boxes([((1.0, 1.0, 0.02), np.eye(4))])
    for bad in (np.full((4, 4), np.nan), np.eye(3), np.zeros(16)):
        with pytest.raises(collision.CollisionError):
            collider.collides(bad, target)
        with pytest.raises(collision.CollisionError):
            collider.colliding_links(bad, target)
