"""The object library: ids, sizes, masses, clouds, rest poses, spawning, user meshes and bad files."""

import numpy as np
import pybullet as p
import pytest
import trimesh

from softhand_sim.world import objects as o


def test_library_has_the_required_objects():
    ids = o.list_objects()
    procedural = [i for i in ids if o.get_object(i).source == 'procedural']
    assert len(procedural) >= 15
    for need in ('large_clamp', 'soap_bar', 'power_drill', 'cracker_box', 'book', 'mug', 'hammer',
                 'pb_mug', 'pb_duck', 'pb_teddy', 'pb_bunny', 'random_000'):
        assert need in ids
    np.testing.assert_allclose(sorted(o.get_object('cracker_box').extents), [0.06, 0.158, 0.21], atol=1e-6)
    assert o.get_object('random_999').mass > 0      # unlisted random_urdfs resolve too


def test_clouds_are_seeded_and_on_the_surface():
    obj = o.get_object('mug')
    a, b = obj.surface_points(500, seed=1), obj.surface_points(500, seed=1)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, obj.surface_points(500, seed=2))
    # on the outer surface: inside no part (not on hidden interfaces), within the bounds
    for part in obj.parts:
        assert not part.contains(a, margin=1e-3).any()
    assert np.all(a >= obj.mesh.bounds[0] - 1e-9) and np.all(a <= obj.mesh.bounds[1] + 1e-9)


def test_spawn_rests_and_reuses_cached_files():
    cid = p.connect(p.DIRECT)
    try:
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        p.createMultiBody(0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid), physicsClientId=cid)
        for name in ('power_drill', 'pb_duck'):
            obj = o.get_object(name)
            rest = obj.rest_pose()
            body = obj.spawn(cid, rest)
            assert p.getDynamicsInfo(body, -1, physicsClientId=cid)[0] == pytest.approx(obj.mass)
            for _ in range(500):
                p.stepSimulation(physicsClientId=cid)
            pos, _ = p.getBasePositionAndOrientation(body, physicsClientId=cid)
            assert np.linalg.norm(np.array(pos) - rest.position) < 0.01
            p.removeBody(body, physicsClientId=cid)
        path = o.get_object('pb_duck').collision_file()
        mtime = path.stat().st_mtime_ns
        o.get_object('pb_duck').spawn(cid, rest)
        assert path.stat().st_mtime_ns == mtime
    finally:
        p.disconnect(cid)


def test_user_mesh_and_bad_files(tmp_path):
    box = trimesh.creation.box((0.1, 0.05, 0.02))
    for ext in ('obj', 'stl', 'ply'):
        f = tmp_path / f'b.{ext}'
        box.export(f)
        spec = o.load_object(f)
        np.testing.assert_allclose(sorted(spec.extents), [0.02, 0.05, 0.1], atol=1e-6)
        assert spec.mass == pytest.approx(500 * 1e-4)
    broken = tmp_path / 'broken.obj'
    broken.write_text('v 0 0 nan\nthis is not an obj\n')
    with pytest.raises(o.ObjectError):
        o.load_object(broken)
    with pytest.raises(o.ObjectError):
        o.load_object(tmp_path / 'missing.stl')
    with pytest.raises(o.ObjectError, match='unknown object id'):
        o.get_object('no_such_thing')


def test_a_mesh_with_a_hole_loads_and_garbage_is_a_parse_error(tmp_path):
    """trimesh's paths for meshes that are not watertight and for parsing text need networkx and
    charset-normalizer (requirements.txt): without them these ended in ModuleNotFoundError."""
    box = trimesh.creation.box((0.06, 0.05, 0.08))
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-2], process=False)   # one face missing
    f = tmp_path / 'open_box.obj'
    open_box.export(f)
    spec = o.load_object(f)
    assert spec.parts and 0 < spec.mass and len(spec.surface_points(500, seed=0)) == 500
    garbage = tmp_path / 'garbage.obj'
    garbage.write_bytes(bytes(np.random.default_rng(0).integers(0, 256, 4000, dtype=np.uint8)))
    with pytest.raises(o.ObjectError) as err:
        o.load_object(garbage)
    assert 'module' not in str(err.value).lower()


def test_large_meshes_are_simplified():
    big = trimesh.creation.icosphere(subdivisions=6, radius=0.05)      # 81920 faces
    small = o.simplify_mesh(big, 5000)
    assert len(small.faces) <= 5000
    assert abs(small.bounds - big.bounds).max() < 0.005


def _box_file(tmp_path, name, extents, rotation=None):
    box = trimesh.creation.box(extents)
    if rotation is not None:
        box.apply_transform(rotation)
    path = tmp_path / f'{name}.stl'
    box.export(path)
    return o.load_object(path)


def test_stable_supports_of_a_box():
    sup = o.stable_supports(trimesh.creation.box((0.1, 0.06, 0.02)))
    assert len(sup) == 6
    by_height = sorted((round(h, 6), round(m, 6)) for _, h, m in sup)
    # (CoM height, distance to the nearest support edge) on the 6 faces
    assert by_height == [(0.01, 0.03)] * 2 + [(0.03, 0.01)] * 2 + [(0.05, 0.01)] * 2


def test_a_smooth_mesh_has_the_supports_qhull_gives_every_face():
    """The shortcut before qhull only skips faces qhull would refuse: on a 3k-face ellipsoid the
    supports equal those of the plain rule (every face through qhull)."""
    from scipy.spatial import ConvexHull

    egg = trimesh.creation.uv_sphere(radius=1.0, count=[48, 30])
    egg.apply_scale((0.03, 0.025, 0.04))
    egg.apply_translation((0.004, -0.002, 0.006))   # the CoM off the centre: few faces carry it
    hull = egg.convex_hull
    v = np.asarray(hull.vertices)
    plain = []
    for n in np.unique(np.round(np.asarray(hull.face_normals), 6), axis=0):
        n = n / np.linalg.norm(n)
        d = v @ n
        on = v[d > d.max() - o.SUPPORT_TOL]
        u = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
        u /= np.linalg.norm(u)
        w = np.cross(n, u)
        margin = float(-ConvexHull(np.c_[on @ u, on @ w]).equations[:, 2].max())
        if margin > o.MIN_MARGIN:
            plain.append((n.tolist(), float(d.max()), margin))
    fast = [(n.tolist(), h, m) for n, h, m in o.stable_supports(egg)]
    assert fast == plain and 0 < len(fast) < len(hull.faces) // 10


def test_rest_pose_prefers_the_upright_else_the_widest_support(tmp_path):
    # a 50 x 50 x 200 mm block modelled z-up stands (14 deg to tip over), not lying on its side
    tall = _box_file(tmp_path, 'tall', (0.05, 0.05, 0.2))
    np.testing.assert_allclose(tall.rest_pose().rotation(), np.eye(3), atol=1e-9)
    assert tall.rest_pose().position[2] == pytest.approx(0.1)
    # a 20 x 20 x 200 mm rod would tip at 5.7 deg: it lies down
    rod = _box_file(tmp_path, 'rod', (0.02, 0.02, 0.2))
    r = rod.rest_pose().rotation()
    assert np.ptp(rod.mesh.vertices @ r[2]) == pytest.approx(0.02, abs=1e-6)
    # no face down at all (turned 30 deg about x): it lies on its widest face, 100 x 60 mm
    slab = _box_file(tmp_path, 'slab', (0.1, 0.06, 0.02), o._rot('x', np.radians(30)))
    r = slab.rest_pose().rotation()
    np.testing.assert_allclose(np.ptp(slab.mesh.vertices @ r.T, axis=0)[2], 0.02, atol=1e-6)
    np.testing.assert_allclose(sorted(np.ptp(slab.mesh.vertices @ r.T, axis=0)), [0.02, 0.06, 0.1], atol=1e-6)
    # deterministic: the same file gives the same pose
    again = o.load_object(tmp_path / 'slab.stl')
    assert again.rest_pose().as_list() == slab.rest_pose().as_list()


def test_pybullet_mug_stands_upright_and_stays():
    mug = o.get_object('pb_mug')             # modelled z-up: base at -z, opening at +z
    rest = mug.rest_pose()
    assert rest.rotation()[2, 2] == pytest.approx(1.0, abs=1e-6)
    cid = p.connect(p.DIRECT)
    try:
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        p.createMultiBody(0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid), physicsClientId=cid)
        body = mug.spawn(cid, rest, visual=False)
        pos0, q0 = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        for _ in range(480):
            p.stepSimulation(physicsClientId=cid)
        pos, q = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        assert np.linalg.norm(np.subtract(pos, pos0)) < 0.005
        assert abs(p.getDifferenceQuaternion(q0, q)[3]) > np.cos(np.radians(2.0) / 2)   # turned < 2 deg
    finally:
        p.disconnect(cid)


def test_a_copy_is_its_library_object_under_its_own_id():
    """'ball_085#3' is copy 3 of ball_085: the same shape, mass and friction (and so the same grasps in
    a database), its own id in a scene; a malformed copy id is refused with the rule."""
    ball = o.get_object('ball_085')
    copy = o.get_object('ball_085#3')
    assert (copy.id, copy.kind, copy.library_id, ball.library_id) == ('ball_085#3', 'ball_085', 'ball_085',
                                                                      'ball_085')
    assert copy.mesh_hash == ball.mesh_hash and copy.mass == ball.mass and copy.friction == ball.friction
    assert 'ball_085' not in o.list_objects() and len(o.list_objects()) == 42
    for bad in ('ball_085#', '#3', 'ball_085#x', 'ball_085#1#2', 'no_such#1'):
        with pytest.raises(o.ObjectError):
            o.get_object(bad)
