"""Emulator benchmark: speed (free closure, grasp-and-lift), per-step overhead over bare stepping,
a grid of grasp trials (cylinder, box, pybullet mug), free-closure error, the 2016 parameters' check
and hold jitter, on each physics engine side by side in one run.

    python -m softhand_sim.benchmarks.emulator_bench [--json] [--hand softhand] [--skip-grid]
        [--skip-compare] [--repeats N] [--engines pybullet,mujoco]

With --json exactly one JSON object goes to stdout (progress to stderr). Wall-time keys are the issue's
(rtf_grasp, raw_step_us, ...); each has a cpu_* twin measured with time.process_time. `engines` holds
each engine's figures and `rtf_grasp_ratio` (cpu_rtf_grasp_ratio) is MuJoCo's over pybullet's; the
engines' grasp rounds alternate, so a load that drifts on the shared machine hits both alike. The
top-level figures are pybullet's (as before the second engine). `compare` holds pybullet's settings
side by side (solver iterations, base servo, geometry refresh, hand-pair filter) from one run.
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

from softhand_sim.engine import ENGINES, as_world, check_engine, make_world, physics, spawn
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

    def spawn(self, client_id, pose: Pose, friction: float | None = None) -> int:
        mu = self.friction if friction is None else friction
        world = as_world(client_id)
        if self.kind == 'urdf':
            return world.load_urdf_object(self.path, pose, self.mass, (3e-4, 3e-4, 2e-4), mu)
        return world.spawn_primitive(self.kind, self.size, self.mass, pose, mu)


def cylinder(radius: float = 0.03, height: float = 0.12, mass: float = 0.2) -> TrialObject:
    return TrialObject(f'cylinder_{round(radius * 2000)}mm', 'cylinder', (radius, height), mass,
                       bottom=height / 2)


def box(size=(0.05, 0.05, 0.12), mass: float = 0.2) -> TrialObject:
    return TrialObject('box_' + 'x'.join(str(round(s * 1000)) for s in size), 'box', tuple(size), mass,
                       bottom=size[2] / 2)


def pybullet_mug(mass: float = 0.15) -> TrialObject:
    path = os.path.join(spawn.data_path(), 'objects', 'mug.urdf')
    cid = physics.make_client()
    try:
        body = spawn.load_urdf_object(cid, path, Pose())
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


TILTED = Pose((0.0, 0.0, 0.6), (0.2, -0.5, 0.1, 0.84))


def bench_free(hand: str, engine: str = 'pybullet') -> dict:
    """Free closure in the air (palm tilted): real-time factor and the error against q_rest + D sigma."""
    from softhand_sim.emulator.hand_emulator import HandEmulator
    from softhand_sim.hand.model import load_hand_model
    model = load_hand_model(hand)
    world = make_world(engine)
    try:
        em = HandEmulator(world, model, TILTED)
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
        world.close()
    return {'rtf_free': sim / wall, 'cpu_rtf_free': sim / cpu, 'free_closure_error_rad': err}


def bench_2016(engine: str = 'pybullet') -> dict:
    """The 2016 parameters (R E^-1 R^T = 15.93, synergy_reduction 7): at sigma = 1 every flexion joint of
    the free hand settles at 0.439 rad; the largest deviation after 1.5 s."""
    from softhand_sim.emulator.hand_emulator import HandEmulator
    from softhand_sim.hand import softhand, write_urdf
    from softhand_sim.hand.model import load_hand_model
    model = load_hand_model(write_urdf(softhand.generate(softhand.SoftHandParams.original_2016()),
                                       'softhand_2016'))
    world = make_world(engine)
    try:
        em = HandEmulator(world, model, TILTED)
        em.command_synergy(1.0)
        for _ in range(150):
            em.control_step()
        q, _ = em.underactuated_state()
        em.close()
    finally:
        world.close()
    flex = [k for k, n in enumerate(model.underactuated) if 'abd' not in n]
    return {'closure_2016_error_rad': float(np.abs(q[flex] - 0.439).max())}


def _held_trial(world, obj, grasp) -> dict:
    """One trial with a fixed 0.5 s hold: speed (wall and CPU), per-substep cost of bare stepSimulation
    and of the whole emulated substep (the same states, the same run), hold jitter (RMS joint speed of
    the hand while it holds the lifted object, the first 0.1 s of the hold left out)."""
    speeds = []

    def on_step(phase, em):
        if phase == 'hold':
            _, dq = em.underactuated_state()
            speeds.append(dq)
    world.run(obj, grasp)                     # warm-up: spawn and settle the object, caches
    st = world.emulator.step_timing
    before = dict(st)
    c0 = time.process_time()
    r = world.run(obj, grasp, on_step=on_step)
    cpu = time.process_time() - c0
    n = st['steps'] - before['steps']
    per = {k: (st[k] - before[k]) / n * 1e6 for k in ('physics_s', 'total_s', 'total_cpu_s')}
    # the physics step's CPU time: its wall time at the control steps' CPU/wall share (the emulator
    # reads no CPU clock per substep)
    per['physics_cpu_s'] = per['physics_s'] * per['total_cpu_s'] / per['total_s']
    jitter = float(np.sqrt(np.mean(np.square(speeds[10:])))) if len(speeds) > 10 else float('nan')
    return {'rtf': r.sim_time / r.wall_time, 'cpu_rtf': r.sim_time / cpu, 'success': r.success,
            'raw_step_us': per['physics_s'], 'emulated_step_us': per['total_s'],
            'overhead_ratio': per['total_s'] / per['physics_s'], 'cpu_raw_step_us': per['physics_cpu_s'],
            'cpu_emulated_step_us': per['total_cpu_s'],
            'cpu_overhead_ratio': per['total_cpu_s'] / per['physics_cpu_s'], 'hold_jitter_rad_s': jitter,
            'tendon_force': r.tendon_force}


def _held_world(hand: str, **kw):
    from softhand_sim.emulator.grasp_trial import GraspTrialWorld, TrialSettings
    return GraspTrialWorld(hand, settings=TrialSettings(still_time=10.0, hold_time=0.5), **kw)


def bench_grasp(hand: str, engine: str = 'pybullet') -> dict:
    """Grasp-and-lift of the 6 cm cylinder with the default settings; the box hold's jitter beside it
    (the box is where fewer solver iterations first tremble)."""
    with _held_world(hand, engine=engine) as world:
        r = _held_trial(world, cylinder(), side_grasp(0.033, 0.0, toward_fingers=0.04))
        b = _held_trial(world, box(), side_grasp(0.028, 0.0, toward_fingers=0.04))
    return {'rtf_grasp': r['rtf'], 'cpu_rtf_grasp': r['cpu_rtf'], 'grasp_success': r['success'],
            'raw_step_us': r['raw_step_us'], 'emulated_step_us': r['emulated_step_us'],
            'overhead_ratio': r['overhead_ratio'], 'cpu_raw_step_us': r['cpu_raw_step_us'],
            'cpu_emulated_step_us': r['cpu_emulated_step_us'], 'cpu_overhead_ratio': r['cpu_overhead_ratio'],
            'hold_jitter_rad_s': r['hold_jitter_rad_s'], 'hold_jitter_box_rad_s': b['hold_jitter_rad_s'],
            'grasp_tendon_force': r['tendon_force']}


# Settings compared side by side in one run (the same grasps; the first is the default).
VARIANTS = {
    'default': {},
    'solver_iterations_50': {'solver_iterations': 50},
    'base_constraint': {'base_servo': 'constraint'},
    'geometry_refresh_1': {'geometry_refresh': 1},
    'no_hand_pair_filter': {'hand_pair_filter': False},
}


def bench_compare(hand: str, repeats: int = 2) -> dict:
    """Each variant's cylinder grasp-and-lift and box hold, `repeats` rounds (medians); the order is
    reversed every other round, so a load that drifts on the shared machine hits every variant alike."""
    runs = {k: [] for k in VARIANTS}
    for rep in range(repeats):
        order = list(VARIANTS.items())
        for name, kw in (order if rep % 2 == 0 else order[::-1]):
            _log(f'  compare {name} ({rep + 1}/{repeats})')
            with _held_world(hand, **kw) as world:
                c = _held_trial(world, cylinder(), side_grasp(0.033, 0.0, toward_fingers=0.04))
                b = _held_trial(world, box(), side_grasp(0.028, 0.0, toward_fingers=0.04))
            runs[name].append((c, b))
    out = {}
    for name, rs in runs.items():
        med = {k: float(np.median([c[k] for c, _ in rs])) for k in
               ('rtf', 'cpu_rtf', 'cpu_raw_step_us', 'cpu_emulated_step_us', 'cpu_overhead_ratio',
                'hold_jitter_rad_s')}
        out[name] = {'rtf_grasp': med['rtf'], 'cpu_rtf_grasp': med['cpu_rtf'],
                     'cpu_raw_step_us': med['cpu_raw_step_us'],
                     'cpu_emulated_step_us': med['cpu_emulated_step_us'],
                     'cpu_overhead_ratio': med['cpu_overhead_ratio'],
                     'hold_jitter_rad_s': med['hold_jitter_rad_s'],
                     'hold_jitter_box_rad_s': float(np.median([b['hold_jitter_rad_s'] for _, b in rs])),
                     'box_cpu_rtf': float(np.median([b['cpu_rtf'] for _, b in rs])),
                     'held': all(c['success'] and b['success'] for c, b in rs), 'settings': VARIANTS[name]}
    return {'compare': out}


def bench_grid(hand: str, engine: str = 'pybullet') -> dict:
    from softhand_sim.emulator.grasp_trial import GraspTrialWorld
    placements = grid(pybullet_mug())
    rows = []
    t0, c0 = time.perf_counter(), time.process_time()
    sim = 0.0
    with GraspTrialWorld(hand, engine=engine) as world:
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
            'cpu_trials_per_s': len(rows) / cpu, 'rtf_trials': sim / wall, 'cpu_rtf_trials': sim / cpu,
            'grid': rows}


# the targets on wall-time figures; the cpu_* twins are what an otherwise idle core would give
TARGETS = {'rtf_grasp': ('>=', 2.0), 'overhead_ratio': ('<=', 1.25), 'lifts': ('>=', 10),
           'explosions': ('<=', 0), 'free_closure_error_rad': ('<=', 0.02), 'hold_jitter_rad_s': ('<=', 0.1),
           'cpu_rtf_grasp': ('>=', 2.0), 'cpu_overhead_ratio': ('<=', 1.25)}
# the second engine's targets, on every engine, and the speed ratio MuJoCo / pybullet
ENGINE_TARGETS = {'lifts': ('>=', 11), 'explosions': ('<=', 0), 'free_closure_error_rad': ('<=', 0.02),
                  'closure_2016_error_rad': ('<=', 0.02), 'hold_jitter_rad_s': ('<=', 0.1)}
RATIO_TARGETS = {'rtf_grasp_ratio': ('>=', 4.0), 'cpu_rtf_grasp_ratio': ('>=', 4.0)}
GRASP_MEDIAN_KEYS = ('rtf_grasp', 'cpu_rtf_grasp', 'raw_step_us', 'emulated_step_us', 'overhead_ratio',
                     'cpu_raw_step_us', 'cpu_emulated_step_us', 'cpu_overhead_ratio', 'hold_jitter_rad_s',
                     'hold_jitter_box_rad_s', 'grasp_tendon_force')


def _met(values: dict, targets: dict) -> dict:
    return {k: (values[k] >= v if op == '>=' else values[k] <= v) for k, (op, v) in targets.items()
            if k in values}


def bench_engines(hand: str, engines, repeats: int, skip_grid: bool) -> dict:
    """Each engine's free closure, 2016 check and grid, and its cylinder grasp / box hold in `repeats`
    rounds that alternate the engines' order (medians): {engine: figures}."""
    out = {e: {} for e in engines}
    for e in engines:
        _log(f'{e}: free closure, 2016 parameters ...')
        out[e].update(bench_free(hand, e))
        out[e].update(bench_2016(e))
    rounds = {e: [] for e in engines}
    for rep in range(repeats):
        for e in (engines if rep % 2 == 0 else engines[::-1]):
            _log(f'{e}: grasp and lift of a 6 cm cylinder, box hold ({rep + 1}/{repeats}) ...')
            rounds[e].append(bench_grasp(hand, e))
    for e in engines:
        out[e].update({k: float(np.median([r[k] for r in rounds[e]])) for k in GRASP_MEDIAN_KEYS})
        out[e]['grasp_success'] = all(r['grasp_success'] for r in rounds[e])
        if not skip_grid:
            _log(f'{e}: grid of 12 placements ...')
            out[e].update(bench_grid(hand, e))
        out[e]['targets_met'] = _met(out[e], ENGINE_TARGETS)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--json', action='store_true', help='print one JSON object on stdout')
    ap.add_argument('--hand', default='softhand', help='hand name or URDF path (default softhand)')
    ap.add_argument('--skip-grid', action='store_true', help='skip the 12-placement grid')
    ap.add_argument('--skip-compare', action='store_true', help="skip pybullet's side-by-side settings")
    ap.add_argument('--repeats', type=int, default=2,
                    help='grasp rounds per engine and runs per compared variant (median; default 2)')
    ap.add_argument('--engines', default=','.join(ENGINES),
                    help=f'comma-separated engines side by side (default {",".join(ENGINES)})')
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error('--repeats must be >= 1')
    engines = [e.strip() for e in args.engines.split(',') if e.strip()]
    try:
        engines = [check_engine(e) for e in dict.fromkeys(engines)]
    except ValueError as e:
        ap.error(str(e))
    if not engines:
        ap.error('--engines names no engine')
    out = {'hand': args.hand, 'physics_dt': physics.PHYSICS_DT, 'substeps': 10,
           'solver_iterations': physics.SOLVER_ITERATIONS, 'contact_feedback': True, 'base_servo': 'force',
           'cpu_count': os.cpu_count(), 'load_average_start': round(os.getloadavg()[0], 2),
           'engine_list': engines}
    per_engine = bench_engines(args.hand, engines, args.repeats, args.skip_grid)
    if 'pybullet' in per_engine:        # the top-level figures stay pybullet's
        out.update({k: v for k, v in per_engine['pybullet'].items() if k != 'targets_met'})
    out['engines'] = per_engine
    if 'pybullet' in per_engine and 'mujoco' in per_engine:
        pb, mj = per_engine['pybullet'], per_engine['mujoco']
        out['rtf_grasp_ratio'] = mj['rtf_grasp'] / pb['rtf_grasp']
        out['cpu_rtf_grasp_ratio'] = mj['cpu_rtf_grasp'] / pb['cpu_rtf_grasp']
    if not args.skip_compare and 'pybullet' in engines:
        _log('pybullet settings side by side ...')
        out.update(bench_compare(args.hand, args.repeats))
    # wall-time keys are the issue's; cpu_* divide by this process's CPU time (process_time): on this
    # shared 2-core machine the wall figures drop with other people's load, the CPU ones much less
    out['load_average_end'] = round(os.getloadavg()[0], 2)
    out['targets_met'] = {**_met(out, TARGETS), **_met(out, RATIO_TARGETS)}
    if args.json:
        print(json.dumps(out))
    else:
        print(f'{"metric":26s} {"value":>12s}  target')
        for k, v in out.items():
            if k in ('grid', 'targets_met', 'compare', 'engines'):
                continue
            tgt = ' '.join(map(str, TARGETS[k])) if k in TARGETS else ''
            val = f'{v:12.4g}' if isinstance(v, float) else f'{v!s:>12s}'
            ok = '' if k not in out['targets_met'] else ('  ok' if out['targets_met'][k] else '  MISSED')
            print(f'{k:26s} {val}  {tgt}{ok}')
        _print_engines(out)
        if 'compare' in out:
            cols = ('cpu_rtf_grasp', 'rtf_grasp', 'cpu_raw_step_us', 'cpu_emulated_step_us',
                    'cpu_overhead_ratio', 'hold_jitter_rad_s', 'hold_jitter_box_rad_s', 'held')
            print('\nsettings side by side (medians of --repeats runs, cylinder grasp; box hold jitter)')
            print(f'{"variant":22s} ' + ' '.join(f'{c[:14]:>14s}' for c in cols))
            for name, row in out['compare'].items():
                print(f'{name:22s} ' + ' '.join(f'{row[c]:14.4g}' if isinstance(row[c], float)
                                                 else f'{row[c]!s:>14s}' for c in cols))
    return 0


def _print_engines(out: dict) -> None:
    """The engines' figures in columns, each with its targets."""
    engines = out['engines']
    keys = [k for k in next(iter(engines.values())) if k not in ('grid', 'targets_met')]
    print('\nengines side by side' + ''.join(f' {e:>12s}' for e in engines) + '  target')
    for k in keys:
        vals = ''.join(f' {engines[e].get(k, float("nan")):12.4g}' if isinstance(engines[e].get(k), float)
                       else f' {engines[e].get(k)!s:>12s}' for e in engines)
        tgt = ' '.join(map(str, ENGINE_TARGETS[k])) if k in ENGINE_TARGETS else ''
        ok = ''.join('' if k not in engines[e]['targets_met'] else
                     (' ok' if engines[e]['targets_met'][k] else ' MISSED') for e in engines)
        print(f'{k:20s}{vals}  {tgt}{ok}')
    for k in RATIO_TARGETS:
        if k in out:
            print(f'{k:20s} {out[k]:12.4g}  {" ".join(map(str, RATIO_TARGETS[k]))}'
                  f'{" ok" if out["targets_met"][k] else " MISSED"}')


if __name__ == '__main__':
    sys.exit(main())
