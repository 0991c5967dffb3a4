"""Shelf benchmark: `./softhand bench shelf --json [--seeds A-B] [--scene balls]`
(softhand_task.benchmarks.shelf_bench; `./softhand bench balls` is `--scene balls`).

Runs the shelf task (or the ball task) for a range of seeds with the dry-run parts
(softhand_task.rehearsal.dry_run: lock-step, no ROS, rehearsals on a RehearsalPool) and reports:
- placed_fraction: objects placed in the box over all objects, overall and for the seeds the placement
  and ranking were tuned on (TUNED_SEEDS) apart from the others;
- median_rank: the median rank (1 = the planner's best) of the grasps the rehearsals chose;
- rehearsal_sim_s_per_placed: sim seconds of the rehearsals the choices looked at, per placed object
  (rehearsal_sim_played_s: of all played, the ones played ahead and cancelled part way included);
- per seed: score, placed, wall seconds, sim seconds, rehearsal sim seconds, rehearsals run;
- workers: the rehearsal pool's size; load averages at the start and end;
- mean_score, and by_kind: per library object (a ball's size: ball_085 for its copies) how many there
  were and what became of them (placed, lost, gave up, no grasp, not tried).
A run is a function of its seed: the figures other than wall seconds do not depend on the machine's
load. With --json, one JSON object on stdout; progress goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

TUNED_SEEDS = range(1, 11)   # the seeds placement, filter and ranking were tuned on
TARGETS = {'placed_fraction': 0.85, 'median_rank': 2.0}
BALL_TARGETS = {'mean_score': 10.0}
DEFAULT_SEEDS = {'shelf': '1-30', 'balls': '1-5'}


def _log(*a):
    print(*a, file=sys.stderr, flush=True)


def by_kind(runs: list) -> dict:
    """Library id -> {'count', and a count per result}: what became of each kind of object (a copy
    ``ball_085#3`` counts as ``ball_085``)."""
    out = {}
    for r in runs:
        for o in r['objects']:
            row = out.setdefault(o['object'].split('#')[0], {'count': 0})
            row['count'] += 1
            row[o['result']] = row.get(o['result'], 0) + 1
    return dict(sorted(out.items()))


def summarise(runs: list, workers: int, scene: str = 'shelf') -> dict:
    """The benchmark's figures from dry_run.run_seed results."""
    def frac(rs):
        objects = sum(len(r['objects']) for r in rs)
        return round(sum(r['placed'] for r in rs) / objects, 3) if objects else None
    ranks = [c['rank'] for r in runs for c in r['choices'] if c['rank'] is not None]
    placed = sum(r['placed'] for r in runs)
    tuned = [r for r in runs if r['seed'] in TUNED_SEEDS]
    untuned = [r for r in runs if r['seed'] not in TUNED_SEEDS]
    out = {'scene': scene, 'seeds': [r['seed'] for r in runs], 'placed': placed,
           'objects': sum(len(r['objects']) for r in runs), 'placed_fraction': frac(runs),
           'placed_fraction_tuned': frac(tuned), 'placed_fraction_untuned': frac(untuned),
           'median_rank': statistics.median(ranks) if ranks else None,
           'rehearsal_sim_s_per_placed': round(sum(r['rehearsal_sim_s'] for r in runs) / placed, 2)
           if placed else None,
           'rehearsal_sim_played_s': round(sum(r['rehearsal_sim_played_s'] for r in runs), 1),
           'rehearsals_run': sum(r['rehearsals_run'] for r in runs), 'workers': workers,
           'mean_score': round(statistics.mean(r['score'] for r in runs), 2) if runs else None,
           'by_kind': by_kind(runs),
           'per_seed': [{k: r[k] for k in ('seed', 'score', 'placed', 'wall_s', 'sim_s', 'rehearsal_sim_s',
                                            'rehearsals_run')} for r in runs]}
    if scene == 'balls':
        out['targets_met'] = {'mean_score': out['mean_score'] is not None
                              and out['mean_score'] >= BALL_TARGETS['mean_score']}
    else:
        out['targets_met'] = {'placed_fraction': out['placed_fraction'] is not None
                              and out['placed_fraction'] >= TARGETS['placed_fraction'],
                              'median_rank': out['median_rank'] is not None
                              and out['median_rank'] <= TARGETS['median_rank']}
    return out


def main(argv=None) -> int:
    from softhand_sim.engine import ENGINES
    from softhand_task.launch.demo import TASKS, parse_seeds
    ap = argparse.ArgumentParser(prog='softhand bench shelf', description=__doc__.splitlines()[0])
    ap.add_argument('--scene', choices=sorted(TASKS), default='shelf', help='the task (default shelf)')
    ap.add_argument('--seeds', help='N, N-M or a comma list (default 1-30 for the shelf, 1-5 for the balls)')
    ap.add_argument('--workers', type=int, default=0, help='rehearsal worker processes (0: cores less one)')
    ap.add_argument('--rehearse', type=int, default=None, help='grasps rehearsed per reply at most')
    ap.add_argument('--engine', choices=ENGINES, default='pybullet',
                    help='physics engine of the world and the rehearsals (default: pybullet)')
    ap.add_argument('--db', help='grasp database (default: the task\'s shipped one)')
    ap.add_argument('--verbose', action='store_true', help='every rehearsal and every object left behind')
    ap.add_argument('--json', action='store_true', help='one JSON object on stdout')
    ap.add_argument('--details', metavar='FILE', help='write every run (rehearsals with the trial '
                    'measurements of their grasps, transitions, final poses) to this JSON file')
    args = ap.parse_args(argv)
    try:
        seeds = parse_seeds(args.seeds or DEFAULT_SEEDS[args.scene])
    except ValueError as e:
        ap.error(str(e))
    if args.workers < 0:
        ap.error('--workers must be >= 0')
    from softhand_sim.engine import stdout_to_stderr
    from softhand_task.rehearsal import dry_run
    from softhand_task.rehearsal.pool import RehearsalPool
    from softhand_task.rehearsal.rehearse import REHEARSALS
    load0 = os.getloadavg()[0]
    runs = []
    t0 = time.perf_counter()
    with stdout_to_stderr(), RehearsalPool(args.workers or None) as pool:
        for seed in seeds:
            r = dry_run.run_seed(seed, args.db or TASKS[args.scene].db, pool, engine=args.engine,
                                 scene=args.scene,
                                 rehearse=REHEARSALS if args.rehearse is None else args.rehearse,
                                 log=(lambda text, s=seed: _log(f'  seed {s}: {text}'))
                                 if args.verbose else None)
            runs.append(r)
            if args.details:   # after every seed: a long sweep stopped part way keeps what it did
                with open(args.details, 'w', encoding='utf-8') as f:
                    json.dump(runs, f, indent=1)
            ranks = ','.join(str(c['rank']) for c in r['choices'])
            _log(f'seed {seed}: {r["placed"]} of {len(r["objects"])} placed, ranks {ranks}, '
                 f'{r["rehearsals_run"]} rehearsals, {r["wall_s"]:.0f} s wall '
                 f'[{len(runs)}/{len(seeds)}, {time.perf_counter() - t0:.0f} s]')
        workers = pool.size
    out = summarise(runs, workers, args.scene)
    out.update(load_average_start=round(load0, 2), load_average_end=round(os.getloadavg()[0], 2),
               cpu_count=os.cpu_count(), wall_s=round(time.perf_counter() - t0, 1))
    if args.json:
        print(json.dumps(out))
    else:
        for row in out['per_seed']:
            _log(f'{row["seed"]:>4}  score {row["score"]:>2}  placed {row["placed"]}  '
                 f'{row["wall_s"]:>6.0f} s')
        print(f'{out["placed"]} of {out["objects"]} placed ({out["placed_fraction"]}), mean score '
              f'{out["mean_score"]}, median rank {out["median_rank"]}, {workers} workers')
        for kind, row in out['by_kind'].items():
            print(f'  {kind:14s} ' + ', '.join(f'{k} {v}' for k, v in row.items()))
    return 0


if __name__ == '__main__':
    sys.exit(main())
