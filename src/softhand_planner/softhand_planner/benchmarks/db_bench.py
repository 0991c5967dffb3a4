"""Grasp database benchmark: `./softhand bench db --json` (python -m softhand_planner.benchmarks.db_bench).

Measures, in one run:
- trials_per_s_1, trials_per_s_2: real grasp trials per second with a process pool of one and of two
  workers on the same object and candidates (the trial phase, after every worker started; a worker
  builds its world (for MuJoCo a model compile) at its first trial, inside the phase);
  scaling = their quotient; the two tables must agree row for row (rows_agree).
- engines: the same 2-worker build on MuJoCo right after pybullet's: trials_per_s_2_mujoco,
  engine_speedup (MuJoCo / pybullet trials per second) and engine_agreement (the share of candidates
  whose success label the two engines agree on).
- success_rate, objects_with_success, objects: a build of the default object set (every object the
  library lists) with --per-object candidates each.
- filter_ms_1000: the scene filter on 1000 grasps read from a database, for an object on the
  competition shelf (median of --repeats).
With --json, one JSON object on stdout; progress and logs go to stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time

TARGETS = {'trials_per_s_2': 1.5, 'scaling': 1.7, 'filter_ms_1000': 100.0, 'objects_with_success_frac': 0.9,
           'engine_speedup': 4.0}


def _log(*a):
    print(*a, file=sys.stderr, flush=True)


def bench_speed(tmp: str, object_id: str, n: int, progress: bool) -> dict:
    from softhand_planner.database.builder import build
    from softhand_planner.database.grasp_db import GraspDB

    out = {}
    tables = []
    for workers in (1, 2):
        path = f'{tmp}/speed_{workers}.sqlite'
        rep = build(path, [object_id], workers=workers, max_candidates=n, progress=progress)
        out[f'trials_per_s_{workers}'] = round(rep.trials_per_s, 3)
        out[f'startup_s_{workers}'] = round(rep.startup, 2)
        _log(f'speed: {workers} worker(s): {rep.trials_run} trials in {rep.elapsed:.1f} s '
             f'({rep.trials_per_s:.2f}/s; startup {rep.startup:.1f} s)')
        with GraspDB(path) as db:
            tables.append(db.rows(deterministic=True))
    out['speed_trials'] = len(tables[0])
    out['rows_agree'] = tables[0] == tables[1]
    if not out['rows_agree']:   # which columns differ (code_version: the trial code changed mid-run)
        pairs = zip(tables[0], tables[1])
        out['rows_diff_columns'] = sorted({k for a, b in pairs for k in a if a[k] != b.get(k)})
    t1 = out['trials_per_s_1']
    out['scaling'] = round(out['trials_per_s_2'] / t1, 3) if t1 > 0 else 0.0
    return out


def bench_engines(tmp: str, object_id: str, n: int, progress: bool, pybullet_rate: float) -> dict:
    """The speed build of bench_speed on MuJoCo, with two workers, into the file of pybullet's
    two-worker build; the two engines' labels compared (database.engine_labels)."""
    from softhand_planner.database.builder import TrialConfig, build
    from softhand_planner.database.engine_labels import compare_engines
    from softhand_planner.database.grasp_db import GraspDB

    path = f'{tmp}/speed_2.sqlite'
    rep = build(path, [object_id], config=TrialConfig(engine='mujoco'), workers=2, max_candidates=n,
                progress=progress)
    _log(f'engines: MuJoCo, 2 workers: {rep.trials_run} trials in {rep.elapsed:.1f} s '
         f'({rep.trials_per_s:.2f}/s)')
    with GraspDB(path, readonly=True) as db:
        labels = compare_engines(db)
    return {'trials_per_s_2_mujoco': round(rep.trials_per_s, 3),
            'engine_speedup': round(rep.trials_per_s / pybullet_rate, 3) if pybullet_rate > 0 else 0.0,
            'engine_agreement': labels['agreement'] or 0.0, 'engine_compared': labels['compared']}


def bench_success(db_path: str, objects, per_object: int, workers: int, progress: bool) -> dict:
    from softhand_planner.database.builder import build
    from softhand_planner.database.grasp_db import GraspDB

    rep = build(db_path, objects, workers=workers, max_candidates=per_object, progress=progress)
    with GraspDB(db_path) as db:
        stats = {s['object_id']: s for s in db.stats('softhand')}
    rows = [stats.get(o, {'object_id': o, 'trials': 0, 'successes': 0, 'success_rate': 0.0}) for o in objects]
    trials = sum(r['trials'] for r in rows)
    successes = sum(r['successes'] for r in rows)
    return {'objects': len(objects), 'objects_with_success': sum(1 for r in rows if r['successes']),
            'success_rate': round(successes / trials, 4) if trials else 0.0, 'trials': trials,
            'successes': successes, 'objects_without_candidates': rep.no_candidates,
            'per_object': {r['object_id']: [r['successes'], r['trials']] for r in rows}}


def bench_filter(tmp: str, object_id: str, repeats: int) -> dict:
    import numpy as np

    from softhand_planner.candidates import grasp_poses
    from softhand_planner.database.grasp_db import GraspDB, Provenance
    from softhand_planner.scene.scene_filter import SceneFilter
    from softhand_sim.hand.model import load_hand_model
    from softhand_sim.world.objects import get_object
    from softhand_sim.world.scenes import shelf_scene

    hand = load_hand_model('softhand')
    obj = get_object(object_id)
    scene = shelf_scene()
    if object_id in scene.object_ids():
        pose = scene.object_poses[scene.object_ids().index(object_id)]
    else:
        pose = scene.object_poses[0]
    # 1000 distinct planner candidates (several seeds), stored as grasps with a spread of qualities
    poses = []
    seed = 0
    while len(poses) < 1000 and seed < 50:
        poses += [c.pose for c in grasp_poses.candidates(obj, hand, n_boxes=5, samples_per_box=40, seed=seed)]
        seed += 1
    poses = poses[:1000]
    rng = np.random.default_rng(0)
    prov = Provenance(obj.id, obj.mesh_hash, 'softhand', hand.params_hash, 'bench', 'bench')
    with GraspDB(f'{tmp}/filter.sqlite') as db:
        db.set_current(prov, {}, len(poses))
        db.add_trials([(prov, k, p, {'success': True, 'lift_margin': float(rng.uniform(0, 0.15)),
                                     'slip': float(rng.uniform(0, 0.05))}, 0, None, None)
                       for k, p in enumerate(poses)])
        t0 = time.perf_counter()
        stored = db.grasps(obj.id, 'softhand')
        read_ms = 1e3 * (time.perf_counter() - t0)
    flt = SceneFilter(hand, scene.fixture_boxes())
    palm = scene.hand_start
    times, kept = [], 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        kept = len(flt.filter(stored, pose, palm))
        times.append(1e3 * (time.perf_counter() - t0))
    return {'filter_ms_1000': round(statistics.median(times), 2), 'filter_grasps': len(stored),
            'filter_kept': kept, 'db_read_ms_1000': round(read_ms, 2), 'filter_object': obj.id}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog='db_bench', description=__doc__.splitlines()[0])
    p.add_argument('--json', action='store_true', help='print one JSON object')
    p.add_argument('--speed-object', default='mug')
    p.add_argument('--speed-trials', type=int, default=12, help='candidates for the 1- vs 2-worker runs')
    p.add_argument('--per-object', type=int, default=6, help='candidates per object of the default set')
    p.add_argument('--objects', nargs='+', help='object set for the success rate (default: the library)')
    p.add_argument('--db', help='database for the success build (reused and resumed; default: temporary)')
    p.add_argument('--filter-object', default='power_drill')
    p.add_argument('--repeats', type=int, default=7)
    p.add_argument('--skip', nargs='*', default=[], choices=('speed', 'engines', 'success', 'filter'))
    args = p.parse_args(argv)
    progress = sys.stderr.isatty()
    result = {}
    with tempfile.TemporaryDirectory(prefix='db_bench_') as tmp:
        if 'filter' not in args.skip:
            result.update(bench_filter(tmp, args.filter_object, args.repeats))
        if 'speed' not in args.skip:
            result.update(bench_speed(tmp, args.speed_object, args.speed_trials, progress))
            if 'engines' not in args.skip:
                result.update(bench_engines(tmp, args.speed_object, args.speed_trials, progress,
                                            result['trials_per_s_2']))
        if 'success' not in args.skip:
            from softhand_sim.world.objects import list_objects
            objects = list(args.objects or list_objects())
            db = args.db or f'{tmp}/success.sqlite'
            result.update(bench_success(db, objects, args.per_object, 2, progress))
    checks = {}
    if 'trials_per_s_2' in result:
        checks['trials_per_s_2'] = result['trials_per_s_2'] >= TARGETS['trials_per_s_2']
        checks['scaling'] = result['scaling'] >= TARGETS['scaling']
    if 'engine_speedup' in result:
        checks['engine_speedup'] = result['engine_speedup'] >= TARGETS['engine_speedup']
    if 'filter_ms_1000' in result:
        checks['filter_ms_1000'] = result['filter_ms_1000'] <= TARGETS['filter_ms_1000']
    if 'objects' in result:
        frac = result['objects_with_success'] / max(1, result['objects'])
        checks['objects_with_success'] = frac >= TARGETS['objects_with_success_frac']
    result['load_average_1min'] = round(os.getloadavg()[0], 2)   # 2 shared cores: read rates against it
    result['targets'] = TARGETS
    result['meets_targets'] = checks
    if args.json:
        print(json.dumps(result))
        return 0
    print(f'{"metric":28s} {"value":>12s} {"target":>10s}  ok')
    for key, target in (('trials_per_s_1', None), ('trials_per_s_2', '>= 1.5'), ('scaling', '>= 1.7'),
                        ('trials_per_s_2_mujoco', None), ('engine_speedup', '>= 4'),
                        ('engine_agreement', None),
                        ('success_rate', None), ('objects_with_success', '>= 90 %'), ('objects', None),
                        ('filter_ms_1000', '<= 100')):
        if key in result:
            ok = checks.get(key)
            verdict = '' if ok is None else ('yes' if ok else 'NO')
            print(f'{key:28s} {result[key]!s:>12s} {target or "":>10s}  {verdict}')
    if 'per_object' in result:
        print('\nper object (successes / trials):')
        for oid, (s, n) in result['per_object'].items():
            print(f'  {oid:24s} {s:3d} / {n:<3d}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
