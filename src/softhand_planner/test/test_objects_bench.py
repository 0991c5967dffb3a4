"""The user-objects benchmark's meshes are what it says they are: the kinds users bring (one closed
box, open and concave shells, concatenated parts, a 10k-face mesh), in metres, resting on z = 0."""

from softhand_planner.benchmarks.objects_bench import user_meshes
from softhand_sim.world.user_objects import MAX_EXTENT


def test_the_benchmark_meshes_are_the_kinds_users_bring():
    meshes = user_meshes()
    assert meshes['tea_box'].is_watertight
    assert not meshes['open_box'].is_watertight and not meshes['bowl'].is_watertight
    for name in ('mug_parts', 'bracket_l', 'bottle_parts', 'hammer_parts'):
        assert len(meshes[name].split(only_watertight=False)) > 1, name
    assert 9000 <= len(meshes['egg_10k'].faces) <= 11000
    for name, m in meshes.items():
        assert max(m.extents) < MAX_EXTENT and abs(m.bounds[0][2]) < 1e-9, name
    # concave: the mesh fills clearly less than its convex hull
    for name in ('bracket_l', 'hammer_parts'):
        assert meshes[name].volume < 0.8 * meshes[name].convex_hull.volume, name


def test_the_decompositions_are_compared_on_the_concave_bodies_only():
    """The mug's wall (a tube) is the one concave solid body of mug_parts; the tea box is convex."""
    from softhand_planner.benchmarks.objects_bench import compare_decompositions
    from softhand_sim.world.decomposition import METHODS

    meshes = user_meshes()
    rows = compare_decompositions({k: meshes[k] for k in ('mug_parts', 'tea_box')})
    assert list(rows) == ['mug_parts']
    row = rows['mug_parts']
    assert set(row) == set(METHODS)
    assert 0.95 < row['coacd']['hull_volume_ratio'] < 1.3 < row['vhacd']['hull_volume_ratio']
    assert all(r['pieces'] > 1 and r['seconds'] > 0 for r in row.values())
