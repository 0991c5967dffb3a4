"""Emulator benchmark: speed (free closure, grasp-and-lift), per-step overhead over bare stepping,
a grid of grasp trials (cylinder, box, pybullet mug), free-closure error and hold jitter.

    python -m softhand_sim.benchmarks.emulator_bench [--json] [--hand softhand] [--quick]

With --json exactly one JSON object goes to stdout (progress to stderr).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

from softhand_sim import physics
from softhand_sim.poses import Pose


@dataclass
class TrialObject:
    """A duck-typed trial object (spawn, rest_pose, mass, id) built from pybullet primitives or a URDF;
    its frame is its centre of mass, the rest pose stands it on the z = 0 plane."""

    id: str
    kind: str                 # 'cylinder' | 'box' | 'urdf'
    size: tuple = ()
    mass: float = 0.2
    friction: float = 0.8
    path: str = ''
    bottom: float = 0.0       # rest height of the frame origin above the plane

    def rest_pose(self) -> Pose:
        return Pose((0.0, 0.0, self.bottom))

    def spawn(self, client_id: int, pose: Pose, friction: float | None = None) -> int:
        mu = self.friction if friction is None else friction
        if self.kind == 'urdf':
            return physics.load_urdf_object(client_id, self.path, pose, self.mass, (3e-4, 3e-4, 2e-4), mu)
        return physics.spawn_primitive(client_id, self.kind, self.size, self.mass, pose, mu)


def cylinder(radius: float = 0.03, height: float = 0.12, mass: float = 0.2) -> TrialObject:
    return TrialObject(f'cylinder_{round(radius * 2000)}mm', 'cylinder', (radius, height), mass,
                       bottom=height / 2)


def box(size=(0.05, 0.05, 0.12), mass: float = 0.2) -> TrialObject:
    return TrialObject('box_' + 'x'.join(str(round(s * 1000)) for s in size), 'box', tuple(size), mass,
                       bottom=size[2] / 2)


def pybullet_mug(mass: float = 0.15) -> TrialObject:
    import pybullet_data
    path = os.path.join(pybullet_data.getDataPath(), 'objects', 'mug.urdf')
    cid = physics.make_client()
    try:
        body = physics.load_urdf_object(cid, path, Pose())
        (_, _, zmin), _ = physics.aabb(cid, body)
    finally:
        physics.disconnect(cid)
    return TrialObject('pb_mug', 'urdf', mass=mass, friction=1.0, path=path, bottom=-zmin)


def side_grasp(distance: float, height: float, yaw: float = 0.0, thumb_up: bool = True,
               toward_fingers: float = 0.03) -> Pose:
    """Pose of H in the object frame: palm vertical facing the object's z axis from `distance`, at
    `height` above the centre of mass, approaching from yaw; x_H (across the fingers, thumb side) up;
    the object's axis lies `toward_fingers` from H along y_H (nearer the finger roots)."""
    c, s = math.cos(yaw), math.sin(yaw)
    z_h = np.array([c, s, 0.0])                    # approach: toward the object axis
    x_h = np.array([0.0, 0.0, 1.0 if thumb_up else -1.0])
    y_h = np.cross(z_h, x_h)
    t = np.eye(4)
    t[:3, :3] = np.column_stack([x_h, y_h, z_h])
    t[:3, 3] = -distance * z_h - toward_fingers * y_h + [0.0, 0.0, height]
    return Pose.from_matrix(t)


def grid(mug: TrialObject) -> list:
    """12 placements: 4 side grasps each of a 6 cm cylinder, a 5 x 5 x 12 cm box and the pybullet mug
    (palm distance x how far the object sits toward the finger roots)."""
    out = []
    for obj, dists, height, yaw in ((cylinder(), (0.033, 0.04), 0.0, 0.0), (box(), (0.028, 0.035), 0.0, 0.0),
                                    (mug, (0.044, 0.05), 0.05 - mug.bottom, math.pi / 2)):
        for toward in (0.04, 0.05):
            for d in dists:
                out.append((obj, side_grasp(d, height, yaw=yaw, toward_fingers=toward)))
    return out


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def bench_free(hand: str) -> dict:
    """Free closure in the air (palm tilted): real-time factor and the error against q_rest + D sigma."""
    from softhand_sim.emulator import HandEmulator
    from softhand_sim.hand_model import load_hand_model
    model = load_hand_model(hand)
    cid = physics.make_client()
    try:
        em = HandEmulator(cid, model, Pose((0.0, 0.0, 0.6), (0.2, -0.5, 0.1, 0.84)))
        err, sim, wall, cpu = 0.0, 0.0, 0.0, 0.0
        for sigma in (0.25, 0.5, 1.0):
            em.command_synergy(sigma)
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(120):
                em.control_step()
            wall += time.perf_counter() - t0
            cpu += time.process_time() - c0
            sim += 120 * em.control_dt
            q, _ = em.underactuated_state()
            ref = np.array([model.free_closure(sigma)[n] for n in model.underactuated])
            err = max(err, float(np.abs(q - ref).max()))
        em.close()
    finally:
        physics.disconnect(cid)
    return {'rtf_free': sim / wall, 'rtf_free_cpu': sim / cpu, 'free_closure_error_rad': err}


def bench_grasp(hand: str) -> dict:
    """Grasp-and-lift of the 6 cm cylinder: real-time factor, per-substep cost of bare stepSimulation and
    of the whole emulated substep (measured on the same states in the same run), hold jitter."""
    from softhand_sim.grasp_trial import GraspTrialWorld, TrialSettings
    settings = TrialSettings(still_time=10.0, hold_time=0.5)   # a fixed 0.5 s hold for the jitter
    with GraspTrialWorld(hand, settings=settings) as world:
        obj = cylinder()
        world.run(obj, side_grasp(0.033, 0.0, toward_fingers=0.04))   # warm-up: spawn and settle
        speeds = []

        def on_step(phase, em):
            if phase == 'hold':
                _, dq = em.underactuated_state()
                speeds.append(dq)
        st = world.emulator.step_timing
        before = dict(st)
        c0 = time.process_time()
        r = world.run(obj, side_grasp(0.033, 0.0, toward_fingers=0.04), on_step=on_step)
        cpu = time.process_time() - c0
        steps = st['steps'] - before['steps']
        raw = (st['physics_s'] - before['physics_s']) / steps
        emu = (st['total_s'] - before['total_s']) / steps
    jitter = float(np.sqrt(np.mean(np.square(speeds[10:])))) if len(speeds) > 10 else float('nan')
    return {'rtf_grasp': r.sim_time / r.wall_time, 'rtf_grasp_cpu': r.sim_time / cpu,
            'grasp_success': r.success, 'raw_step_us': raw * 1e6,
            'emulated_step_us': emu * 1e6, 'overhead_ratio': emu / raw, 'hold_jitter_rad_s': jitter,
            'grasp_tendon_force': r.tendon_force}


def bench_grid(hand: str) -> dict:
    from softhand_sim.grasp_trial import GraspTrialWorld
    placements = grid(pybullet_mug())
    rows = []
    t0, c0 = time.perf_counter(), time.process_time()
    sim = 0.0
    with GraspTrialWorld(hand) as world:
        for obj, g in placements:
            r = world.run(obj, g)
            sim += r.sim_time
            rows.append({'object': obj.id, 'success': r.success, 'exploded': r.exploded,
                         'object_rise': round(r.object_rise, 4), 'slip': round(r.slip, 4),
                         'contacts': r.contact_count, 'peak_penetration': round(r.peak_penetration, 5),
                         'sim_time': round(r.sim_time, 3), 'wall_time': round(r.wall_time, 3),
                         'reason': r.reason})
            _log(f'  {obj.id:16s} success={r.success!s:5s} rise={r.object_rise:+.3f} '
                 f'wall={r.wall_time:.2f}s {r.reason}')
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {'lifts': sum(r['success'] for r in rows), 'trials': len(rows),
            'explosions': sum(r['exploded'] for r in rows), 'trials_per_s': len(rows) / wall,
            'trials_per_cpu_s': len(rows) / cpu,
            'rtf_trials': sim / wall, 'grid': rows}


TARGETS = {'rtf_grasp': ('>=', 2.0), 'overhead_ratio': ('<=', 1.25), 'lifts': ('>=', 10),
           'explosions': ('<=', 0), 'free_closure_error_rad': ('<=', 0.02), 'hold_jitter_rad_s': ('<=', 0.1)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--json', action='store_true', help='print one JSON object on stdout')
    ap.add_argument('--hand', default='softhand', help='hand name or URDF path (default softhand)')
    ap.add_argument('--skip-grid', action='store_true', help='skip the 12-placement grid')
    args = ap.parse_args(argv)
    out = {'hand': args.hand, 'physics_dt': physics.PHYSICS_DT, 'substeps': 10,
           'solver_iterations': physics.SOLVER_ITERATIONS, 'contact_feedback': True,
           'cpu_count': os.cpu_count(), 'load_average_start': round(os.getloadavg()[0], 2)}
    _log('free closure ...')
    out.update(bench_free(args.hand))
    _log('grasp and lift of a 6 cm cylinder ...')
    out.update(bench_grasp(args.hand))
    if not args.skip_grid:
        _log('grid of 12 placements ...')
        out.update(bench_grid(args.hand))
    # *_cpu figures divide by this process's CPU time: what the run gives on an otherwise idle core
    out['load_average_end'] = round(os.getloadavg()[0], 2)
    out['targets_met'] = {k: (out[k] >= v if op == '>=' else out[k] <= v)
                          for k, (op, v) in TARGETS.items() if k in out}
    if args.json:
        print(json.dumps(out))
    else:
        print(f'{"metric":26s} {"value":>12s}  target')
        for k, v in out.items():
            if k in ('grid', 'targets_met'):
                continue
            tgt = ' '.join(map(str, TARGETS[k])) if k in TARGETS else ''
            val = f'{v:12.4g}' if isinstance(v, float) else f'{v!s:>12s}'
            ok = '' if k not in out['targets_met'] else ('  ok' if out['targets_met'][k] else '  MISSED')
            print(f'{k:26s} {val}  {tgt}{ok}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
