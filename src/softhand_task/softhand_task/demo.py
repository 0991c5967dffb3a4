"""The shelf demo (`./softhand demo`): the competition's task 2 end to end, then a summary and pictures.

Starts the `shelf` profile of softhand_task.launcher (simulator, planner and task as separate
processes on sim time), with the task started at once and writing its summary file; waits until the
task ends (bounded by --timeout), then prints the table (object, grasp used, attempts, result, time)
and the score, and renders a PNG strip and a GIF of the run with its own pybullet camera from the
snapshots the task recorded at every state change (object poses from the simulator's scene, the wrist
pose, the synergy). No rclpy here: the processes talk over ROS, this module only supervises them.

    python -m softhand_task.demo [--json] [--seed N] [--out DIR] [--timeout S]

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

from softhand_task.launcher import PROFILES, find_executable, launch

ROOT = pathlib.Path(os.environ.get('SOFTHAND_ROOT', pathlib.Path.cwd()))
STRIP_FRAMES = 8


class _Tee:
    """The launcher's output: all of it to the log file, the task's lines (and launch's) to stderr."""

    def __init__(self, path: pathlib.Path, echo: bool):
        self.file = open(path, 'w', encoding='utf-8')
        self.echo = echo
        self._buf = ''

    def write(self, text: str):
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


def run_shelf(seed: int, out_dir: pathlib.Path, timeout: float, max_attempts: int = 3,
              echo: bool = True, resolve=find_executable) -> tuple[int, dict | None, float]:
    """Run the shelf profile once; (launch status, the task's summary or None, wall seconds)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    summary_path = out_dir / f'summary_seed{seed}.json'
    if summary_path.exists():
        summary_path.unlink()
    profile = [dataclasses.replace(n, params={**n.params, 'summary_path': str(summary_path),
                                              'autostart': 'true'}) if n.name == 'task' else n
               for n in PROFILES['shelf']]
    tee = _Tee(out_dir / f'launch_seed{seed}.log', echo)
    # bound the whole run: SIGINT to ourselves makes the launcher stop every node (the task writes
    # what it has so far)
    timer = threading.Timer(timeout, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.daemon = True
    t0 = time.monotonic()
    timer.start()
    try:
        rc = launch(profile, [f'seed:={seed}', f'max_attempts:={max_attempts}'], resolve=resolve, out=tee)
    finally:
        timer.cancel()
        tee.close()
    wall = time.monotonic() - t0
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else None
    return rc, summary, wall


def table(summary: dict) -> str:
    rows = [('object', 'grasp used', 'attempts', 'result', 'time (s)')]
    for r in summary['objects']:
        rows.append((r['object'], r['grasp'] or '-', str(r['attempts']), r['result'], f'{r["time"]:.1f}'))
    widths = [max(len(row[k]) for row in rows) for k in range(5)]
    lines = ['  '.join(c.ljust(w) for c, w in zip(row, widths)) for row in rows]
    lines.insert(1, '  '.join('-' * w for w in widths))
    return '\n'.join(lines)


def render_run(summary: dict, seed: int, out_dir: pathlib.Path, width: int = 320, height: int = 240):
    """A PNG strip (up to STRIP_FRAMES frames) and a GIF of every snapshot, rendered in our own
    pybullet client: the shelf scene of this seed, objects and hand posed as the task saw them."""
    import numpy as np
    import pybullet as pb
    from PIL import Image

    from softhand_sim.hand_model import load_hand_model
    from softhand_sim.hands import hand_urdf_path
    from softhand_sim.objects import stdout_to_stderr
    from softhand_sim.scenes import build_scene

    snaps = [s for s in summary.get('snapshots', []) if s.get('wrist')]
    if not snaps:
        return None, None
    with stdout_to_stderr():
        cid = pb.connect(pb.DIRECT)
    try:
        scene = build_scene('shelf', seed=seed)
        bodies = scene.spawn(cid)
        ids = {o.id: b for o, b in zip(scene.objects, bodies.object_bodies)}
        model = load_hand_model(hand_urdf_path('softhand'))
        with stdout_to_stderr():
            hand = pb.loadURDF(str(model.urdf_path), useFixedBase=True, physicsClientId=cid)
        joints = {pb.getJointInfo(hand, j, physicsClientId=cid)[1].decode(): j
                  for j in range(pb.getNumJoints(hand, physicsClientId=cid))}
        view = pb.computeViewMatrix([-0.35, -0.75, 1.35], [0.6, 0.25, 0.45], [0, 0, 1])
        proj = pb.computeProjectionMatrixFOV(55.0, width / height, 0.05, 6.0)
        frames = []
        for s in snaps:
            for oid, pose in s['objects'].items():
                if oid in ids:
                    pb.resetBasePositionAndOrientation(ids[oid], pose[:3], pose[3:], physicsClientId=cid)
            w = s['wrist']
            pb.resetBasePositionAndOrientation(hand, w[:3], w[3:], physicsClientId=cid)
            for name, q in model.free_closure(float(s['synergy'])).items():
                if name in joints:
                    pb.resetJointState(hand, joints[name], float(q), physicsClientId=cid)
            img = pb.getCameraImage(width, height, view, proj, renderer=pb.ER_TINY_RENDERER,
                                    physicsClientId=cid)
            rgb = np.reshape(np.asarray(img[2], dtype=np.uint8), (height, width, 4))[:, :, :3]
            frames.append(Image.fromarray(rgb))
    finally:
        pb.disconnect(cid)
    pick = sorted({round(k * (len(frames) - 1) / max(1, STRIP_FRAMES - 1)) for k in range(STRIP_FRAMES)})
    strip = Image.new('RGB', (width * len(pick), height))
    for k, i in enumerate(pick):
        strip.paste(frames[i], (k * width, 0))
    png = out_dir / f'demo_seed{seed}.png'
    strip.save(png)
    gif = out_dir / f'demo_seed{seed}.gif'
    frames[0].save(gif, save_all=True, append_images=frames[1:], duration=250, loop=0)
    return png, gif


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='softhand demo', description='the shelf task end to end')
    ap.add_argument('--json', action='store_true', help='print one JSON object on stdout')
    ap.add_argument('--seed', type=int, default=0, help='object placement seed of the shelf (default 0)')
    ap.add_argument('--out', default=str(ROOT / 'log' / 'demo'), help='directory for summary, log, pictures')
    ap.add_argument('--timeout', type=float, default=540.0, help='wall seconds before the run is stopped')
    ap.add_argument('--max-attempts', type=int, default=3, help='grasps tried per object')
    ap.add_argument('--no-pictures', action='store_true', help='skip the PNG strip and GIF')
    args = ap.parse_args(argv)
    if args.seed < 0:
        ap.error('--seed must be >= 0')
    if not args.timeout > 0:
        ap.error('--timeout must be > 0')
    out_dir = pathlib.Path(args.out)
    t0 = time.monotonic()
    print(f'softhand demo: shelf task, seed {args.seed} (log in {out_dir})', file=sys.stderr)
    rc, summary, _ = run_shelf(args.seed, out_dir, args.timeout, args.max_attempts)
    if summary is None:
        msg = f'the task wrote no summary (launch status {rc}); see {out_dir}/launch_seed{args.seed}.log'
        print(f'softhand demo: {msg}', file=sys.stderr)
        if args.json:
            wall = round(time.monotonic() - t0, 1)
            print(json.dumps({'score': 0, 'placed': 0, 'objects': [], 'wall_s': wall,
                              'seed': args.seed, 'state': 'no summary', 'reason': msg, 'status': rc}))
        return 1
    png = gif = None
    if not args.no_pictures:
        try:
            png, gif = render_run(summary, args.seed, out_dir)
        except Exception as e:  # pictures are a by-product: report, never lose the result for them
            print(f'softhand demo: could not render pictures: {e}', file=sys.stderr)
    wall = time.monotonic() - t0
    n = len(summary['objects'])
    result = {'score': summary['score'], 'max_score': 5 * n, 'placed': summary['placed'],
              'objects': summary['objects'], 'wall_s': round(wall, 1), 'sim_s': summary['sim_time'],
              'seed': args.seed, 'state': summary['state'], 'reason': summary['reason'], 'status': rc,
              'png': str(png) if png else None, 'gif': str(gif) if gif else None}
    if args.json:
        print(json.dumps(result))
    else:
        print(table(summary))
        print(f'\nscore {summary["score"]} of {5 * n} ({summary["placed"]} of {n} objects in the box), '
              f'task {summary["state"]}: {summary["reason"]}')
        pics = f'; pictures: {png}, {gif}' if png else ''
        print(f'{wall:.0f} s wall, {summary["sim_time"]:.0f} s sim{pics}')
    return 0 if summary['state'] == 'done' else 1


if __name__ == '__main__':
    sys.exit(main())
