"""Recording benchmark: `./softhand bench record --json` (softhand_task.benchmarks.record_bench).

What recording costs the demo, side by side in one run: a lock-step sim_node in the shelf scene (the
demo's simulator: lock-step, headless, camera on while subscribed) driven by a controller in this
process that answers every state as the task does (a step_command with a synergy ramp and a wrist
path, after receiving wrist_pose, object_poses and scene), for windows of --steps control steps, with
and without the recorder of the demo (the whole graph but the camera: softhand_task.launch.demo.
RECORD_EXCLUDE), alternating for --rounds rounds in the same simulator. Lock-step makes a window the
same work whatever the load; the figure is the wall time per window (median per variant), and the
overhead = with / without - 1 (target at most 5 %). Beside it: the recorder's CPU seconds per
control step, the messages it wrote, and the load averages, since the machine is shared. With
--camera a third variant records the camera too.

With --demo, the demo itself side by side: the shelf profile (softhand_task.launch.demo.run_shelf, seed
--seed, the objects of --objects or the demo's five) once without and once with its recorder. Its wall
time is mostly rehearsals, during which the simulator waits; the run must be the same (score,
transitions, choices: lock-step), so the difference is what recording cost it.

    python -m softhand_task.benchmarks.record_bench [--json] [--steps N] [--rounds R] [--camera]
                                                    [--demo [--seed S] [--objects a,b]]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

from softhand_sim.ros.domain import cpu_seconds

TARGET_OVERHEAD = 0.05


def _log(*a):
    print(*a, file=sys.stderr, flush=True)


class Controller:
    """A lock-step controller in this process: answers each state (the wrist pose, published last)
    with a step_command, the synergy closing and opening every 2 s of sim time and the wrist on a
    5 cm circle around its start."""

    def __init__(self):
        import rclpy
        from geometry_msgs.msg import PoseArray, PoseStamped
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from visualization_msgs.msg import MarkerArray

        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = Node('record_bench', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pub = self.node.create_publisher(JointState, 'step_command', reliable)
        self.node.create_subscription(PoseStamped, 'wrist_pose', self._on_state, reliable)
        self.node.create_subscription(PoseArray, 'object_poses', lambda m: None, reliable)
        self.node.create_subscription(MarkerArray, 'scene', lambda m: None, reliable)
        self.start = None
        self.answered = 0
        self._last = -1

    def _on_state(self, msg) -> None:
        from softhand_sim.poses import Pose
        from softhand_sim.ros.common import stamp_ns, step_command

        t = stamp_ns(msg.header.stamp)
        if t <= self._last:
            return
        self._last = t
        p, q = msg.pose.position, msg.pose.orientation
        if self.start is None:
            self.start = ((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))
        s = t * 1e-9
        (x, y, z), quat = self.start
        wrist = Pose((x + 0.05 * (math.cos(s) - 1.0), y + 0.05 * math.sin(s), z), quat)
        synergy = 0.5 - 0.5 * math.cos(math.pi * s / 2.0)
        self.pub.publish(step_command(t, synergy, wrist))
        self.answered += 1

    def run_steps(self, n: int, timeout: float = 600.0) -> float:
        """Answer n more states; the wall seconds they took."""
        goal = self.answered + n
        t0 = time.monotonic()
        while self.answered < goal:
            self.executor.spin_once(timeout_sec=0.1)
            if time.monotonic() - t0 > timeout:
                raise TimeoutError(f'{goal - self.answered} states not answered in {timeout:.0f} s')
        return time.monotonic() - t0

    def subscribed(self, node_name: str, topics) -> bool:
        return all(any(i.node_name == node_name for i in self.node.get_subscriptions_info_by_topic(t))
                   for t in topics)

    def close(self) -> None:
        import rclpy
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _exe(executable: str) -> str:
    from softhand_task.launch.launcher import find_executable
    return str(find_executable('softhand_sim', executable))


def _window(ctl: Controller, steps: int, variant: str, out_dir: pathlib.Path, k: int) -> dict:
    """One window of `steps` control steps, with the variant's recorder running (if any)."""
    from softhand_sim.ros.domain import stop_process
    from softhand_task.launch.demo import RECORD_EXCLUDE

    if variant == 'none':
        wall = ctl.run_steps(steps)
        _log(f'record bench: {variant:>9}: {steps} steps in {wall:.2f} s')
        return {'variant': variant, 'wall_s': round(wall, 3)}
    bag = out_dir / f'{variant}_{k}.mcap'
    exclude = RECORD_EXCLUDE if variant == 'recorder' else '/parameter_events'
    rec = subprocess.Popen([_exe('recorder'), '--ros-args', '-p', f'out:={bag}', '-p', f'exclude:={exclude}'],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    try:
        end = time.monotonic() + 60
        while not ctl.subscribed('recorder', ('/wrist_pose', '/joint_states', '/object_poses', '/scene')):
            ctl.run_steps(1)
            if time.monotonic() > end:
                raise TimeoutError('the recorder did not subscribe in 60 s')
        ctl.run_steps(100)   # its remaining topics (diagnostics, clock) and the latched ones
        cpu0 = cpu_seconds(rec.pid)
        wall = ctl.run_steps(steps)
        cpu = cpu_seconds(rec.pid) - cpu0
    finally:
        stop_process(rec)
    _log(f'record bench: {variant:>9}: {steps} steps in {wall:.2f} s')
    return {'variant': variant, 'wall_s': round(wall, 3), 'recorder_cpu_s': round(cpu, 3),
            **_bag_figures(bag)}


def _bag_figures(bag: pathlib.Path) -> dict:
    from softhand_sim.recording.bag import Bag

    with Bag(bag) as b:
        out = {'bag_messages': sum(c for _, _, c in b.topics.values()), 'bag_topics': len(b.topics)}
    out['bag_mb'] = round(bag.stat().st_size / 1e6, 2)
    bag.unlink()
    return out


def run(steps: int = 1000, rounds: int = 3, camera: bool = False) -> dict:
    from softhand_sim.ros.domain import reserve_ros_domain, stop_process

    reserve_ros_domain()
    load0 = os.getloadavg()
    sim = subprocess.Popen([_exe('sim_node'), '--ros-args', '-p', 'scene:=shelf', '-p', 'lockstep:=true',
                            '-p', 'real_time_factor:=0.0', '-p', 'gui:=false'],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    ctl = Controller()
    variants = ['none', 'recorder'] + (['recorder_all'] if camera else [])
    windows = []
    try:
        ctl.run_steps(200, timeout=120)   # warm-up: discovery, the first contacts
        with tempfile.TemporaryDirectory(prefix='record_bench-') as tmp:
            for k in range(rounds):
                for v in (variants if k % 2 == 0 else variants[::-1]):   # ABBA: drift cancels
                    windows.append(_window(ctl, steps, v, pathlib.Path(tmp), k))
    finally:
        ctl.close()
        stop_process(sim)
    med = {v: statistics.median(w['wall_s'] for w in windows if w['variant'] == v) for v in variants}
    overhead = {v: round(med[v] / med['none'] - 1.0, 4) for v in variants if v != 'none'}
    cpu = {v: round(1e3 / steps * statistics.median(w['recorder_cpu_s'] for w in windows
                                                    if w['variant'] == v), 3)
           for v in variants if v != 'none'}
    return {'steps': steps, 'rounds': rounds, 'median_wall_s': med, 'overhead': overhead,
            'target_overhead': TARGET_OVERHEAD, 'ok': overhead['recorder'] <= TARGET_OVERHEAD,
            'recorder_cpu_ms_per_step': cpu, 'windows': windows, 'cpus': os.cpu_count(),
            'load_start': [round(x, 2) for x in load0], 'load_end': [round(x, 2) for x in os.getloadavg()]}


def run_demo(seed: int = 0, objects: str = '') -> dict:
    """The shelf profile without and with the demo's recorder: walls, overhead, and whether the two
    runs are the same run."""
    from softhand_sim.ros.domain import reserve_ros_domain
    from softhand_task.launch.demo import DEMO_DB, run_shelf

    reserve_ros_domain()
    load0 = os.getloadavg()
    extra = [f'objects:={objects}'] if objects else []
    runs = {}
    with tempfile.TemporaryDirectory(prefix='record_bench_demo-') as tmp:
        for variant in ('none', 'recorder'):
            out = pathlib.Path(tmp) / variant
            bag = out / 'run.mcap' if variant == 'recorder' else None
            rc, summary, wall = run_shelf(seed, out, 600.0, echo=False, grasp_db=DEMO_DB, record=bag,
                                          extra_args=extra)
            runs[variant] = {'status': rc, 'wall_s': round(wall, 1), 'summary': summary}
            if bag is not None and bag.exists():
                runs[variant].update(_bag_figures(bag))
            _log(f'record bench demo: {variant:>9}: {wall:.0f} s, score '
                 f'{summary["score"] if summary else None}')
    a, b = runs['none']['summary'] or {}, runs['recorder']['summary'] or {}
    same = bool(a) and all(a.get(k) == b.get(k) for k in ('score', 'placed', 'transitions', 'choices',
                                                          'sim_time'))
    overhead = round(runs['recorder']['wall_s'] / runs['none']['wall_s'] - 1.0, 4)
    for r in runs.values():
        s = r.pop('summary') or {}
        r.update(score=s.get('score'), placed=s.get('placed'), transitions=len(s.get('transitions', [])),
                 sim_s=s.get('sim_time'))
    return {'seed': seed, 'objects': objects or 'the demo\'s', 'runs': runs, 'overhead': overhead,
            'same_run': same, 'target_overhead': TARGET_OVERHEAD,
            'ok': same and overhead <= TARGET_OVERHEAD, 'cpus': os.cpu_count(),
            'load_start': [round(x, 2) for x in load0], 'load_end': [round(x, 2) for x in os.getloadavg()]}


def _print_windows(result: dict) -> None:
    for v, w in result['median_wall_s'].items():
        extra = '' if v == 'none' else (f'  overhead {100 * result["overhead"][v]:+.1f} %, recorder '
                                        f'{result["recorder_cpu_ms_per_step"][v]:.2f} ms CPU per step')
        print(f'{v:>12}: {result["steps"]} steps in {w:.2f} s (median of {result["rounds"]}){extra}')
    print(f'target: at most {100 * TARGET_OVERHEAD:.0f} %: {"ok" if result["ok"] else "MISSED"}; '
          f'load {result["load_start"]} -> {result["load_end"]} on {result["cpus"]} cores')


def _print_demo(result: dict) -> None:
    for v, r in result['runs'].items():
        print(f'{v:>9}: {r["wall_s"]:.0f} s wall, score {r["score"]}, {r["transitions"]} transitions')
    print(f'overhead {100 * result["overhead"]:+.1f} % (target at most {100 * TARGET_OVERHEAD:.0f} %), '
          f'same run: {result["same_run"]}; load {result["load_start"]} -> {result["load_end"]}')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='softhand bench record', description=__doc__.splitlines()[0])
    ap.add_argument('--json', action='store_true', help='print one JSON object on stdout')
    ap.add_argument('--steps', type=int, default=1000, help='control steps per window (default 1000)')
    ap.add_argument('--rounds', type=int, default=3, help='windows per variant (default 3)')
    ap.add_argument('--camera', action='store_true', help='also a recorder of every topic, the camera too')
    ap.add_argument('--demo', action='store_true', help='the shelf profile once without, once with recording')
    ap.add_argument('--seed', type=int, default=0, help='--demo: the shelf seed (default 0)')
    ap.add_argument('--objects', default='', help="--demo: comma-separated objects (default: the demo's)")
    args = ap.parse_args(argv)
    result = run_demo(args.seed, args.objects) if args.demo else run(args.steps, args.rounds, args.camera)
    if args.json:
        print(json.dumps(result))
    else:
        (_print_demo if args.demo else _print_windows)(result)
    return 0 if result['ok'] else 1


if __name__ == '__main__':
    sys.exit(main())
