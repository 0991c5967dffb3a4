"""The whole shelf task in one process, lock-step, without ROS: a development tool for sweeps.

The same parts as `./softhand demo` (SimWorld, the demo grasp database filtered as planner_node's
filter_grasps does it with the shelf profile's settings, ShelfTask, rehearsal) stepped together in one
process, so a run is a function of its seed and sweeps are quick to compare. The demo over ROS is the
reference; this is for trying settings. Usage (inside `eval "$(./softhand env)"`):

    python tools/shelf_dry_run.py --seeds 1-10 [--rehearse 10] [--object-clearance -0.01]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from softhand_planner.grasp_db import GraspDB
from softhand_planner.scene_filter import OBJECT_CLEARANCE, filter_neighbours_first
from softhand_sim.approach import ApproachRule
from softhand_sim.objects import get_object
from softhand_sim.poses import rotation_angle
from softhand_sim.scenes import build_scene
from softhand_sim.sim_world import SimWorld
from softhand_task.demo import DEMO_DB
from softhand_task.rehearsal import REHEARSALS, drive, rehearse_ranked
from softhand_task.shelf_task import ShelfTask, TaskConfig, TaskGeometry

SHELF_CLEARANCE = -0.003   # the shelf profile's planner clearance
ROTATION_WEIGHT = 0.1      # planner_node's default


def run(seed: int, db_path, n_rehearse: int, object_clearance: float, max_sim: float = 400.0,
        verbose: bool = False, confirm: bool = True) -> dict:
    world = SimWorld('softhand', 'shelf', seed=seed)
    ids = [o.id for o in world.scene.objects]
    with GraspDB(db_path, readonly=True) as db:
        stored = {k: db.grasps(k, 'softhand', mesh_hash=get_object(k).mesh_hash,
                               hand_hash=world.model.params_hash) for k in ids}
    empty = build_scene('shelf', objects=[])
    fixtures = empty.fixture_boxes()
    approach = ApproachRule.for_scene(empty)
    cfg = TaskConfig()
    task = ShelfTask(TaskGeometry.from_scene(build_scene('shelf', objects=[])), cfg,
                     hand_points=world.model.extent_points())
    task.start()
    log = []

    def plan(request, poses):
        others = {k: p for k, p in poses.items() if k != request.object_id}
        kept, _ = filter_neighbours_first(world.model, fixtures, stored[request.object_id],
                                          request.object_pose, request.palm, neighbours=others,
                                          object_clearance=object_clearance, clearance=SHELF_CLEARANCE,
                                          rotation_weight=ROTATION_WEIGHT, approach=approach,
                                          lift=empty.lift)
        grasps = [g.pose for g in kept]
        if not n_rehearse:
            return grasps, []

        def report(rank, r, confirming):
            outcome = r.outcome if not isinstance(r, Exception) else f'failed: {r}'
            log.append({'object': request.object_id, 'rank': rank + 1, 'outcome': outcome,
                        'nudged': confirming})
            if verbose:
                print(f'      rehearsal {request.object_id} #{rank + 1}{" nudged" if confirming else ""} of '
                      f'{len(grasps)}: {outcome}', flush=True)

        k, last, _ = rehearse_ranked('shelf', poses, request.palm, request.object_id, grasps, cfg,
                                     limit=n_rehearse, confirm=confirm, report=report)
        return ([grasps[k]], [f'#{k + 1} rehearsed'], last) if k is not None else ([], [])

    wall0 = time.perf_counter()
    start = dict(zip(ids, world.object_poses()))
    sim = drive(world, task, plan, max_sim_time=max_sim)
    final = dict(zip(ids, world.object_poses()))
    world.close()
    if verbose:   # where the objects left behind are, and how far they were moved or tipped
        for k in ids:
            if k not in task.placed():
                p = final[k].position
                tilt = math.degrees(rotation_angle(start[k].quaternion, final[k].quaternion))
                moved = float(np.linalg.norm(p - start[k].position))
                print(f'      left: {k} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}), moved {moved * 100:.1f} cm, '
                      f'turned {tilt:.0f} deg', flush=True)
    return {'seed': seed, 'score': task.score, 'placed': len(task.placed()), 'objects': task.summary(),
            'rehearsals': log, 'sim_s': round(sim, 1), 'wall_s': round(time.perf_counter() - wall0, 1)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seeds', default='1-10', help='a range a-b or a comma list')
    ap.add_argument('--db', default=str(DEMO_DB))
    ap.add_argument('--rehearse', type=int, default=REHEARSALS)
    ap.add_argument('--object-clearance', type=float, default=OBJECT_CLEARANCE)
    ap.add_argument('--verbose', action='store_true', help='print every rehearsal')
    ap.add_argument('--no-confirm', action='store_true', help='no confirming (nudged) rehearsal')
    args = ap.parse_args()
    if '-' in args.seeds:
        a, b = map(int, args.seeds.split('-'))
        seeds = list(range(a, b + 1))
    else:
        seeds = [int(s) for s in args.seeds.split(',')]
    placed = total = 0
    for seed in seeds:
        r = run(seed, args.db, args.rehearse, args.object_clearance, verbose=args.verbose,
                confirm=not args.no_confirm)
        placed += r['placed']
        total += len(r['objects'])
        print(json.dumps({k: r[k] for k in ('seed', 'score', 'placed', 'sim_s', 'wall_s')}), flush=True)
        for o in r['objects']:
            print(f"    {o['object']:12s} {o['result']:9s} attempts {o['attempts']} {o['failures']}",
                  flush=True)
    print(json.dumps({'seeds': len(seeds), 'placed': placed, 'objects': total,
                      'placed_fraction': round(placed / max(1, total), 3)}))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
