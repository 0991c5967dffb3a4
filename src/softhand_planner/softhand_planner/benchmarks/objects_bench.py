"""User objects benchmark: `./softhand bench objects --json`
(python -m softhand_planner.benchmarks.objects_bench).

Writes user-style meshes into a temporary folder, as users bring them (OBJ files of concatenated parts,
a box with a face missing, concave shells, a 10k-face mesh), and takes each through what a user's
object goes through, by its path:
- loading (softhand_sim.world.user_objects.user_object): faces, watertight, convex pieces, and where the
  mesh has a volume (every body watertight) hull_volume_ratio = the pieces' hull volume / the mesh's;
- planning: the planner's candidates (database.candidate_set.planner_candidates), wall seconds;
- a grasp database build by path with real trials (--max-candidates each, 2 workers);
- the convex decomposition methods side by side (softhand_sim.world.decomposition: CoACD, the default,
  and pybullet's V-HACD 2.2) on every concave solid body of these meshes and of pybullet's bunny:
  hull volume over the body's volume, pieces, seconds (computed afresh, no cache).
It prints objects, objects_built, objects_with_success (target: at least 80 % of the objects),
success_rate, median_planning_s and max_planning_s (target: at most 3 s for the 10k-face mesh), and a
row per object. With --json, one JSON object on stdout; progress goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import sys
import tempfile
import time

import trimesh

TARGETS = {'objects_with_success_frac': 0.8, 'planning_s_10k': 3.0}


def _log(*a):
    print(*a, file=sys.stderr, flush=True)


def _moved(mesh, xyz):
    return mesh.apply_translation(xyz)


def user_meshes() -> dict:
    """name -> trimesh of the benchmark's user-style objects (metres, z up, resting on z = 0)."""
    c = trimesh.creation
    open_box = c.box(extents=(0.08, 0.12, 0.06))
    open_box.update_faces(open_box.face_normals[:, 2] < 0.9)   # the lid missing: not watertight
    open_box.remove_unreferenced_vertices()
    bowl = c.icosphere(subdivisions=3, radius=0.07)
    bowl.update_faces(bowl.triangles_center[:, 2] < 0.0)       # a hemispherical shell, open on top
    bowl.remove_unreferenced_vertices()
    egg = c.uv_sphere(radius=1.0, count=[64, 40])
    egg.apply_scale((0.03, 0.025, 0.04))                       # 9920 faces
    meshes = {
        'tea_box': c.box(extents=(0.06, 0.09, 0.2)),
        'mug_parts': trimesh.util.concatenate([
            c.annulus(r_min=0.035, r_max=0.04, height=0.09),
            _moved(c.cylinder(radius=0.04, height=0.006), (0.0, 0.0, -0.042)),
            _moved(c.box(extents=(0.012, 0.01, 0.06)), (0.055, 0.0, 0.0))]),
        'open_box': open_box,
        'bracket_l': trimesh.util.concatenate([
            c.box(extents=(0.12, 0.03, 0.02)),
            _moved(c.box(extents=(0.03, 0.03, 0.08)), (0.045, 0.0, 0.05))]),
        'bowl': bowl,
        'bottle_parts': trimesh.util.concatenate([
            c.cylinder(radius=0.035, height=0.16),
            _moved(c.cone(radius=0.035, height=0.05), (0.0, 0.0, 0.08)),
            _moved(c.cylinder(radius=0.012, height=0.05), (0.0, 0.0, 0.13))]),
        'hammer_parts': trimesh.util.concatenate([
            c.box(extents=(0.025, 0.025, 0.25)),
            _moved(c.box(extents=(0.1, 0.03, 0.035)), (0.0, 0.0, 0.14))]),
        'egg_10k': egg,
    }
    for m in meshes.values():
        m.apply_translation((0.0, 0.0, -float(m.bounds[0][2])))
    return meshes


def _volume_ratio(spec) -> float | None:
    """The convex pieces' hull volume over the mesh's (None: a body of the mesh has no volume)."""
    bodies = spec.mesh.split(only_watertight=False)
    if (not bodies or sum(len(b.faces) for b in bodies) != len(spec.mesh.faces)   # split fills holes
            or not all(b.is_watertight and b.volume > 1e-9 for b in bodies)):
        return None
    solid = sum(abs(b.volume) for b in bodies)
    hulls = sum(trimesh.convex.convex_hull(p.hull).volume for p in spec.parts if p.hull is not None)
    return round(hulls / solid, 3) if solid > 0 else None


def compare_decompositions(meshes: dict) -> dict:
    """name -> {method: {hull_volume_ratio, pieces, seconds}} for every concave solid body of the meshes
    (the bodies decomposition.convex_pieces splits), each method run afresh in its own empty cache."""
    from softhand_sim.world import decomposition

    out = {}
    for name, mesh in meshes.items():
        for k, body in enumerate(mesh.split(only_watertight=False)):
            if not (body.is_watertight and body.volume > 0) or \
                    body.volume >= decomposition.NEARLY_CONVEX * body.convex_hull.volume:
                continue
            row = out[name if k == 0 else f'{name}#{k}'] = {}
            for method in decomposition.METHODS:
                with tempfile.TemporaryDirectory(prefix='decomposition_') as cache:
                    t0 = time.perf_counter()
                    pieces = decomposition.convex_pieces(body, name, pathlib.Path(cache), method)
                    dt = time.perf_counter() - t0
                hulls = sum(trimesh.convex.convex_hull(p).volume for p in pieces)
                row[method] = {'hull_volume_ratio': round(hulls / body.volume, 3), 'pieces': len(pieces),
                               'seconds': round(dt, 2)}
            _log(f'  {name:14s} ' + '  '.join(f'{m} {r["hull_volume_ratio"]:.2f} ({r["pieces"]} pieces, '
                                            f'{r["seconds"]:.1f} s)' for m, r in row.items()))
    return out


def _bunny() -> trimesh.Trimesh:
    """pybullet's bunny at the library's scale (12 cm tall), the issue's reference mesh."""
    import pybullet_data

    mesh = trimesh.load(os.path.join(pybullet_data.getDataPath(), 'bunny.obj'), force='mesh')
    return mesh.apply_scale(0.12 / float(mesh.extents[2]))


def load_and_plan(paths: dict, max_candidates: int) -> dict:
    """Per object: the loaded mesh's figures and the planner's candidates, timed."""
    from softhand_planner.database.candidate_set import planner_candidates
    from softhand_sim.hand.model import load_hand_model
    from softhand_sim.world.user_objects import user_object

    hand = load_hand_model('softhand')
    rows = {}
    for name, path in paths.items():
        t0 = time.perf_counter()
        spec = user_object(path)
        load_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        cands = planner_candidates(spec, hand, max_candidates, 0)
        plan_s = time.perf_counter() - t0
        rows[name] = {'faces': int(len(trimesh.load(path, force='mesh').faces)),
                      'watertight': bool(spec.mesh.is_watertight), 'parts': len(spec.parts),
                      'hull_volume_ratio': _volume_ratio(spec), 'load_s': round(load_s, 2),
                      'planning_s': round(plan_s, 2), 'candidates': len(cands)}
        _log(f'  {name:14s} {rows[name]["faces"]:6d} faces, {len(spec.parts):2d} pieces, '
             f'{len(cands):3d} candidates, planned in {plan_s:.2f} s')
    return rows


def build_by_path(tmp: str, paths: dict, max_candidates: int, workers: int, progress: bool) -> dict:
    """name -> (trials, successes) of a build of every object by its path; errors by name."""
    from softhand_planner.database.builder import build
    from softhand_planner.database.grasp_db import GraspDB

    db_path = f'{tmp}/objects.sqlite'
    rep = build(db_path, list(paths.values()), workers=workers, max_candidates=max_candidates,
                progress=progress)
    with GraspDB(db_path, readonly=True) as db:
        stats = {s['object_id']: s for s in db.stats('softhand')}
    errors = {oid for oid, *_ in rep.errors}
    return {name: (stats.get(name, {}).get('trials', 0), stats.get(name, {}).get('successes', 0),
                   name not in errors) for name in paths}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog='objects_bench', description=__doc__.splitlines()[0])
    p.add_argument('--json', action='store_true', help='print one JSON object')
    p.add_argument('--max-candidates', type=int, default=20, help='per object (default: %(default)s)')
    p.add_argument('--workers', type=int, default=2)
    p.add_argument('--skip-build', action='store_true', help='load and plan only, no trials')
    p.add_argument('--skip-decomposition', action='store_true', help='no side-by-side decompositions')
    args = p.parse_args(argv)
    meshes = user_meshes()
    decompositions = {} if args.skip_decomposition else compare_decompositions(
        {**meshes, 'pb_bunny': _bunny()})
    with tempfile.TemporaryDirectory(prefix='objects_bench_') as tmp:
        paths = {}
        for name, mesh in meshes.items():
            paths[name] = f'{tmp}/{name}.obj'
            mesh.export(paths[name])
        _log(f'objects: {len(paths)} user-style meshes in {tmp}')
        rows = load_and_plan(paths, args.max_candidates)
        if not args.skip_build:
            for name, (trials, successes, built) in build_by_path(
                    tmp, paths, args.max_candidates, args.workers, sys.stderr.isatty()).items():
                rows[name].update(trials=trials, successes=successes, built=built)
    planning = [r['planning_s'] for r in rows.values()]
    result = {'objects': len(rows), 'median_planning_s': round(statistics.median(planning), 2),
              'max_planning_s': round(max(planning), 2), 'planning_s_10k': rows['egg_10k']['planning_s'],
              'per_object': rows, 'decomposition': decompositions}
    checks = {'planning_s_10k': result['planning_s_10k'] <= TARGETS['planning_s_10k']}
    if not args.skip_build:
        trials = sum(r['trials'] for r in rows.values())
        result.update(objects_built=sum(r['built'] for r in rows.values()),
                      objects_with_success=sum(1 for r in rows.values() if r['successes']),
                      success_rate=round(sum(r['successes'] for r in rows.values()) / trials, 4) if trials
                      else 0.0)
        checks['objects_with_success'] = (result['objects_with_success'] / len(rows)
                                          >= TARGETS['objects_with_success_frac'])
    result.update(load_average_1min=round(os.getloadavg()[0], 2), targets=TARGETS, meets_targets=checks)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f'{"object":14s} {"faces":>6s} {"tight":>5s} {"pieces":>6s} {"hull/vol":>8s} {"plan s":>6s} '
          f'{"cands":>5s} {"ok/trials":>9s}')
    for name, r in rows.items():
        ratio = '-' if r['hull_volume_ratio'] is None else f'{r["hull_volume_ratio"]:.2f}'
        trials = f'{r.get("successes", "-")}/{r.get("trials", "-")}'
        print(f'{name:14s} {r["faces"]:6d} {str(r["watertight"]):>5s} {r["parts"]:6d} {ratio:>8s} '
              f'{r["planning_s"]:6.2f} {r["candidates"]:5d} {trials:>9s}')
    for name, row in decompositions.items():
        print(f'decomposition {name:12s} ' + '  '.join(
            f'{m} {r["hull_volume_ratio"]:.2f} hull/vol, {r["pieces"]} pieces, {r["seconds"]:.1f} s'
            for m, r in row.items()))
    for key in ('objects_with_success', 'success_rate', 'median_planning_s', 'planning_s_10k'):
        if key in result:
            ok = checks.get(key)
            verdict = '' if ok is None else f'  (target met: {"yes" if ok else "NO"})'
            print(f'{key}: {result[key]}{verdict}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
