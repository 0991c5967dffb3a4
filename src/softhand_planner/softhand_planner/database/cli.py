"""grasp_db: build, inspect and export the grasp database (`./softhand run softhand_planner grasp_db ...`).

  grasp_db build [--objects ID ... | --set default|demo] [--db PATH] [--workers N | --scheduler ADDR]
  grasp_db stats [--db PATH] [--json]
  grasp_db export --format csv|json --out FILE [--object ID] [--db PATH]
  grasp_db sheet --object ID --out FILE.png [--n 6] [--db PATH]
  grasp_db check [--objects ID ... | --set ...] [--db PATH]     exit 0 fresh, 3 stale/missing
  grasp_db prune [--db PATH]                                     delete stale rows
  grasp_db compare [--engines pybullet,mujoco] [--db PATH]       two engines' labels side by side

One file holds several engines' labels (`build --engine mujoco` into the same --db); `stats`, `export`
and `sheet` take --engine, and `compare` prints per object how often the engines agree on the same
candidates, and each disagreement.

The database defaults to $SOFTHAND_GRASP_DB, else $XDG_DATA_HOME/softhand/grasps.sqlite, else
~/.local/share/softhand/grasps.sqlite. `build --out PATH` is the same as `--db PATH`. A build with the
same objects, hand, seed and candidate count stores the same rows on any machine and engine (the
wall_time column aside), so a small database can ship with the repository and be checked with `check`.
No rclpy.
"""

from __future__ import annotations

import argparse
import csv
import json
import pathlib
import sys

from softhand_planner.database.builder import (
    DEFAULT_MAX_CANDIDATES,
    BuildError,
    TrialConfig,
    build,
    expected_provenance,
)
from softhand_planner.database.grasp_db import (
    GraspDB,
    GraspDBError,
    UnknownObjectError,
    check_provenance,
    default_db_path,
)
from softhand_sim.engine import DEFAULT_ENGINE, ENGINES

# The demo's five shelf objects (competition.md), as named in the object library.
DEMO_OBJECTS = ('large_clamp', 'soap_bar', 'power_drill', 'cracker_box', 'book')
EXIT_STALE = 3


def object_set(name: str) -> list:
    """'demo' (the five shelf objects) or 'default' (every object listed by the object library)."""
    if name == 'demo':
        return list(DEMO_OBJECTS)
    if name == 'default':
        from softhand_sim.world.objects import list_objects
        return list(list_objects())
    raise BuildError(f"unknown object set {name!r}; sets: default, demo")


def _objects(args) -> list:
    return list(args.objects) if args.objects else object_set(args.set)


def _config(args) -> TrialConfig:
    return TrialConfig(hand=args.hand, shake=not args.no_shake, engine=args.engine)


def cmd_build(args) -> int:
    path = args.out or args.db
    rep = build(path, _objects(args), config=_config(args), seed=args.seed, workers=args.workers,
                scheduler=args.scheduler, max_candidates=args.max_candidates, progress=not args.no_progress)
    with GraspDB(path) as db:
        if args.prune_stale:
            db.prune_stale()
        stats = {s['object_id']: s for s in db.stats(args.hand, args.engine)}
    print(f'{rep.db_path}: {rep.trials_run} trials run, {rep.trials_skipped} already stored, '
          f'{rep.successes} successes, {rep.trials_per_s:.2f} trials/s ({rep.runner}, {rep.workers} workers, '
          f'{args.engine})')
    for oid in rep.objects:
        s = stats.get(oid)
        if s:
            print(f'  {oid:24s} {s["successes"]:4d}/{s["trials"]:<4d} {100 * s["success_rate"]:5.1f} %')
        elif oid in rep.no_candidates:
            print(f'  {oid:24s} no collision-free candidate from the planner: nothing to simulate')
    for oid, k, msg in rep.errors:
        print(f'  error: {oid} candidate {k}: {msg} (not stored; a re-run retries it)', file=sys.stderr)
    return 1 if rep.errors else 0


def cmd_stats(args) -> int:
    with GraspDB(args.db, readonly=True) as db:
        rows = db.stats(args.hand, args.engine)
        stale = db.stale_count()
    if args.json:
        print(json.dumps({'db': str(args.db), 'objects': rows, 'stale_rows': stale}, indent=1))
        return 0
    if not rows:
        print(f'{args.db}: no trials stored' + (f' for hand {args.hand!r}' if args.hand else ''))
        return 0
    print(f'{"object":24s} {"hand":12s} {"engine":9s} {"trials":>6s} {"ok":>5s} {"rate":>7s} {"best q":>7s}')
    n = s = 0
    for r in rows:
        print(f'{r["object_id"]:24s} {r["hand_id"]:12s} {r["engine"]:9s} {r["trials"]:6d} '
              f'{r["successes"]:5d} {100 * r["success_rate"]:6.1f}% {r["best_quality"]:7.3f}')
        n += r['trials']
        s += r['successes']
    with_success = sum(1 for r in rows if r['successes'])
    print(f'{len(rows)} objects and engines ({with_success} with a success), {n} trials, {s} successes '
          f'({100 * s / max(1, n):.1f} %), {stale} stale rows')
    return 0


def cmd_export(args) -> int:
    with GraspDB(args.db, readonly=True, engine=args.engine or 'pybullet') as db:
        object_id = None
        if args.object:
            object_id, _ = db.resolve(args.object, args.hand)   # a file: found by its content
            db.current(object_id, args.hand)   # a clear error for an unknown object
        rows = db.rows(object_id, args.hand if args.object else None, engine=args.engine)
    if args.format == 'json':
        text = json.dumps(rows, indent=1)
        if args.out == '-':
            print(text)
        else:
            with open(args.out, 'w') as f:
                f.write(text + '\n')
    else:
        f = sys.stdout if args.out == '-' else open(args.out, 'w', newline='')
        try:
            if rows:
                w = csv.DictWriter(f, fieldnames=list(rows[0]))
                w.writeheader()
                w.writerows(rows)
        finally:
            if f is not sys.stdout:
                f.close()
    print(f'{len(rows)} rows exported' + ('' if args.out == '-' else f' to {args.out}'), file=sys.stderr)
    return 0


def cmd_sheet(args) -> int:
    from softhand_planner.database.contact_sheet import contact_sheet

    with GraspDB(args.db, readonly=True, engine=args.engine) as db:
        out = contact_sheet(db, args.object, args.hand, args.out, n=args.n, size=args.size,
                            successful_only=not args.all)
    print(f'contact sheet written to {out}')
    return 0


def cmd_check(args) -> int:
    expected = expected_provenance(_objects(args), config=_config(args), seed=args.seed)
    with GraspDB(args.db, readonly=True) as db:
        rep = check_provenance(db, expected)
    print(f'{args.db}: {rep.summary()}')
    return 0 if rep.fresh else EXIT_STALE


def cmd_compare(args) -> int:
    from softhand_planner.database.engine_labels import compare_engines, format_comparison

    engines = args.engines.split(',')
    if len(engines) != 2 or not set(engines) <= set(ENGINES) or engines[0] == engines[1]:
        raise ValueError(f'--engines takes two of {", ".join(ENGINES)}, got {args.engines!r}')
    with GraspDB(args.db, readonly=True) as db:
        objects = [db.resolve(o, args.hand)[0] for o in args.objects] if args.objects else None
        result = compare_engines(db, args.hand, engines, objects)
    if not result['objects']:
        raise LookupError(f'{args.db} holds no object labelled on both {engines[0]} and {engines[1]} '
                          f'for hand {args.hand!r}: build it with `grasp_db build --engine ...`')
    print(json.dumps(result, indent=1) if args.json else format_comparison(result))
    return 0


def cmd_prune(args) -> int:
    path = pathlib.Path(args.db)
    if not path.is_file() or path.stat().st_size == 0:   # a writer would make a new, empty database
        raise GraspDBError(f'no grasp database at {path}: nothing to prune')
    with GraspDB(args.db) as db:
        n = db.prune_stale()
    print(f'{n} stale rows deleted from {args.db}')
    return 0


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='grasp_db', description='The softhand grasp database.',
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    sub = p.add_subparsers(dest='cmd', required=True)

    def common(s, objects=False):
        s.add_argument('--db', default=str(default_db_path()), help='database file (default: %(default)s)')
        s.add_argument('--hand', default='softhand', help='hand name (default: %(default)s)')
        if objects:
            s.add_argument('--objects', nargs='+', metavar='ID', help='object ids (default: the --set)')
            s.add_argument('--set', default='demo', choices=('demo', 'default'),
                           help='object set when --objects is not given (default: %(default)s)')
            s.add_argument('--seed', type=int, default=0)
            s.add_argument('--no-shake', action='store_true', help='skip the shake test')
            s.add_argument('--engine', choices=ENGINES, default=DEFAULT_ENGINE,
                           help='physics engine of the trials, part of their provenance '
                                '(default: %(default)s)')

    s = sub.add_parser('build', help='simulate and store every candidate not stored yet')
    common(s, objects=True)
    s.add_argument('--out', help='database file to write (same as --db)')
    s.add_argument('--workers', type=int, default=2, help='process pool size; 0 = in this process')
    s.add_argument('--scheduler', help='Dask scheduler address (tcp://host:8786): build on that cluster')
    s.add_argument('--max-candidates', type=int, default=DEFAULT_MAX_CANDIDATES, help='per object')
    s.add_argument('--no-progress', action='store_true')
    s.add_argument('--prune-stale', action='store_true', help='delete stale rows afterwards')
    s.set_defaults(func=cmd_build)
    def engine(s, default=None):
        s.add_argument('--engine', choices=ENGINES, default=default,
                       help='whose labels (default: ' + (default or 'every engine') + ')')

    s = sub.add_parser('stats', help='per-object success rates')
    common(s)
    engine(s)
    s.set_defaults(hand=None)
    s.add_argument('--json', action='store_true')
    s.set_defaults(func=cmd_stats)
    s = sub.add_parser('export', help='rows of the current provenance as CSV or JSON')
    common(s)
    s.add_argument('--format', choices=('csv', 'json'), default='csv')
    s.add_argument('--out', default='-', help="file, or '-' for stdout")
    s.add_argument('--object', help='one object only')
    engine(s)
    s.set_defaults(func=cmd_export)
    s = sub.add_parser('sheet', help="contact-sheet PNG of an object's best grasps")
    common(s)
    s.add_argument('--object', required=True)
    s.add_argument('--out', required=True)
    s.add_argument('--n', type=int, default=6)
    s.add_argument('--size', type=int, default=320, help='tile size in pixels')
    s.add_argument('--all', action='store_true', help='the best trials, failures included')
    engine(s, DEFAULT_ENGINE)
    s.set_defaults(func=cmd_sheet)
    s = sub.add_parser('check', help='is the database fresh for these objects and this code?')
    common(s, objects=True)
    s.set_defaults(func=cmd_check)
    s = sub.add_parser('compare', help="two engines' labels of the same candidates side by side")
    common(s)
    s.add_argument('--engines', default=','.join(ENGINES[:2]), help='two engines (default: %(default)s)')
    s.add_argument('--objects', nargs='+', metavar='ID', help='object ids (default: every one on both)')
    s.add_argument('--json', action='store_true')
    s.set_defaults(func=cmd_compare)
    s = sub.add_parser('prune', help='delete stale rows')
    common(s)
    s.set_defaults(func=cmd_prune)
    return p


def main(args=None) -> int:
    parser = _parser()
    ns = parser.parse_args(args)
    try:
        return ns.func(ns)
    except (GraspDBError, BuildError, UnknownObjectError, LookupError, ValueError) as exc:
        print(f'grasp_db {ns.cmd}: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:   # an output file that cannot be written: a read-only folder, /proc, a file
        where = f' {exc.filename}' if exc.filename else ''
        print(f'grasp_db {ns.cmd}: cannot write{where}: {exc.strerror or exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('grasp_db: interrupted; finished trials are stored, a re-run resumes', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
