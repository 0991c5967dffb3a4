"""Convex decomposition of a collision mesh: the convex pieces a physics engine collides with. No engine
import at module level (pybullet's V-HACD is imported only when asked for by name).

Each body of the mesh (a user's OBJ is often several concatenated parts) is its own convex hull when it
is nearly convex (solid volume over hull volume at least NEARLY_CONVEX); a flat body (thinner than
MIN_THICKNESS: a lone face, a cap a file's parts left apart) is no piece; a concave body with a volume
(watertight) is split by CoACD (collision-aware approximate convex decomposition, Wei et al. 2022). A
mesh that is one open shell (a bowl without its thickness) goes to pybullet's V-HACD 2.2, which
voxelises it (CoACD first remeshes it into a solid: 156 s for a 624-face bowl); an open body among
several (a tube a file's caps came apart from) is its hull, as V-HACD cut such tubes into 30-50 thin
pieces. ``method='vhacd'`` takes V-HACD for the concave solids too, for comparison (``./softhand bench
objects`` prints both side by side).

Why CoACD (src/softhand_sim/docs/user_objects.md has the figures): its pieces follow the surface (hull
volume over mesh volume 1.06 on pybullet's bunny, 1.07 on a mug made of a tube, against 1.47 and 1.86
with V-HACD 2.2), so a grasp meets the object where its mesh is; it is slower (seconds per mesh, once:
the pieces are cached by the mesh's content hash and the method).
"""

from __future__ import annotations

import os
import pathlib

import numpy as np
import trimesh

METHODS = ('coacd', 'vhacd')
DEFAULT_METHOD = 'coacd'
NEARLY_CONVEX = 0.9        # solid volume / hull volume at or above this: the hull is the piece
MIN_THICKNESS = 1e-3       # m: a body whose hull is thinner than this (a lone face, a flat cap that a
                           # file's parts left apart) is no piece; V-HACD hung voxelising one
COACD_THRESHOLD = 0.05     # CoACD's concavity bound (its default; lower splits finer and slower)
COACD_MAX_PIECES = 32      # an engine collides with every piece: more cost more per step
COACD_SEED = 0             # CoACD's tree search is seeded: the same mesh gives the same pieces


class DecompositionError(ValueError):
    """An unknown method or a mesh the decomposition cannot take."""


def convex_pieces(mesh: trimesh.Trimesh, key: str, cache: pathlib.Path,
                  method: str = DEFAULT_METHOD) -> list:
    """(k, 3) vertex arrays, one per convex piece of ``mesh``; key: the mesh's content hash (the cache
    file's name), cache: the folder the pieces are kept in."""
    if method not in METHODS:
        raise DecompositionError(f'unknown decomposition method {method!r}; known: {", ".join(METHODS)}')
    pieces = []
    bodies = mesh.split(only_watertight=False)
    if len(bodies) == 1:   # the mesh itself: split fills holes, and a box without its lid came out closed
        bodies = [mesh]
    for k, body in enumerate(bodies):
        if len(body.vertices) < 4:
            continue
        try:
            hull = body.convex_hull
        except (ValueError, RuntimeError):   # a flat or degenerate body (qhull): no volume to collide
            continue
        if _thickness(hull) < MIN_THICKNESS:
            continue
        solid = body.is_watertight and body.volume > 0
        if solid and body.volume < NEARLY_CONVEX * hull.volume:
            pieces += _cached(body, f'{key[:16]}_{k}', cache, method)
        elif not solid and len(bodies) == 1:
            pieces += _cached(body, f'{key[:16]}_{k}', cache, 'vhacd')
        else:
            pieces.append(np.asarray(hull.vertices))
    if not pieces:    # degenerate bodies only: the whole mesh's hull
        pieces.append(np.asarray(mesh.convex_hull.vertices))
    return pieces


def _thickness(hull: trimesh.Trimesh) -> float:
    """The least width of a convex hull: the smallest extent of its minimum-volume bounding box."""
    if hull.volume <= 0:
        return 0.0
    return float(np.min(hull.bounding_box_oriented.primitive.extents))


def _cached(body: trimesh.Trimesh, key: str, cache: pathlib.Path, method: str) -> list:
    settings = f'{COACD_THRESHOLD}_{COACD_MAX_PIECES}' if method == 'coacd' else '50000_32'
    cache.mkdir(parents=True, exist_ok=True)
    out = cache / f'{method}_{key}_{settings}.obj'
    if not out.exists():
        try:
            pieces = _coacd(body) if method == 'coacd' else _vhacd(body, cache, key)
        except RuntimeError:   # the decomposition gave up on this body: its hull, not a crash
            pieces = [np.asarray(body.convex_hull.vertices)]
        tmp = out.with_suffix(f'.{os.getpid()}.tmp')
        tmp.write_text(''.join('o piece\n' + ''.join(f'v {x:.9f} {y:.9f} {z:.9f}\n' for x, y, z in p)
                               for p in pieces))
        os.replace(tmp, out)      # atomic: a concurrent builder reads a whole file or none
    return [p for p in obj_vertex_groups(out) if len(p) >= 4]


def _coacd(body: trimesh.Trimesh) -> list:
    import coacd

    coacd.set_log_level('error')
    mesh = coacd.Mesh(np.asarray(body.vertices, dtype=float), np.asarray(body.faces, dtype=np.int64))
    parts = coacd.run_coacd(mesh, threshold=COACD_THRESHOLD, max_convex_hull=COACD_MAX_PIECES,
                            seed=COACD_SEED)
    return [np.asarray(v, dtype=float) for v, _ in parts]


def _vhacd(body: trimesh.Trimesh, cache: pathlib.Path, key: str) -> list:
    from softhand_sim.engine import spawn

    src = cache / f'vhacd_{key}_in.{os.getpid()}.obj'
    dst = cache / f'vhacd_{key}_out.{os.getpid()}.obj'
    src.write_text(trimesh.exchange.obj.export_obj(body, include_normals=False, include_texture=False))
    try:
        spawn.vhacd(src, dst, cache / f'vhacd_{key}.log', resolution=50000, max_vertices_per_hull=32)
        return obj_vertex_groups(dst)
    finally:
        for p in (src, dst):
            p.unlink(missing_ok=True)


def obj_vertex_groups(path: pathlib.Path) -> list:
    """The vertices after each 'o' line of an OBJ file (one convex piece per object)."""
    groups = [[]]
    for line in pathlib.Path(path).read_text().splitlines():
        if line.startswith('o ') and groups[-1]:
            groups.append([])
        elif line.startswith('v '):
            groups[-1].append([float(x) for x in line.split()[1:4]])
    return [np.asarray(g) for g in groups if g]
