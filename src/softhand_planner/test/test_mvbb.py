"""MVBB decomposition: shapes with known parts, invariance, bad input, sweep == naive search."""

import numpy as np
import pytest

from softhand_planner.candidates import mvbb
from softhand_sim.poses import Pose
from softhand_sim.world import objects as o

B, T = o._box, o._translation
SHAPES = {
    'box': ([B(0.2, 0.1, 0.05)], 1),
    'L': ([B(0.2, 0.04, 0.04, T(0.1, 0, 0)), B(0.04, 0.12, 0.04, T(0.02, 0.08, 0))], 2),
    'T': ([B(0.2, 0.04, 0.04), B(0.04, 0.15, 0.04, T(0, 0.095, 0))], 2),
    'H': ([B(0.04, 0.2, 0.04, T(-0.08, 0, 0)), B(0.04, 0.2, 0.04, T(0.08, 0, 0)), B(0.12, 0.04, 0.04)], 3),
}


def cloud(name, n=3000, seed=0):
    parts, _ = SHAPES[name]
    return o.make_compound(name, parts, 0.1, (1, 1, 1, 1)).surface_points(n, seed=seed)


@pytest.mark.parametrize('name', list(SHAPES))
def test_known_shapes_give_their_parts(name):
    boxes = mvbb.decompose(cloud(name))
    assert len(boxes) == SHAPES[name][1]
    total = sum(b.volume for b in boxes)
    assert total <= mvbb.fit_box(cloud(name)).volume * 1.01


def test_hammer_head_and_handle_mug_body_and_handle():
    hammer = mvbb.decompose(o.get_object('hammer').surface_points(3000), order='largest')
    assert len(hammer) == 2
    ext = sorted(np.round(sorted(b.extents)[-1], 2) for b in hammer)
    assert ext == [pytest.approx(0.135, abs=0.01), pytest.approx(0.32, abs=0.01)]   # head, handle
    mug = mvbb.decompose(o.get_object('pb_mug').surface_points(3000), order='largest')
    assert len(mug) == 2
    body, handle = mug
    assert body.volume > 5 * handle.volume
    # the handle box lies outside the body's radius
    assert np.linalg.norm(handle.center[:2] - body.center[:2]) > 0.04


@pytest.mark.parametrize('seed', [0, 1, 2, 3])
def test_procedural_mug_gives_body_and_handle(seed):
    # a round body's least-area box is turned off the handle; the decomposition still finds it
    mug = o.get_object('mug')
    boxes = mvbb.decompose(mug.surface_points(3000, seed=seed), order='largest')
    assert len(boxes) == 2
    body, handle = boxes
    np.testing.assert_allclose(sorted(body.extents), [0.08, 0.082, 0.082], atol=0.004)
    assert body.volume > 10 * handle.volume
    # the handle box sits outside the body's 40 mm radius (z is the mug's axis): 15 mm wide, 30 mm
    # from the wall out, 60 mm tall
    assert np.linalg.norm(handle.center[:2] - body.center[:2]) > 0.045
    np.testing.assert_allclose(sorted(handle.extents), [0.015, 0.030, 0.060], atol=0.004)


def test_mug_decomposition_is_rigid_invariant():
    pts = o.get_object('mug').surface_points(3000, seed=5)
    T_ = Pose((0.1, 0.2, -0.3), (0.2, 0.4, -0.1, 0.9)).matrix()
    a = mvbb.decompose(pts, order='largest')
    b = mvbb.decompose(pts @ T_[:3, :3].T + T_[:3, 3], order='largest')
    assert len(a) == len(b) == 2
    for x, y in zip(a, b):
        np.testing.assert_allclose(y.extents, x.extents, atol=1e-6)
        np.testing.assert_allclose(y.center, T_[:3, :3] @ x.center + T_[:3, 3], atol=1e-6)


def test_invariant_under_rigid_transforms():
    pts = cloud('T')
    ref = mvbb.decompose(pts)
    T_ = Pose((0.3, -1.2, 0.5), (0.3, -0.5, 0.2, 0.8)).matrix()
    moved = mvbb.decompose(pts @ T_[:3, :3].T + T_[:3, 3])
    assert len(moved) == len(ref)
    for b in ref:
        c = T_[:3, :3] @ b.center + T_[:3, 3]
        match = min(moved, key=lambda m: np.linalg.norm(m.center - c))
        assert np.linalg.norm(match.center - c) < 1e-6
        np.testing.assert_allclose(match.extents, b.extents, atol=1e-6)


def test_axes_right_handed_and_deterministic():
    pts = cloud('L')
    a, b = mvbb.decompose(pts), mvbb.decompose(pts.copy())
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.axes, y.axes)
        assert np.linalg.det(x.axes) == pytest.approx(1.0)


def test_sweep_matches_naive_cut_search():
    rng = np.random.default_rng(3)
    local = rng.normal(size=(300, 3)) * [0.1, 0.05, 0.02]
    fast = mvbb.best_split(local, 3, 0.0)
    best = None
    for a in range(3):
        order = np.argsort(local[:, a], kind='stable')
        s = local[order]
        for i in range(3, len(s) - 2):
            if s[i, a] <= s[i - 1, a]:
                continue
            for b in range(3):
                if b == a:
                    continue
                face = np.ptp(s[:, a]) * np.ptp(s[:, b])
                cost = (np.ptp(s[:i, a]) * np.ptp(s[:i, b]) + np.ptp(s[i:, a]) * np.ptp(s[i:, b])) / face
                if best is None or cost < best[0]:
                    best = (cost, a, i)
    assert fast.cost == pytest.approx(best[0], rel=1e-12)
    assert (fast.axis, fast.index) == (best[1], best[2])


@pytest.mark.parametrize('bad, msg', [
    (np.zeros((0, 3)), 'at least'),
    (np.zeros((5, 3)), 'at least'),
    (np.full((50, 3), np.nan), 'NaN'),
    (np.c_[np.random.default_rng(0).random((50, 2)), np.zeros(50)], 'flat'),
    (np.ones((50, 3)), 'coincide'),
    (np.c_[np.linspace(0, 1, 50), np.zeros((50, 2))], 'line'),
    (np.zeros((50, 2)), 'shape'),
    ([['a', 'b', 'c']] * 20, 'numeric'),
])
def test_bad_clouds_are_clear_errors(bad, msg):
    with pytest.raises(mvbb.MVBBError, match=msg):
        mvbb.decompose(bad)


def test_options_change_the_result():
    pts = cloud('H')
    assert len(mvbb.decompose(pts, lookahead=0)) == 1      # the paper's greedy rule stops on an H
    assert len(mvbb.decompose(pts, min_volume=1.0)) == 1
    assert len(mvbb.decompose(cloud('L'), area_gain=0.01)) == 1
    with pytest.raises(mvbb.MVBBError):
        mvbb.decompose(pts, t=1.5)
    with pytest.raises(mvbb.MVBBError):
        mvbb.decompose(pts, order='random')
    big = mvbb.decompose(pts, order='largest')
    assert [b.volume for b in big] == sorted((b.volume for b in big), reverse=True)


@pytest.mark.parametrize('name', ['L', 'H'])
def test_sweep_and_naive_reference_give_the_same_boxes(name):
    # box faces sample many equal coordinates: the fast (unstable) sort orders those ties
    # differently from the reference's stable sort, and the boxes must not depend on it
    from softhand_planner.benchmarks.mvbb_bench import naive_split

    pts = cloud(name, n=400, seed=2)
    fast, slow = mvbb.decompose(pts), mvbb.decompose(pts, split_search=naive_split)
    assert len(fast) == len(slow)
    for a, b in zip(fast, slow):
        np.testing.assert_array_equal(np.sort(a.indices), np.sort(b.indices))
        np.testing.assert_allclose(a.extents, b.extents, rtol=0, atol=1e-12)
