"""The demos (`./softhand demo [shelf|balls]`): a competition task end to end, then a summary and pictures.

`shelf` (the default) is task 2, five objects from a cluttered shelf into a box; `balls` is task 1, the
20 balls from one box into the other (scored +1 per ball moved, -0.5 per ball dropped outside).

Takes a ROS_DOMAIN_ID of its own (softhand_sim.ros.domain), so a test or a second demo on the same
machine never hears it. Checks the task's shipped grasp database (DEMO_DB for the five shelf objects,
BALLS_DB for the eleven ball sizes, built by the project's own builder) against the provenance the
current code would build (hand and mesh hashes, code version, trial settings) and rebuilds it in place
when it is stale, missing objects or incomplete. Then starts the task's profile of
softhand_task.launch.launcher (simulator, planner on that database, task; separate processes on sim
time), with the task started at once and writing its summary file; waits until the task ends (a watchdog
stops nodes that went silent for --stall-timeout: a hang, never a slow machine), prints the table
(object, grasp used and its rank, attempts, result, time), the score and where the time went (planning,
rehearsing, attempts), and renders a PNG strip and a GIF of the run with its own pybullet camera from the
snapshots the task recorded at every state change. The whole graph is recorded into an MCAP bag beside
the log (with TF; --no-record leaves it out). No rclpy here: the processes talk over ROS, this module
only supervises them.

    python -m softhand_task.launch.demo [shelf|balls] [--json] [--seed N] [--out DIR] [--stall-timeout S]
                                        [--db PATH] [--no-record]
    python -m softhand_task.launch.demo --sweep 1-10 [--json]      one run per seed, placed fraction overall

With --json, stdout carries exactly one JSON object (score, placed, objects, wall_s, ...); every log
line goes to stderr.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import pathlib
import signal
import sys
import threading
import time

from softhand_sim.engine import DEFAULT_ENGINE, ENGINES
from softhand_task.launch.launcher import PROFILES, find_executable, launch, with_recorder

ROOT = pathlib.Path(os.environ.get('SOFTHAND_ROOT', pathlib.Path.cwd()))
STRIP_FRAMES = 8
# the shipped grasp database of the demo's objects (database.cli.DEMO_OBJECTS), in softhand_task/data
DEMO_DB = pathlib.Path(__file__).resolve().parents[1] / 'data' / 'shelf_demo_grasps.sqlite'
# the shipped grasp database of the ball task's sizes (world.objects.BALL_IDS)
BALLS_DB = pathlib.Path(__file__).resolve().parents[1] / 'data' / 'balls_demo_grasps.sqlite'


# what a demo's bag leaves out: the camera (a frame costs the simulator's physics thread 25 ms while
# anyone subscribes, and 230 kB of bag a frame)
RECORD_EXCLUDE = '/parameter_events,/camera/image_raw,/camera/camera_info'
DEMO_DB_CANDIDATES = 300    # candidates simulated per object (the builder's default is 40: in the
                            # shelf's clutter most are blocked, the more the better)
BALLS_DB_CANDIDATES = 150   # per ball size: a ball's grasps are turned to every yaw (scene.symmetry)


@dataclasses.dataclass(frozen=True)
class DemoTask:
    """What differs between the demos: launch profile and scene, shipped database and its objects,
    points per object placed, and the pictures' camera (eye, target)."""

    name: str
    db: pathlib.Path
    candidates: int
    points: int
    eye: tuple
    target: tuple

    def objects(self) -> tuple:
        if self.name == 'balls':
            from softhand_sim.world.objects import BALL_IDS
            return BALL_IDS
        from softhand_planner.database.cli import DEMO_OBJECTS
        return DEMO_OBJECTS


TASKS = {'shelf': DemoTask('shelf', DEMO_DB, DEMO_DB_CANDIDATES, 5, (-0.35, -0.75, 1.35), (0.6, 0.25, 0.45)),
         'balls': DemoTask('balls', BALLS_DB, BALLS_DB_CANDIDATES, 1, (0.0, 0.0, 0.95), (0.6, 0.0, 0.05))}


class _Tee:
    """The launcher's output: all of it to the log file, the task's lines (and launch's) to stderr."""

    def __init__(self, path: pathlib.Path, echo: bool):
        self.file = open(path, 'w', encoding='utf-8')
        self.echo = echo
        self._buf = ''
        self.last_output = time.monotonic()

    def write(self, text: str):
        self.last_output = time.monotonic()
        self.file.write(text)
        self._buf += text
        *lines, self._buf = self._buf.split('\n')
        for line in lines:
            if self.echo and (line.startswith('[task]') or line.startswith('[launch]')):
                print(line, file=sys.stderr)

    def flush(self):
        self.file.flush()

    def close(self):
        self.file.close()


def ensure_database(path: pathlib.Path, rebuild: bool = True, workers: int = 2,
                    max_candidates: int = DEMO_DB_CANDIDATES, engine: str = 'pybullet',
                    objects=None) -> dict:
    """Check the demo's grasp database (trials on ``engine``) of ``objects`` (ids or files; default the
    demo's five) against the current provenance; rebuild it when not fresh.

    Returns {'path', 'fresh' (before any rebuild), 'problems', 'rebuilt', 'build_s'}. With rebuild
    False a stale database is reported, not touched. The build is the project's own
    (database.builder.build, deterministic: the same code gives the same rows)."""
    from softhand_planner.database.builder import TrialConfig, build, expected_provenance
    from softhand_planner.database.cli import DEMO_OBJECTS
    from softhand_planner.database.grasp_db import GraspDB, GraspDBError, check_provenance
    from softhand_sim.engine import stdout_to_stderr

    objects = list(DEMO_OBJECTS if objects is None else objects)
    config = TrialConfig(engine=engine)
    expected = expected_provenance(objects, config=config)
    info = {'path': str(path), 'fresh': False, 'problems': '', 'rebuilt': False, 'build_s': 0.0}
    if path.exists():
        try:
            with GraspDB(path, readonly=True) as db:
                rep = check_provenance(db, expected)
            info['fresh'], info['problems'] = rep.fresh, ('' if rep.fresh else rep.summary())
        except GraspDBError as e:
            info['problems'] = f'unusable: {e}'
    else:
        info['problems'] = 'missing'
    if info['fresh'] or not rebuild:
        return info
    print(f'softhand demo: grasp database {path} not fresh ({info["problems"]}): rebuilding it '
          f'({len(objects)} objects x {max_candidates} candidates, {workers} workers)', file=sys.stderr)
    path.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    with stdout_to_stderr():   # the builder's progress bar and pybullet's banner stay off stdout
        build(path, objects, config=config, workers=workers, max_candidates=max_candidates,
              progress=True)
        with GraspDB(path) as db:
            db.prune_stale()
            rep = check_provenance(db, expected)
    info['rebuilt'], info['build_s'] = True, round(time.monotonic() - t0, 1)
    if not rep.fresh:
        raise RuntimeError(f'the rebuilt grasp database {path} is still not fresh: {rep.summary()}')
    print(f'softhand demo: grasp database rebuilt in {info["build_s"]:.0f} s', file=sys.stderr)
    return info


def run_shelf(seed: int, out_dir: pathlib.Path, stall_timeout: float, max_attempts: int = 3,
              echo: bool = True, resolve=find_executable, grasp_db: pathlib.Path | None = None,
              record: pathlib.Path | None = None, extra_args=(),
              object_dirs=(), profile_name: str = 'shelf') -> tuple[int, dict | None, float]:
    """Run the shelf profile (or ``profile_name``'s) once; (launch status, the task's summary or None, wall
    seconds). The run is stopped only when its nodes print nothing for stall_timeout wall seconds
    (hung: the task logs every transition and rehearsal), never for taking long. record: a bag file
    the whole graph is recorded into (replaced if it exists). extra_args: more launch arguments (e.g.
    objects:=a,b). object_dirs: the folders of object files the planner may read (its object_dirs
    parameter)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    summary_path = out_dir / f'summary_seed{seed}.json'
    if summary_path.exists():
        summary_path.unlink()
    planner = {'grasp_db': str(grasp_db)} if grasp_db else {}
    if object_dirs:
        planner['object_dirs'] = ':'.join(sorted({str(d) for d in object_dirs}))
    extra = {'task': {'summary_path': str(summary_path), 'autostart': 'true'}, 'planner': planner}
    profile = [dataclasses.replace(n, params={**n.params, **extra.get(n.name, {})})
               for n in PROFILES[profile_name]]
    if record is not None:
        record.unlink(missing_ok=True)
        profile = with_recorder(profile, record, RECORD_EXCLUDE)
    tee = _Tee(out_dir / f'launch_seed{seed}.log', echo)
    # a watchdog, not a budget: SIGINT to ourselves when the nodes went silent makes the launcher stop
    # every node (the task writes what it has so far)
    done = threading.Event()

    def watchdog():
        while not done.wait(1.0):
            if time.monotonic() - tee.last_output > stall_timeout:
                print(f'softhand demo: no output from the nodes for {stall_timeout:.0f} s: stopping',
                      file=sys.stderr)
                os.kill(os.getpid(), signal.SIGINT)
                return
    threading.Thread(target=watchdog, daemon=True).start()
    t0 = time.monotonic()
    try:
        rc = launch(profile, [f'seed:={seed}', f'max_attempts:={max_attempts}', *extra_args], resolve=resolve,
                    out=tee)
    finally:
        done.set()
        tee.close()
    wall = time.monotonic() - t0
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else None
    return rc, summary, wall


def chosen_ranks(summary: dict, object_id: str) -> list:
    """The ranks (1 = the planner's best) of the grasps chosen for an object, one per planner reply
    that had one."""
    return [c['rank'] for c in summary.get('choices', []) if c['object'] == object_id and c['rank']]


def table(summary: dict) -> str:
    rows = [('object', 'grasp used', 'rank', 'rehearsed', 'attempts', 'result', 'time (s)')]
    rehearsals = summary.get('rehearsals', [])
    for r in summary['objects']:
        mine = [x for x in rehearsals if x['object'] == r['object']]
        ok = sum(x['outcome'] == 'placed' for x in mine)
        ranks = ','.join(str(k) for k in chosen_ranks(summary, r['object'])) or '-'
        rows.append((r['object'], r['grasp'] or '-', ranks, f'{ok}/{len(mine)} placed' if mine else '-',
                     str(r['attempts']), r['result'], f'{r["time"]:.1f}'))
    widths = [max(len(row[k]) for row in rows) for k in range(len(rows[0]))]
    lines = ['  '.join(c.ljust(w) for c, w in zip(row, widths)) for row in rows]
    lines.insert(1, '  '.join('-' * w for w in widths))
    return '\n'.join(lines)


def render_run(summary: dict, seed: int, out_dir: pathlib.Path, width: int = 320, height: int = 240,
               objects=None, task: DemoTask = TASKS['shelf']):
    """A PNG strip (up to STRIP_FRAMES frames) and a GIF of every snapshot, rendered in our own
    pybullet client: the task's scene of this seed, objects and hand posed as the task saw them."""
    from PIL import Image

    from softhand_sim.engine import physics, render
    from softhand_sim.hand import hand_urdf_path
    from softhand_sim.hand.model import load_hand_model
    from softhand_sim.poses import Pose
    from softhand_sim.world.scenes import build_scene

    snaps = [s for s in summary.get('snapshots', []) if s.get('wrist')]
    if not snaps:
        return None, None
    cid = physics.make_client()
    try:
        scene = build_scene(task.name, objects, seed=seed)
        bodies = scene.spawn(cid)
        ids = {o.id: b for o, b in zip(scene.objects, bodies.object_bodies)}
        model = load_hand_model(hand_urdf_path('softhand'))
        hand = render.PosableHand(cid, model.urdf_path)
        frames = []
        for s in snaps:
            for oid, pose in s['objects'].items():
                if oid in ids:   # the snapshot has the object's frame
                    physics.reset_body_frame(cid, ids[oid], Pose.from_list(pose))
            w = s['wrist']
            hand.pose(w[:3], w[3:], model.free_closure(float(s['synergy'])))
            frames.append(Image.fromarray(render.camera_image(cid, task.eye, task.target, width, height,
                                                              fov=55.0, far=6.0)))
    finally:
        physics.disconnect(cid)
    pick = sorted({round(k * (len(frames) - 1) / max(1, STRIP_FRAMES - 1)) for k in range(STRIP_FRAMES)})
    strip = Image.new('RGB', (width * len(pick), height))
    for k, i in enumerate(pick):
        strip.paste(frames[i], (k * width, 0))
    png = out_dir / f'{_stem(task)}_seed{seed}.png'
    strip.save(png)
    gif = out_dir / f'{_stem(task)}_seed{seed}.gif'
    frames[0].save(gif, save_all=True, append_images=frames[1:], duration=250, loop=0)
    return png, gif


def _stem(task: DemoTask) -> str:
    """File name stem of a run's pictures and bag: demo_seedN (the shelf, as it always was), balls_seedN."""
    return 'demo' if task.name == 'shelf' else task.name


def parse_seeds(text: str) -> list:
    """'1-10' or '1,3,5' or '2' -> sorted unique seeds; ValueError on anything else."""
    seeds = set()
    for part in text.split(','):
        part = part.strip()
        lo, sep, hi = part.partition('-')
        if not lo.isdigit() or (sep and not hi.isdigit()):
            raise ValueError(f'seeds are N, N-M or a comma list of those, got {text!r}')
        a, b = int(lo), int(hi) if sep else int(lo)
        if b < a:
            raise ValueError(f'empty seed range {part!r}')
        seeds.update(range(a, b + 1))
    return sorted(seeds)


def run_one(seed: int, args, out_dir: pathlib.Path, db_path: pathlib.Path, pictures: bool) -> dict:
    """One run of the task; the per-run result dict (as --json prints it)."""
    task = TASKS[args.task]
    t0 = time.monotonic()
    print(f'softhand demo: {task.name} task, seed {seed} (log in {out_dir})', file=sys.stderr)
    bag = out_dir / f'{_stem(task)}_seed{seed}.mcap' if args.record else None
    extra = [f'engine:={args.engine}'] + ([f'objects:={",".join(args.objects)}'] if args.objects else [])
    files = [pathlib.Path(o).parent for o in args.objects or () if os.sep in o]   # the planner reads them
    rc, summary, _ = run_shelf(seed, out_dir, args.stall_timeout, args.max_attempts, grasp_db=db_path,
                               record=bag, extra_args=extra, object_dirs=files, profile_name=task.name)
    bag = str(bag) if bag is not None and bag.exists() else None
    if summary is None:
        msg = f'the task wrote no summary (launch status {rc}); see {out_dir}/launch_seed{seed}.log'
        print(f'softhand demo: {msg}', file=sys.stderr)
        return {'score': 0, 'max_score': 0, 'placed': 0, 'objects': [],
                'wall_s': round(time.monotonic() - t0, 1), 'time': {}, 'ranks': {}, 'seed': seed,
                'state': 'no summary',
                'reason': msg, 'status': rc, 'bag': bag, 'summary': None}
    png = gif = bag_png = None
    if pictures:
        try:
            png, gif = render_run(summary, seed, out_dir, objects=args.objects, task=task)
            if bag is not None:      # the run re-posed from its bag alone, with synergy and palm height
                from softhand_sim.recording.bag_picture import picture

                bag_png = picture(bag, out_dir / f'{_stem(task)}_seed{seed}_bag.png', frames=6)
        except Exception as e:  # pictures are a by-product: report, never lose the result for them
            print(f'softhand demo: could not render pictures: {e}', file=sys.stderr)
    n = len(summary['objects'])
    return {'score': summary['score'], 'max_score': task.points * n, 'placed': summary['placed'],
            'objects': summary['objects'], 'wall_s': round(time.monotonic() - t0, 1),
            'sim_s': summary['sim_time'], 'time': summary.get('time', {}),
            'ranks': {o['object']: chosen_ranks(summary, o['object']) for o in summary['objects']},
            'seed': seed, 'state': summary['state'],
            'reason': summary['reason'], 'status': rc, 'bag': bag, 'png': str(png) if png else None,
            'gif': str(gif) if gif else None, 'bag_png': str(bag_png) if bag_png else None,
            'summary': summary}


def _check_objects(ap, objects, scene: str = 'shelf') -> list:
    """The --objects as the scene will take them (files by absolute path); ap.error names the first
    one that is unknown, missing or broken, before anything is built or started."""
    from softhand_sim.world.scenes import SceneError, build_scene

    out = [str(pathlib.Path(o).resolve()) if os.sep in o or pathlib.Path(o).suffix else o for o in objects]
    for o in out:
        if ',' in o or (os.sep in o and ':' in o):   # the launch list and object_dirs' separators
            ap.error(f'--objects: {o!r}: a comma or colon cannot be passed to the nodes; rename the file')
    if len(set(out)) != len(out):
        ap.error('--objects: each object once')
    try:
        build_scene(scene, out, seed=0)
    except (SceneError, ValueError) as e:
        ap.error(f'--objects: {e}')
    return out


def main(argv=None) -> int:
    # the options, then the run and its report in order: a script's main, read top to bottom
    ap = argparse.ArgumentParser(prog='softhand demo', description='a competition task end to end')
    ap.add_argument('task', nargs='?', choices=sorted(TASKS), default='shelf',
                    help='shelf (task 2, the default) or balls (task 1)')
    ap.add_argument('--json', action='store_true', help='print one JSON object on stdout')
    ap.add_argument('--seed', type=int, default=0, help='object placement seed of the scene (default 0)')
    ap.add_argument('--sweep', metavar='SEEDS', help='run these seeds one after the other (e.g. 1-10) and '
                    'report the placed fraction; no pictures')
    ap.add_argument('--out', default=str(ROOT / 'log' / 'demo'), help='directory for summary, log, pictures')
    ap.add_argument('--stall-timeout', type=float, default=600.0,
                    help='stop a run whose nodes printed nothing for this many wall seconds (hung)')
    ap.add_argument('--max-attempts', type=int, default=3, help='grasps tried per object')
    ap.add_argument('--no-pictures', action='store_true', help='skip the PNG strip and GIF')
    ap.add_argument('--record', dest='record', action='store_true', default=True,
                    help='record the run into OUT/demo_seedN.mcap (the default)')
    ap.add_argument('--no-record', dest='record', action='store_false', help='do not record the run')
    ap.add_argument('--engine', choices=ENGINES, default=DEFAULT_ENGINE,
                    help='physics engine of the simulator, the rehearsals and the grasp labels (default '
                         '%(default)s)')
    ap.add_argument('--objects', nargs='+', metavar='ID_OR_FILE',
                    help='the shelf\'s objects instead of the five: library ids or mesh/URDF files (their '
                         'grasps are labelled into OUT/user_grasps.sqlite unless --db is given); the '
                         'balls\': ball ids or copies such as ball_070#1 (with the shipped sizes\' grasps)')
    ap.add_argument('--max-candidates', type=int,
                    help='candidates simulated per object when a database is built (default: '
                         f'{DEMO_DB_CANDIDATES} for the shelf, {BALLS_DB_CANDIDATES} for the balls)')
    ap.add_argument('--db', help=f'grasp database (default: the shipped {DEMO_DB.name} or {BALLS_DB.name})')
    ap.add_argument('--no-rebuild', action='store_true',
                    help='do not rebuild a stale database (run on it anyway, reporting it)')
    args = ap.parse_args(argv)
    if args.seed < 0:
        ap.error('--seed must be >= 0')
    if not args.stall_timeout > 0:
        ap.error('--stall-timeout must be > 0')
    try:
        seeds = parse_seeds(args.sweep) if args.sweep else [args.seed]
    except ValueError as e:
        ap.error(str(e))
    task = TASKS[args.task]
    if args.max_candidates is None:
        args.max_candidates = task.candidates
    if args.max_candidates < 1:
        ap.error('--max-candidates must be >= 1')
    if args.objects:
        args.objects = _check_objects(ap, args.objects, task.name)
    t0 = time.monotonic()
    from softhand_sim.ros.domain import reserve_ros_domain
    domain = reserve_ros_domain()   # every node process inherits it: no other run hears this one
    print(f'softhand demo: ROS_DOMAIN_ID {domain}', file=sys.stderr)
    out_dir = pathlib.Path(args.out)
    # the shipped database holds every engine's labels of the five; a user's objects get their own
    user_objects = args.objects if task.name == 'shelf' else None   # copies of balls: the shipped sizes
    default_db = out_dir / 'user_grasps.sqlite' if user_objects else task.db
    db_path = pathlib.Path(args.db) if args.db else default_db
    try:
        db = ensure_database(db_path, rebuild=not args.no_rebuild, engine=args.engine,
                             max_candidates=args.max_candidates, objects=user_objects or task.objects())
    except Exception as e:  # noqa: BLE001 -- a failed build is reported, the demo runs without it
        print(f'softhand demo: could not rebuild the grasp database: {e}', file=sys.stderr)
        db = {'path': str(db_path), 'fresh': False, 'problems': str(e), 'rebuilt': False, 'build_s': 0.0}
    runs = [run_one(seed, args, out_dir, db_path, pictures=not (args.no_pictures or args.sweep))
            for seed in seeds]
    wall = round(time.monotonic() - t0, 1)
    if args.sweep:
        placed = sum(r['placed'] for r in runs)
        total = sum(len(r['objects']) for r in runs) or len(task.objects()) * len(runs)
        result = {'seeds': seeds, 'placed': placed, 'objects': total,
                  'placed_fraction': round(placed / total, 3), 'score': sum(r['score'] for r in runs),
                  'wall_s': wall, 'db': db, 'domain': domain,
                  'runs': [{k: v for k, v in r.items() if k != 'summary'} for r in runs]}
        if args.json:
            print(json.dumps(result))
        else:
            print(f'{"seed":>4}  {"score":>5}  {"placed":>6}  {"wall s":>6}  state')
            for r in runs:
                print(f'{r["seed"]:>4}  {r["score"]:>5}  {r["placed"]:>6}  {r["wall_s"]:>6.0f}  '
                      f'{r["state"]}: {r["reason"]}')
            pct = 100 * result['placed_fraction']
            print(f'\n{placed} of {total} objects placed ({pct:.0f} %) over seeds {args.sweep}; '
                  f'{wall:.0f} s wall')
        return 0 if all(r['state'] == 'done' for r in runs) else 1
    r = runs[0]
    result = {**{k: v for k, v in r.items() if k != 'summary'}, 'wall_s': wall, 'db': db, 'domain': domain,
              'engine': args.engine}
    if args.json:
        print(json.dumps(result))
    elif r['summary'] is not None:
        n = len(r['objects'])
        print(table(r['summary']))
        print(f'\nscore {r["score"]} of {task.points * n} ({r["placed"]} of {n} objects in the box), '
              f'task {r["state"]}: {r["reason"]}')
        pics = (f'; pictures: {r["png"]}, {r["gif"]}' if r['png'] else '') + \
            (f'; bag: {r["bag"]}' if r['bag'] else '') + \
            (f' (its picture: {r["bag_png"]})' if r.get('bag_png') else '')
        rebuilt = f' (grasp database rebuilt in {db["build_s"]:.0f} s)' if db['rebuilt'] else ''
        print(f'{wall:.0f} s wall{rebuilt}, {r["sim_s"]:.0f} s sim{pics}')
        tb = r['time']
        if tb:
            print(f'time: planning {tb["planning_wall_s"]:.0f} s; rehearsing {tb["rehearsing_wall_s"]:.0f} s '
                  f'wall for {tb["rehearsal_sim_s"]:.0f} s sim ({tb["rehearsals_run"]} rehearsals, '
                  f'{tb["rehearsal_workers"]} workers); attempts {tb["attempts_wall_s"]:.0f} s wall for '
                  f'{tb["attempts_sim_s"]:.0f} s sim')
    return 0 if r['state'] == 'done' else 1


if __name__ == '__main__':
    sys.exit(main())
