"""A picture of a recorded run made from its bag alone: the proof that a bag holds the run.

Frames at evenly spaced sim times re-pose the scene in a pybullet client of our own: the hand from
``joint_states`` (every recorded joint, not a synergy guess) and ``wrist_pose``, the objects from
``object_poses`` named by the ``scene`` markers; the scene and seed come from sim_node's
``/diagnostics``. Beneath the frames, the synergy and the palm height over sim time, and the task's
``state`` changes (log times mapped to sim time through the joint states' stamps).

    ./softhand picture FILE.mcap [--out FILE.png] [--frames N]
"""

from __future__ import annotations

import argparse
import bisect
import pathlib
import sys
from dataclasses import dataclass, field

import numpy as np

from softhand_sim.recording import cdr
from softhand_sim.recording.bag import Bag

FRAME_W, FRAME_H, PLOT_H = 320, 240, 150
CURVE_COLOURS = {'synergy': (200, 60, 40), 'palm height': (40, 90, 190)}


@dataclass
class RecordedRun:
    """What the picture needs of a bag, in sim time (ns)."""
    scene: str = ''
    seed: int = 0
    hand: str = 'softhand'
    synergy_joint: str = ''                         # its joint_states entry is sigma, 0 open .. 1 closed
    joints: list = field(default_factory=list)     # (stamp, {name: position})
    wrist: list = field(default_factory=list)      # (stamp, position, quaternion)
    objects: list = field(default_factory=list)    # (stamp, (n, 7) poses)
    object_ids: list = field(default_factory=list)
    states: list = field(default_factory=list)     # (sim stamp, task state)

    def at(self, series: list, stamp: int):
        """The newest entry of ``series`` stamped at or before ``stamp`` (the first if none)."""
        i = bisect.bisect_right([e[0] for e in series], stamp)
        return series[max(0, i - 1)] if series else None


def read_run(path) -> RecordedRun:
    """The run in a bag: joint states, palm and object poses, the scene's ids, the task's states."""
    run, names = RecordedRun(), cdr.JointStates()
    log_to_sim, raw_states = [], []
    with Bag(path) as bag:
        for topic, msgtype, log_ns, data in bag.messages():
            if topic == '/joint_states':
                stamp, joint_names, q = names(data)
                run.joints.append((stamp, dict(zip(joint_names, q.tolist()))))
                log_to_sim.append((log_ns, stamp))
            elif topic == '/wrist_pose':
                stamp, _, p, quat = cdr.pose_stamped(data)
                run.wrist.append((stamp, p, quat))
            elif topic == '/object_poses':
                stamp, _, poses = cdr.pose_array(data)
                run.objects.append((stamp, poses))
            elif topic == '/scene' and not run.object_ids:
                markers = bag.decode(data, msgtype).markers
                markers = sorted((m for m in markers if m.ns == 'objects' and m.text), key=lambda m: m.id)
                run.object_ids = [m.text for m in markers]
            elif topic == '/diagnostics' and not run.scene:
                _read_diagnostics(run, bag.decode(data, msgtype))
            elif topic == '/state':
                raw_states.append((log_ns, bag.decode(data, msgtype).data))
    from softhand_sim.hand import hand_urdf_path
    from softhand_sim.hand.model import load_hand_model

    run.synergy_joint = load_hand_model(hand_urdf_path(run.hand)).synergy_joint
    if log_to_sim:
        logs, sims = np.array(log_to_sim, dtype=float).T
        run.states = [(int(np.interp(t, logs, sims)), s) for t, s in raw_states]
    return run


def _read_diagnostics(run: RecordedRun, msg) -> None:
    for st in msg.status:
        if st.name.startswith('sim_node'):
            values = {kv.key: kv.value for kv in st.values}
            run.scene, run.seed = values.get('scene', ''), int(values.get('seed', 0) or 0)
            run.hand = st.hardware_id.rsplit('/', 1)[-1] or run.hand


def render_frames(run: RecordedRun, stamps: list) -> list:
    """PIL images of the run at ``stamps`` (ns), rendered in a pybullet client of our own."""
    from PIL import Image

    from softhand_sim.engine import physics, render
    from softhand_sim.hand import hand_urdf_path
    from softhand_sim.poses import Pose
    from softhand_sim.world.scenes import build_scene

    cid = physics.make_client()
    try:
        bodies = {}
        if run.scene:
            scene = build_scene(run.scene, seed=run.seed)
            spawned = scene.spawn(cid)
            bodies = {o.id: b for o, b in zip(scene.objects, spawned.object_bodies)}
        hand = render.PosableHand(cid, hand_urdf_path(run.hand))
        eye, look = _camera(run)
        frames = []
        for t in stamps:
            entry = run.at(run.objects, t)
            if entry is not None and len(entry[1]) == len(run.object_ids):
                for oid, pose in zip(run.object_ids, entry[1]):
                    if oid in bodies:
                        physics.reset_body_frame(cid, bodies[oid], Pose.from_list(pose))
            _, p, quat = run.at(run.wrist, t)
            hand.pose(p, quat, run.at(run.joints, t)[1])
            frames.append(Image.fromarray(render.camera_image(cid, eye, look, FRAME_W, FRAME_H, fov=55.0,
                                                              far=6.0)))
        return frames
    finally:
        physics.disconnect(cid)


def _camera(run: RecordedRun) -> tuple:
    """(eye, look): from the front left and above, far enough to see the palm's path and the objects."""
    pts = [p for _, p, _ in run.wrist]
    if run.objects:
        pts += list(run.objects[0][1][:, :3])
    pts = np.asarray(pts, dtype=float)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    look = 0.5 * (lo + hi)
    reach = max(0.6, float(np.linalg.norm(hi - lo)))
    return look + reach * np.array([-0.35, -0.6, 0.5]), look


def plot(run: RecordedRun, stamps: list, width: int):
    """The synergy and the palm height over sim time, the frames' times marked, the states named."""
    from PIL import Image, ImageDraw

    img = Image.new('RGB', (width, PLOT_H), 'white')
    d = ImageDraw.Draw(img)
    t0, t1 = run.joints[0][0], run.joints[-1][0]
    span = max(1, t1 - t0)
    x_of = lambda t: 40 + (width - 60) * (t - t0) / span  # noqa: E731
    top, bottom = 22, PLOT_H - 22
    z = np.array([p[2] for _, p, _ in run.wrist])
    zlo, zhi = float(z.min()), float(max(z.max(), z.min() + 1e-6))
    curves = {'synergy': [(x_of(t), q.get(run.synergy_joint, 0.0)) for t, q in run.joints[::5]],
              'palm height': [(x_of(t), (p[2] - zlo) / (zhi - zlo)) for t, p, _ in run.wrist[::5]]}
    for name, pts in curves.items():
        d.line([(x, bottom - (bottom - top) * v) for x, v in pts], fill=CURVE_COLOURS[name], width=2)
    for k, t in enumerate(stamps):
        d.line([(x_of(t), top), (x_of(t), bottom)], fill=(150, 150, 150))
        d.text((x_of(t) + 2, top - 2), str(k + 1), fill=(90, 90, 90))
    last_x = -1e9
    for t, state in run.states:
        if x_of(t) - last_x > 60:          # names of states that come close together would overlap
            d.text((x_of(t), bottom + 4), state, fill=(60, 60, 60))
            last_x = x_of(t)
    d.text((4, 4), f'synergy 0..1 (red), palm height {zlo:.2f}..{zhi:.2f} m (blue), sim time '
                   f'{t0 * 1e-9:.1f}..{t1 * 1e-9:.1f} s', fill=(0, 0, 0))
    return img


def picture(bag_path, out_path, frames: int = 5) -> pathlib.Path:
    """The strip of ``frames`` re-posed frames over the plot, written to ``out_path`` (PNG)."""
    from PIL import Image, ImageDraw

    run = read_run(bag_path)
    if not run.joints or not run.wrist:
        raise ValueError(f'{bag_path}: no /joint_states or /wrist_pose recorded: nothing to picture')
    t0, t1 = run.joints[0][0], run.joints[-1][0]
    stamps = [int(t0 + (t1 - t0) * k / max(1, frames - 1)) for k in range(frames)]
    images = render_frames(run, stamps)
    width = FRAME_W * len(images)
    out = Image.new('RGB', (width, FRAME_H + PLOT_H), 'white')
    d = ImageDraw.Draw(out)
    for k, (img, t) in enumerate(zip(images, stamps)):
        out.paste(img, (k * FRAME_W, 0))
        state = run.at(run.states, t)
        label = f'{k + 1}: t = {t * 1e-9:.1f} s' + (f', {state[1][:32]}' if state else '')
        d.text((k * FRAME_W + 6, 6), label, fill=(0, 0, 0))
    out.paste(plot(run, stamps, width), (0, FRAME_H))
    out_path = pathlib.Path(out_path)
    out.save(out_path)
    return out_path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='softhand picture', description=__doc__.split('\n')[0])
    ap.add_argument('bag', help='the .mcap bag')
    ap.add_argument('--out', default='', help='the PNG to write (default: beside the bag, .png)')
    ap.add_argument('--frames', type=int, default=5, help='frames in the strip (1-12)')
    args = ap.parse_args(argv)
    if not 1 <= args.frames <= 12:
        print(f'softhand picture: --frames must be 1 to 12, got {args.frames}', file=sys.stderr)
        return 2
    out = args.out or str(pathlib.Path(args.bag).with_suffix('.png'))
    from rosbags.rosbag2.errors import ReaderError

    try:
        written = picture(args.bag, out, args.frames)
    except (OSError, ValueError, ReaderError) as e:
        print(f'softhand picture: {e}', file=sys.stderr)
        return 2
    print(f'wrote {written}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
