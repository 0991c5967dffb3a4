"""Scenes: competition geometry, seeded collision-free placement, spawning in real pybullet."""

import itertools

import numpy as np
import pybullet as p
import pytest
import trimesh

from softhand_sim.poses import Pose
from softhand_sim.world import scenes


class BoxObject:
    """A plain box with the ObjectSpec interface the scenes use (id, mesh, rest_pose, spawn, mass)."""

    def __init__(self, oid, size, mass=0.2):
        self.id = oid
        self.size = tuple(size)
        self.mass = mass
        self.mesh = trimesh.creation.box(extents=size)

    def rest_pose(self):
        return Pose((0.0, 0.0, 0.5 * self.size[2]))

    def spawn(self, client, pose, friction=0.8):
        half = [0.5 * s for s in self.size]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
        body = p.createMultiBody(self.mass, col, -1, list(pose.position), list(pose.quaternion),
                                 physicsClientId=client)
        p.changeDynamics(body, -1, lateralFriction=friction, physicsClientId=client)
        return body


def _objects(n, seed=3, hi=(0.08, 0.12, 0.2)):
    rng = np.random.default_rng(seed)
    return [BoxObject(f'box{k}', rng.uniform([0.03, 0.03, 0.03], hi)) for k in range(n)]


def _bounds(fixtures, prefix):
    lo = np.min([f.pose.position - f.half_extents() for f in fixtures if f.name.startswith(prefix)], axis=0)
    hi = np.max([f.pose.position + f.half_extents() for f in fixtures if f.name.startswith(prefix)], axis=0)
    return lo, hi


def _world_vertices(obj, pose):
    return pose.transform_points(obj.mesh.vertices)


def test_shelf_geometry_matches_competition():
    sc = scenes.shelf_scene(_objects(5))
    names = {f.name: f for f in sc.fixtures}
    base, top, back = names['shelf_base'], names['shelf_top'], names['shelf_back']
    left, right, lip = names['shelf_side_left'], names['shelf_side_right'], names['shelf_lip']
    bottom_z = base.pose.position[2] + base.half_extents()[2]
    top_z = top.pose.position[2] - top.half_extents()[2]
    assert bottom_z == pytest.approx(0.5)
    assert top_z - bottom_z == pytest.approx(0.3)
    width = ((left.pose.position[1] - left.half_extents()[1])
             - (right.pose.position[1] + right.half_extents()[1]))
    assert width == pytest.approx(0.5)
    front_x = lip.pose.position[0] - lip.half_extents()[0]
    assert front_x == pytest.approx(0.8)
    assert (back.pose.position[0] - back.half_extents()[0]) - front_x == pytest.approx(0.3)
    assert lip.size[2] == pytest.approx(0.04)
    lo, hi = _bounds(sc.fixtures, 'box_')
    assert hi - lo == pytest.approx([0.5, 0.5, 0.3])
    # the start is 0.8 m in front of the shelf, at mid height
    assert sc.hand_start.position[0] == pytest.approx(0.0)
    assert sc.hand_start.rotation()[:, 2] == pytest.approx([1.0, 0.0, 0.0])


def test_shelf_placement_is_seeded_and_collision_free():
    objs = _objects(5)
    a = scenes.shelf_scene(objs, seed=7)
    b = scenes.shelf_scene(objs, seed=7)
    c = scenes.shelf_scene(objs, seed=8)
    assert [q.as_list() for q in a.object_poses] == [q.as_list() for q in b.object_poses]
    assert [q.as_list() for q in a.object_poses] != [q.as_list() for q in c.object_poses]
    inner_lo = np.array([0.8 + scenes.WALL, -0.25, 0.5])
    inner_hi = np.array([1.1, 0.25, 0.8])
    for sc in (a, c):
        verts = [_world_vertices(o, q) for o, q in zip(sc.objects, sc.object_poses)]
        for v in verts:
            assert np.all(v >= inner_lo - 1e-9) and np.all(v <= inner_hi + 1e-9)
            assert v[:, 2].min() == pytest.approx(0.5 + scenes.DROP_GAP)
            for fx in sc.fixtures:
                assert not np.any(fx.contains(v, margin=-1e-6)), fx.name
        # pairwise: the objects' xy rectangles do not overlap
        rects = [v[[0, 1, 3, 2], :2] for v in verts]  # trimesh box vertex order: a footprint loop
        for r1, r2 in itertools.combinations(rects, 2):
            assert not scenes.rectangles_overlap(_hull4(r1), _hull4(r2))


def test_shelf_wall_gaps_keep_side_and_back_room():
    """The demo objects keep their wall gaps (side walls: y; back wall: far x) in every seed that
    places with them, e.g. the drill stays out of the back 10 cm where its grasps have no room."""
    x1, hw = scenes.SHELF_FRONT_X + scenes.SHELF_INNER[0], 0.5 * scenes.SHELF_INNER[1]
    assert scenes.SHELF_WALL_GAPS['power_drill'][1] > 0
    for seed in range(6):
        sc = scenes.build_scene('shelf', seed=seed)
        for o, q in zip(sc.objects, sc.object_poses):
            side, back = scenes.SHELF_WALL_GAPS.get(o.id, (0.0, 0.0))
            v = _world_vertices(o, q)
            assert v[:, 0].max() <= x1 - back + 1e-6, (seed, o.id)
            assert np.abs(v[:, 1]).max() <= hw - side + 1e-6, (seed, o.id)
    with pytest.raises(scenes.SceneError, match='wall gap'):
        region = scenes.Region('r', (0, 1), (0, 1), 0, 1)
        scenes.place_footprints([scenes.Footprint.of(_objects(1)[0])], region, np.random.default_rng(0),
                                wall_gaps=[(0.1, 0.2, 0.3)])


def test_the_drill_shows_its_grasp_side_to_the_middle(monkeypatch):
    """The drill's grasp side (its -x, turned to world +y by its base yaw) faces the shelf's middle in
    either half, and turning it moves neither its footprint nor the other objects."""
    halves = set()
    for seed in range(6):
        sc = scenes.build_scene('shelf', seed=seed)
        drill = dict(zip(sc.object_ids(), sc.object_poses))['power_drill']
        y = drill.position[1]
        halves.add(bool(y > 0))
        assert (drill.rotation() @ (-1.0, 0.0, 0.0))[1] * np.sign(y) < -0.9, seed   # toward y = 0
    assert halves == {True, False}
    left = next(s for s in range(6) if scenes.build_scene('shelf', seed=s).object_poses[
        scenes.build_scene('shelf', seed=s).object_ids().index('power_drill')].position[1] > 0)
    turned = scenes.build_scene('shelf', seed=left)
    monkeypatch.setattr(scenes, 'SHELF_FACE_MIDDLE', ())
    plain = scenes.build_scene('shelf', seed=left)
    for o, a, b in zip(turned.objects, turned.object_poses, plain.object_poses):
        oid = o.id
        va, vb = _world_vertices(o, a), _world_vertices(o, b)
        for f in (np.min, np.max):
            assert np.allclose(f(va, axis=0), f(vb, axis=0), atol=5e-3), oid   # the same footprint
        cos = abs(float(np.dot(a.quaternion, b.quaternion)))        # cos of half the turn between them
        assert cos == pytest.approx(0.0 if oid == 'power_drill' else 1.0, abs=1e-6), oid


def _hull4(pts):
    centre = pts.mean(axis=0)
    order = np.argsort(np.arctan2(pts[:, 1] - centre[1], pts[:, 0] - centre[0]))
    return pts[order]


def test_rectangles_overlap():
    a = scenes._rect_corners(0.0, 0.0, 0.0, (0.1, 0.05))
    assert scenes.rectangles_overlap(a, scenes._rect_corners(0.15, 0.0, 0.0, (0.1, 0.05)))
    assert not scenes.rectangles_overlap(a, scenes._rect_corners(0.25, 0.0, 0.0, (0.1, 0.05)))
    # rotated 45 deg: the corner reaches 0.106 m along x, so two such squares 0.2 apart touch no more
    d = scenes._rect_corners(0.0, 0.0, np.pi / 4, (0.05, 0.05))
    assert not scenes.rectangles_overlap(d, scenes._rect_corners(0.16, 0.0, np.pi / 4, (0.05, 0.05)))
    assert scenes.rectangles_overlap(d, scenes._rect_corners(0.13, 0.0, np.pi / 4, (0.05, 0.05)))


def test_basket_has_ten_objects_and_four_targets():
    sc = scenes.basket_scene(_objects(10, seed=5, hi=(0.08, 0.15, 0.08)), seed=2)
    assert len(sc.objects) == 10 and len(sc.object_poses) == 10
    targets = [k for k in sc.regions if k.startswith('target_')]
    assert len(targets) == 4
    lo, hi = _bounds(sc.fixtures, 'basket_')
    for o, q in zip(sc.objects, sc.object_poses):
        v = _world_vertices(o, q)
        assert np.all(v[:, :2] >= lo[:2]) and np.all(v[:, :2] <= hi[:2])
        for fx in sc.fixtures:
            assert not np.any(fx.contains(v, margin=-1e-6)), fx.name


def test_bad_input_is_rejected_clearly():
    with pytest.raises(scenes.SceneError, match='unknown scene'):
        scenes.build_scene('kitchen', _objects(1))
    with pytest.raises(scenes.SceneError, match='seed'):
        scenes.build_scene('shelf', _objects(1), seed=-1)
    with pytest.raises(scenes.PlacementError, match='tall'):
        scenes.shelf_scene([BoxObject('pole', (0.05, 0.05, 0.4))])
    with pytest.raises(scenes.PlacementError, match='no collision-free placement'):
        scenes.shelf_scene([BoxObject(f'b{k}', (0.2, 0.2, 0.1)) for k in range(4)])
    with pytest.raises(scenes.SceneError, match='poses given'):
        scenes.table_scene(_objects(2), object_poses=[Pose()])


def test_table_with_given_poses():
    objs = _objects(2)
    poses = [Pose((0.5, 0.1, 0.5)), [0.6, -0.1, 0.5, 0, 0, 0, 1]]
    sc = scenes.table_scene(objs, object_poses=poses)
    assert sc.object_poses[1].as_list() == [0.6, -0.1, 0.5, 0.0, 0.0, 0.0, 1.0]


@pytest.mark.parametrize('name', ('table', 'shelf', 'basket'))
def test_spawned_scene_settles_in_pybullet(name):
    n = {'table': 3, 'shelf': 5, 'basket': 10}[name]
    sc = scenes.build_scene(name, _objects(n, hi=(0.08, 0.12, 0.08 if name == 'basket' else 0.2)), seed=1)
    client = p.connect(p.DIRECT)
    try:
        p.setGravity(0, 0, -9.81, physicsClientId=client)
        p.setTimeStep(0.001, physicsClientId=client)
        bodies = sc.spawn(client)
        assert len(bodies.fixture_bodies) == len(sc.fixtures)
        for _ in range(500):
            p.stepSimulation(physicsClientId=client)
        region = next(iter(sc.regions.values()))
        for body, start in zip(bodies.object_bodies, sc.object_poses):
            pos, _ = p.getBasePositionAndOrientation(body, physicsClientId=client)
            # nothing falls through or gets thrown out: still above its support and inside the region
            assert pos[2] > region.z
            assert region.contains_xy(np.array(pos[:2]), margin=-0.02)[0]
            assert np.linalg.norm(np.array(pos[:2]) - start.position[:2]) < 0.05
    finally:
        p.disconnect(client)


@pytest.mark.parametrize('name', ('table', 'shelf', 'basket'))
def test_default_library_scenes_place_for_several_seeds(name):
    """The scenes' default sets from softhand_sim.world.objects (the five competition objects on the shelf,
    ten in the basket) place collision-free for several seeds."""
    for seed in range(3):
        sc = scenes.build_scene(name, seed=seed)
        assert len(sc.objects) == {'table': 3, 'shelf': 5, 'basket': 10}[name]
        if name == 'shelf':
            assert set(sc.object_ids()) == {'large_clamp', 'soap_bar', 'power_drill', 'cracker_box', 'book'}
        for o, q in zip(sc.objects, sc.object_poses):
            v = q.transform_points(o.mesh.vertices)
            for fx in sc.fixtures:
                assert not np.any(fx.contains(v, margin=-1e-6)), (seed, o.id, fx.name)


def test_the_ball_scene_is_the_competitions_and_comes_to_rest():
    """Task 1 of 2016: 20 balls of 7-12 cm (1 kg x scale^3, friction 1.0) in the 0.45 x 0.45 x 0.25 m
    start box with a divider of half its height, a second box beside it; sizes and places by seed, the
    balls where they come to rest, inside the start box and apart from each other."""
    from softhand_sim.world import objects

    sc = scenes.build_scene('balls', seed=0)
    assert len(sc.objects) == scenes.BALLS == 20
    assert len({o.id for o in sc.objects}) == 20
    for o in sc.objects:
        d = int(o.library_id[5:])
        assert o.library_id in objects.BALL_IDS and 70 <= d <= 120
        assert o.mass == pytest.approx((d / 100) ** 3) and o.friction == 1.0
        assert max(o.extents) == pytest.approx(d / 1000, abs=2e-3)
    lo, hi = _bounds(sc.fixtures, 'start_')
    assert hi - lo == pytest.approx(scenes.BALLS_BOX_OUTER)
    div = next(f for f in sc.fixtures if f.name == 'start_divider')
    assert div.size[2] == pytest.approx(0.5 * scenes.BALLS_BOX_OUTER[2])
    assert 'box' in sc.regions and 'start' in sc.regions
    start = sc.regions['start']
    centres = np.array([q.position for q in sc.object_poses])
    radii = np.array([0.5 * max(o.extents) for o in sc.objects])
    assert np.all(start.contains_xy(centres[:, :2]))
    assert np.all(centres[:, 2] >= start.z + radii - 2e-3)
    gaps = [np.linalg.norm(centres[i] - centres[j]) - radii[i] - radii[j]
            for i, j in itertools.combinations(range(20), 2)]
    assert min(gaps) > -2e-3                                           # resting, not inside each other
    again = scenes.build_scene('balls', seed=0)
    assert [q.as_list() for q in again.object_poses] == [q.as_list() for q in sc.object_poses]
    other = scenes.build_scene('balls', seed=1)
    assert [o.id for o in other.objects] != [o.id for o in sc.objects]
