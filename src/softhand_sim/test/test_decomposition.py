"""Convex decomposition of collision meshes: pieces that follow a concave solid, hulls for convex bodies,
open shells through V-HACD, the same pieces from the cache and on every run, bad methods refused."""

import numpy as np
import pytest
import trimesh

from softhand_sim.world import decomposition as d


def _volume(pieces) -> float:
    return sum(trimesh.convex.convex_hull(p).volume for p in pieces)


def _tube():
    """A mug's wall: a solid whose hull (a full cylinder) is 4.3 times its volume."""
    return trimesh.creation.annulus(r_min=0.035, r_max=0.04, height=0.09)


def test_a_concave_solid_is_split_into_pieces_that_follow_it(tmp_path):
    tube = _tube()
    pieces = d.convex_pieces(tube, 'tube', tmp_path)
    assert 4 <= len(pieces) <= d.COACD_MAX_PIECES
    ratio = _volume(pieces) / tube.volume
    assert tube.convex_hull.volume / tube.volume > 4.0      # one hull would fill the mug
    assert 0.95 < ratio < 1.3, ratio                         # the pieces cover the wall, not the inside
    inside = np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.03]])   # points of the mug's cavity
    for p in pieces:
        hull = trimesh.convex.convex_hull(p)
        assert not hull.contains(inside).any()


def test_the_pieces_are_cached_and_the_same_every_time(tmp_path):
    tube = _tube()
    first = d.convex_pieces(tube, 'tube', tmp_path)
    files = sorted(tmp_path.glob('coacd_*.obj'))
    assert len(files) == 1
    again = d.convex_pieces(tube, 'tube', tmp_path)           # from the cache
    fresh = d.convex_pieces(tube, 'tube', tmp_path / 'other')  # computed again
    for a, b, c in zip(first, again, fresh, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-9)
        np.testing.assert_allclose(a, c, atol=1e-9)


def test_convex_bodies_keep_their_hulls_and_shells_go_through_vhacd(tmp_path):
    post = trimesh.creation.box((0.03, 0.03, 0.08)).apply_translation((0.2, 0.0, 0.0))
    boxes = trimesh.util.concatenate([trimesh.creation.box((0.1, 0.03, 0.02)), post])
    pieces = d.convex_pieces(boxes, 'two_boxes', tmp_path)
    assert len(pieces) == 2 and not list(tmp_path.iterdir())     # two hulls, nothing decomposed
    bowl = trimesh.creation.icosphere(subdivisions=2, radius=0.07)
    bowl.update_faces(bowl.triangles_center[:, 2] < 0.0)
    bowl.remove_unreferenced_vertices()
    assert not bowl.is_watertight
    shell = d.convex_pieces(bowl, 'bowl', tmp_path)
    assert len(shell) > 1 and list(tmp_path.glob('vhacd_*.obj'))


def test_flat_bodies_are_no_pieces_and_open_parts_of_a_file_are_hulls(tmp_path):
    """A file's parts come apart into open tubes and flat caps (a cylinder's cap loaded on its own):
    the tube is its hull, the cap no piece, and nothing goes to a decomposition (V-HACD hung on a cap)."""
    tube = trimesh.creation.cylinder(radius=0.035, height=0.16)
    side = tube.triangles_center[:, 2] ** 2 < 0.079 ** 2
    cap = trimesh.Trimesh(tube.vertices, tube.faces[~side & (tube.triangles_center[:, 2] > 0)])
    tube.update_faces(side)
    cap.remove_unreferenced_vertices()
    tube.remove_unreferenced_vertices()
    apart = trimesh.util.concatenate([tube, cap.apply_translation((0.3, 0.0, 0.0))])
    assert len(apart.split(only_watertight=False)) == 2 and not tube.is_watertight
    pieces = d.convex_pieces(apart, 'apart', tmp_path)
    assert len(pieces) == 1 and not list(tmp_path.iterdir())
    np.testing.assert_allclose(np.ptp(pieces[0], axis=0), [0.07, 0.07, 0.16], atol=1e-3)


@pytest.mark.parametrize('method', ['', 'vhacd4', None])
def test_an_unknown_method_is_refused(tmp_path, method):
    with pytest.raises(d.DecompositionError, match='unknown decomposition method'):
        d.convex_pieces(_tube(), 'tube', tmp_path, method=method)


def test_a_box_without_its_lid_stays_open(tmp_path):
    """trimesh's split closes the hole of a one-body mesh: the mesh itself is what is judged, so the
    open box goes to V-HACD (pieces along its walls) instead of becoming one closed box."""
    box = trimesh.creation.box(extents=(0.08, 0.12, 0.06))
    box.update_faces(box.face_normals[:, 2] < 0.9)
    box.remove_unreferenced_vertices()
    assert not box.is_watertight and box.split(only_watertight=False)[0].is_watertight
    pieces = d.convex_pieces(box, 'open_box', tmp_path)
    assert len(pieces) > 1 and list(tmp_path.glob('vhacd_*.obj'))
    assert _volume(pieces) < 0.9 * box.convex_hull.volume     # the inside is not filled
