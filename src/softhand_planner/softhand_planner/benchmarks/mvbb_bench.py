"""MVBB benchmark: decomposition time at 2k/10k/50k points, the sorted sweep against the naive O(n^2)
split search on the same cloud in the same run, and candidates over the object library.

`python -m softhand_planner.benchmarks.mvbb_bench [--json] [--object NAME] [--objects N]`
With --json exactly one JSON object goes to stdout; progress goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from softhand_planner.candidates import mvbb

REPEAT = 7          # timed runs per cloud size below 50k (the best is reported)


def naive_split(local: np.ndarray, min_points: int = 3, min_thickness: float = 0.0):
    """The 2016 reference: every cut recomputes both rectangles from scratch, O(n^2) per face."""
    n = len(local)
    best = None
    for a in range(3):
        order = np.argsort(local[:, a], kind='stable')
        s = local[order]
        for i in range(min_points, n - min_points + 1):
            if s[i, a] <= s[i - 1, a]:
                continue
            left, right = s[:i], s[i:]
            el, er = np.ptp(left, axis=0), np.ptp(right, axis=0)
            if min_thickness > 0 and (el.min() < min_thickness or er.min() < min_thickness):
                continue
            for b in range(3):
                if b == a:
                    continue
                face = np.ptp(s[:, a]) * np.ptp(s[:, b])
                if face <= 0:
                    continue
                cost = (el[a] * el[b] + er[a] * er[b]) / face
                if best is None or cost < best.cost:
                    best = mvbb.Split(float(cost), a, b, i, order)
    return best


def _time(fn, repeat, cpu: list | None = None):
    """Best wall time of ``repeat`` runs (and, into ``cpu``, the best process CPU time: on a shared
    machine the wall time includes waiting for a core, the CPU time does not)."""
    best, best_cpu = float('inf'), float('inf')
    out = None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        best = min(best, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    if cpu is not None:
        cpu.append(best_cpu)
    return best, out


def run(object_name: str = 'power_drill', n_objects: int | None = None) -> dict:
    from softhand_sim.engine import stdout_to_stderr
    from softhand_sim.world.objects import get_object, list_objects

    obj = get_object(object_name)
    res = {'object': object_name}
    for n in (2000, 10000, 50000):
        pts = obj.surface_points(n, seed=0)
        # best of several: the machine is shared, the minimum is the least disturbed run
        cpu: list = []
        dt, boxes = _time(lambda pts=pts: mvbb.decompose(pts), REPEAT if n < 50000 else 2, cpu)
        res[f'ms_{n // 1000}k'] = round(dt * 1e3, 2)
        res[f'cpu_ms_{n // 1000}k'] = round(cpu[0] * 1e3, 2)
        res[f'boxes_{n // 1000}k'] = len(boxes)
        print(f'{n} points: {dt * 1e3:.1f} ms ({cpu[0] * 1e3:.1f} CPU), {len(boxes)} boxes', file=sys.stderr)
    pts = obj.surface_points(2000, seed=0)
    fast_t, fast = _time(lambda: mvbb.decompose(pts), REPEAT)
    naive_t, slow = _time(lambda: mvbb.decompose(pts, split_search=naive_split), 1)
    same = len(fast) == len(slow) and all(np.allclose(a.extents, b.extents) for a, b in zip(fast, slow))
    res.update(ms_2k_naive=round(naive_t * 1e3, 1), speedup_2k=round(naive_t / fast_t, 1),
               naive_same_boxes=bool(same))
    print(f'naive 2k: {naive_t * 1e3:.0f} ms (same boxes: {same})', file=sys.stderr)

    from softhand_planner.candidates import grasp_poses
    from softhand_sim.hand.model import load_hand_model

    with stdout_to_stderr():
        hand = load_hand_model('softhand')
    ids = [i for i in list_objects()][: n_objects or None]
    counts, draws, free = [], 0, 0
    t0 = time.perf_counter()
    for oid in ids:
        st: dict = {}
        with stdout_to_stderr():
            cands = grasp_poses.candidates(get_object(oid), hand, stats=st)
        counts.append(len(cands))
        draws += st.get('draws', 0)
        free += st.get('free_draws', 0)
        print(f'{oid}: {len(cands)} candidates', file=sys.stderr)
    res.update(objects=len(ids), candidates_per_object=round(float(np.mean(counts)), 1),
               objects_with_candidates=int(sum(c > 0 for c in counts)),
               collision_free_fraction=round(free / draws, 3) if draws else None,
               candidates_s_per_object=round((time.perf_counter() - t0) / max(len(ids), 1), 2))
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--json', action='store_true', help='print one JSON object on stdout')
    ap.add_argument('--object', default='power_drill', help='object whose cloud is timed')
    ap.add_argument('--objects', type=int, default=None, help='limit the library pass to N objects')
    args = ap.parse_args(argv)
    res = run(args.object, args.objects)
    if args.json:
        print(json.dumps(res))
    else:
        width = max(len(k) for k in res)
        for k, v in res.items():
            print(f'{k:<{width}}  {v}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
