"""Fault benchmark: `./softhand bench faults --json` (softhand_task.benchmarks.fault_bench).

Kills a node of the shelf graph (SIGKILL: no goodbye) at a point of a run, optionally starts it again,
and judges what the task does: it either resumes (finishes done, placing objects after the kill) or
stops with a reason naming the lost peer, and never hangs. The graph is the shelf profile's
(softhand_task.launch.launcher.PROFILES['shelf']) on the two-object scene of the system tests,
lock-step or free-running; each case runs in its own ROS domain.

A case is (node, point, restart, mode): node sim, planner or task; point the task state at which the
kill comes (select: while it waits for a plan and its rehearsals; withdrawing: the object in the
hand); restart or not; lockstep or free (sim_node in real time). A resumed task placed objects after
the kill; a stopped one ended (failed, or done with nothing placed) with a reason. A hang is
HANG_AFTER s of wall time with no sign of progress from the graph (neither a state change nor the sim
clock advancing): the task's own bounds (sim_timeout, planner_timeout x tries) are far shorter, so
only a task that waits for ever reaches it. A traceback in any node's output is a crash. `ok` when
every case resumed or stopped.

    python -m softhand_task.benchmarks.fault_bench [--json] [--nodes sim,planner,task]
        [--points select,withdrawing] [--modes lockstep,free] [--restart both|yes|no]
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import pathlib
import signal
import subprocess
import sys
import tempfile
import time

from softhand_sim.ros.domain import reserve_ros_domain, stop_process

SCENE_OBJECTS = 'large_clamp,soap_bar'
SEED = 1
HANG_AFTER = 300.0          # s of wall time without progress from the graph: a hang
TASK = {'planner_timeout': 10.0, 'planner_retries': 2, 'sim_timeout': 15.0, 'max_attempts': 5}
NODES = ('sim', 'planner', 'task')
POINTS = ('select', 'withdrawing')
MODES = ('lockstep', 'free')


def _log(*a):
    print(*a, file=sys.stderr, flush=True)


class Graph:
    """The shelf profile's three nodes as processes, each with its log file; ``kill`` and ``restart``
    one of them."""

    def __init__(self, folder: pathlib.Path, mode: str, summary: pathlib.Path):
        from softhand_task.launch.demo import DEMO_DB
        from softhand_task.launch.launcher import PROFILES, find_executable

        lock = 'true' if mode == 'lockstep' else 'false'
        overrides = {'sim': {'seed': SEED, 'objects': SCENE_OBJECTS, 'lockstep': lock,
                             'real_time_factor': 0.0 if mode == 'lockstep' else 1.0},
                     'planner': {'seed': SEED, 'grasp_db': str(DEMO_DB)},
                     'task': {'seed': SEED, 'autostart': 'true', 'lockstep': lock,
                              'max_attempts': TASK['max_attempts']}}
        extra = {'sim': {'camera_rate': 0.0, 'gui': 'false'},
                 'task': {**{k: v for k, v in TASK.items() if k != 'max_attempts'},
                          'summary_path': str(summary), 'exit_on_finish': 'true'}}
        self.folder, self.cmds, self.procs, self.logs = folder, {}, {}, {}
        for node in PROFILES['shelf']:
            cmd = node.command(find_executable(node.package, node.executable), overrides.get(node.name, {}))
            self.cmds[node.name] = cmd + [a for k, v in extra.get(node.name, {}).items()
                                          for a in ('-p', f'{k}:={v}')]
        for name in self.cmds:
            self.start(name)

    def start(self, name: str) -> None:
        n = len(self.logs.get(name, []))
        log = self.folder / f'{name}{"" if n == 0 else f"_{n}"}.log'
        self.logs.setdefault(name, []).append(log)
        self.procs[name] = subprocess.Popen(self.cmds[name], stdout=log.open('wb'), stderr=subprocess.STDOUT,
                                            stdin=subprocess.DEVNULL, start_new_session=True)

    def kill(self, name: str) -> None:
        """SIGKILL to the node's process group (a task's rehearsal workers die with it)."""
        p = self.procs[name]
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        p.wait(10)

    def tail(self, name: str, chars: int = 1500) -> str:
        return self.logs[name][-1].read_text(errors='replace')[-chars:]

    def tracebacks(self) -> list:
        return [f'{log.name}: {log.read_text(errors="replace")[-1500:]}'
                for logs in self.logs.values() for log in logs
                if 'Traceback' in log.read_text(errors='replace')]

    def stop(self) -> None:
        for p in self.procs.values():
            stop_process(p)


class Watch:
    """The task's state and the sim clock seen from a probe node; the last wall time either moved."""

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import String

        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=int(os.environ['ROS_DOMAIN_ID']))
        self.node = rclpy.create_node('fault_probe', context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.states, self.clock_ns, self.progress = [], 0, time.monotonic()
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.node.create_subscription(String, '/state', self._on_state, latched)
        self.node.create_subscription(Clock, '/clock', self._on_clock,
                                      QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))

    def _on_state(self, msg) -> None:
        self.states.append(msg.data)
        self.progress = time.monotonic()

    def _on_clock(self, msg) -> None:
        ns = msg.clock.sec * 10**9 + msg.clock.nanosec
        if ns != self.clock_ns:
            self.clock_ns, self.progress = ns, time.monotonic()

    def until(self, pred) -> bool:
        """Spin until pred(); False after HANG_AFTER s without progress."""
        self.progress = time.monotonic()
        while not pred():
            if time.monotonic() - self.progress > HANG_AFTER:
                return False
            self.ex.spin_once(timeout_sec=0.05)
        return True

    def close(self) -> None:
        import rclpy

        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def run_case(node: str, point: str, restart: bool, mode: str) -> dict:
    """One case in a fresh ROS domain: the verdict and what it rests on."""
    reserve_ros_domain()
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix=f'fault-{node}-{point}-') as tmp:
        folder = pathlib.Path(tmp)
        summary = folder / 'summary.json'
        watch, graph = Watch(), Graph(folder, mode, summary)
        out = {'node': node, 'point': point, 'restart': restart, 'mode': mode}
        try:
            reached = watch.until(lambda: any(s.startswith(point) for s in watch.states)
                                  or graph.procs['task'].poll() is not None)
            if not reached or graph.procs['task'].poll() is not None:
                out.update(verdict='not reached', reason=(watch.states or ['no state'])[-1],
                           task_log=graph.tail('task'))
                return out
            graph.kill(node)
            kill_at = len(watch.states)
            if restart:
                graph.start(node)
            if node == 'task' and not restart:   # nobody is left to report: the peers must wait for one
                end = time.monotonic() + 3.0
                while time.monotonic() < end:
                    watch.ex.spin_once(timeout_sec=0.05)
                dead = [n for n in ('sim', 'planner') if graph.procs[n].poll() is not None]
                crashes = graph.tracebacks()
                out.update(verdict='crash' if dead or crashes else 'stopped',
                           reason=f'{", ".join(dead)} exited' if dead else
                           'the task is gone; the simulator and the planner wait for one',
                           **({'traceback': crashes[0]} if crashes else {}))
                return out

            def task():   # a restarted task is another process
                return graph.procs['task']
            ended = watch.until(lambda: task().poll() is not None)
            out['after_kill'] = watch.states[kill_at:][-6:]
            if not ended:
                out.update(verdict='hang', reason=f'no progress for {HANG_AFTER:.0f} s in '
                                                  f'{(watch.states or ["no state"])[-1]}')
                return out
            s = json.loads(summary.read_text()) if summary.exists() else {}
            out.update(status=task().returncode, state=s.get('state'), reason=s.get('reason', ''),
                       score=s.get('score'), placed=s.get('placed'))
            crashes = graph.tracebacks()
            if crashes:
                out.update(verdict='crash', traceback=crashes[0])
            elif s.get('state') == 'done' and task().returncode == 0 and s.get('placed'):
                out['verdict'] = 'resumed'
            elif s.get('state') in ('done', 'failed') and task().returncode in (0, 1) and s.get('reason'):
                out['verdict'] = 'stopped'
            else:
                out['verdict'] = 'unclear'
        finally:
            graph.stop()
            watch.close()
            out['wall_s'] = round(time.monotonic() - t0, 1)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='softhand bench faults', description=__doc__.splitlines()[0])
    ap.add_argument('--json', action='store_true', help='one JSON object on stdout')
    ap.add_argument('--nodes', default=','.join(NODES), help=f'nodes to kill (default {",".join(NODES)})')
    ap.add_argument('--points', default=','.join(POINTS), help='task states at which the kill comes')
    ap.add_argument('--modes', default='lockstep', help='lockstep, free or both (default lockstep)')
    ap.add_argument('--restart', default='both', choices=('both', 'yes', 'no'),
                    help='start the killed node again, or not, or both cases (default both)')
    args = ap.parse_args(argv)
    nodes, points = args.nodes.split(','), args.points.split(',')
    modes = list(MODES) if args.modes == 'both' else args.modes.split(',')
    for value, allowed, what in ((nodes, NODES, 'node'), (points, POINTS, 'point'), (modes, MODES, 'mode')):
        bad = [v for v in value if v not in allowed]
        if bad:
            ap.error(f'unknown {what} {", ".join(bad)}; choose from {", ".join(allowed)}')
    restarts = {'both': (False, True), 'yes': (True,), 'no': (False,)}[args.restart]
    cases = []
    load0 = os.getloadavg()
    for mode, node, point, restart in itertools.product(modes, nodes, points, restarts):
        _log(f'fault bench: kill {node} at {point}{" and restart it" if restart else ""} ({mode}) ...')
        r = run_case(node, point, restart, mode)
        _log(f'  -> {r["verdict"]}: {r.get("reason", "")} ({r["wall_s"]} s)')
        cases.append(r)
    verdicts = [c['verdict'] for c in cases]
    result = {'cases': len(cases), 'resumed': verdicts.count('resumed'), 'stopped': verdicts.count('stopped'),
              'hangs': verdicts.count('hang'), 'crashes': verdicts.count('crash'),
              'other': len(cases) - sum(verdicts.count(v) for v in ('resumed', 'stopped', 'hang', 'crash')),
              'ok': all(v in ('resumed', 'stopped') for v in verdicts), 'per_case': cases,
              'load_start': [round(x, 2) for x in load0], 'load_end': [round(x, 2) for x in os.getloadavg()]}
    if args.json:
        print(json.dumps(result))
    else:
        for c in cases:
            print(f'{c["mode"]:8s} kill {c["node"]:7s} at {c["point"]:11s} restart={c["restart"]!s:5s} '
                  f'{c["verdict"]:8s} {c.get("reason", "")[:90]}')
        print(f'{result["resumed"]} resumed, {result["stopped"]} stopped, {result["hangs"]} hangs, '
              f'{result["crashes"]} crashes of {result["cases"]} cases')
    return 0 if result['ok'] else 1


if __name__ == '__main__':
    sys.exit(main())
