"""Hostile input generated from interfaces_doc/: every node's subscriptions, services and parameters.

For every node of interfaces_doc/*.yaml, started from its installed executable (sim_node headless with
the camera off), the cases come from the spec, not from a list written by hand:

- every subscription: for each field of its message type (rosidl's field types, nested messages and
  sequences included) messages with hostile values, one field at a time (NaN, inf, 1e300, huge and
  negative integers, long strings, empty and long sequences, so arrays of mismatched lengths), zero
  and unnormalised quaternions, then a flood of FLOOD_COUNT messages as fast as they can be published;
- every service: a default request and CONCURRENT calls at once, each answered within a bound;
- every parameter: a value of the wrong type, one below and one above its range, NaN for a double,
  and any write to a read-only one: each must be refused; and the same values given at start-up
  (softhand_task.benchmarks.fuzz_startup), each of which must stop the node with one line.

After each subscription's batch (softhand_task.benchmarks.fuzz_outputs): the node's outputs that
published on their own before publish again, none holds a NaN or infinity, and a subscription whose spec
names ``rejections`` had its refused messages counted in /diagnostics. After each node: its process is
alive, its output holds no Python traceback, and it still answers a parameter read.

Then the grasp database CLI meets every kind of bad database file (softhand_task.benchmarks.fuzz_files):
one line and no traceback each, and ``data_lost`` counts the files a command changed.
Last, sim_node's free-running rate under a 2 kHz synergy-command flood is set against its rate under
the same flood on a topic nobody takes, in interleaved pairs of short windows from one flooding
process (``flood_vs_control``, the median of the pairs' ratios, at least FLOOD_TARGET). A refused or
clamped value is the expected outcome; a parameter write that succeeds is listed as accepted (a
finding, not a crash).

    python -m softhand_task.benchmarks.fuzz_bench [--json] [--nodes sim_node,planner_node] [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile
import time
from concurrent.futures import TimeoutError as FutureTimeout

from softhand_task.benchmarks.fuzz_outputs import OutputWatch
from softhand_task.benchmarks.fuzz_startup import fuzz_startup

ROOT = pathlib.Path(__file__).resolve().parents[4]
FLOOD_COUNT = 2000
SETTLE = 2.0         # s of wall time the outputs are watched before the first batch
OUTPUT_PATIENCE = 10  # after a batch, wait while the node publishes this many times its settle output
REJECTION_REPORTS = 5  # fresh /diagnostics within which a batch's rejections must be counted
CONCURRENT = 8
# A node is hung when it neither answers nor gains CPU time for ANSWER_TIMEOUT s: on a starved machine
# it starts and answers slowly, but keeps gaining CPU. HUNG_LIMIT bounds a node that spins without answering.
ANSWER_TIMEOUT = 30.0
HUNG_LIMIT = 240.0
# an unanswered call is sent again after RESEND_AFTER s, then twice that, up to RESENDS times (a new
# client's first reply may be lost: common.ResentCall)
RESEND_AFTER = 5.0
RESENDS = 3
NODE_ARGS = {'sim_node': {'gui': 'false', 'camera_rate': 0.0}}
FLOOD_TARGET = 0.9   # the simulation's rate under a command flood over its rate under the control's
HOSTILE_FLOATS = (math.nan, math.inf, -math.inf, 1e300, -1e300)
HOSTILE_INTS = {'int8': (-128, 127), 'uint8': (0, 255), 'int16': (-2**15, 2**15 - 1),
                'uint16': (0, 2**16 - 1), 'int32': (-2**31, 2**31 - 1), 'uint32': (0, 2**32 - 1),
                'int64': (-2**63, 2**63 - 1), 'uint64': (0, 2**64 - 1)}


def _log(*a):
    print(*a, file=sys.stderr, flush=True)


def _msg_class(type_name: str):
    """'geometry_msgs/msg/Pose' -> the message (or service) class."""
    import importlib

    pkg, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


def hostile_values(field_type: str) -> list:
    """Hostile values for one rosidl field type ('double', 'string', 'sequence<double>', ...)."""
    if field_type in ('double', 'float'):
        return list(HOSTILE_FLOATS)
    if field_type in HOSTILE_INTS:
        return list(HOSTILE_INTS[field_type])
    if field_type.startswith('string'):
        return ['', 'x' * 10000, '../../etc/passwd', 'map']
    if field_type == 'boolean':
        return [True]
    if field_type.startswith('sequence<'):
        inner = field_type[len('sequence<'):-1].split(',')[0]
        if inner in ('double', 'float'):
            return [[], [math.nan] * 3, [1e300] * 1000]
        if inner.startswith('string'):
            return [[], ['', 'x' * 1000]]
        if inner in HOSTILE_INTS:
            return [[], [HOSTILE_INTS[inner][1]] * 100]
        return [[]]
    return []


# whole values of a nested type that no field alone makes hostile: a rotation of no length or of length 2
WHOLE_VALUES = {'Quaternion': (('zero', {'x': 0.0, 'y': 0.0, 'z': 0.0, 'w': 0.0}),
                               ('unnormalised', {'x': 1.0, 'y': 1.0, 'z': 1.0, 'w': 1.0}))}


def hostile_messages(msg_class, prefix: str = '', depth: int = 0):
    """(field path, message) pairs: a default message with one field (nested ones too) made hostile."""
    for label, values in WHOLE_VALUES.get(msg_class.__name__, ()):
        yield f'{prefix.rstrip(".") or "message"}={label}', msg_class(**values)
    fields = msg_class.get_fields_and_field_types()
    for name, ftype in fields.items():
        values = hostile_values(ftype)
        for v in values:
            msg = msg_class()
            try:
                setattr(msg, name, v)
            except (TypeError, ValueError, AssertionError):
                continue          # the message type itself refuses it: nothing reaches the node
            yield f'{prefix}{name}={_short(v)}', msg
        if not values and '/' in ftype and depth < 3 and not ftype.startswith('sequence'):
            inner = _msg_class(ftype.replace('/', '/msg/', 1) if '/msg/' not in ftype else ftype)
            for path, sub in hostile_messages(inner, f'{prefix}{name}.', depth + 1):
                msg = msg_class()
                setattr(msg, name, sub)
                yield path, msg


def _short(v) -> str:
    text = repr(v)
    return text if len(text) < 24 else text[:20] + '...'


def node_command(spec: dict, leave_out: str = '') -> list:
    """The node's installed executable with the suite's parameters (but ``leave_out``, the one a case
    sets), ending in its ``--ros-args`` list."""
    from softhand_task.launch.launcher import find_executable

    params = {k: v for k, v in NODE_ARGS.get(spec['node'], {}).items() if k != leave_out}
    return ([str(find_executable(spec['package'], spec['executable'])), '--ros-args']
            + [a for k, v in params.items() for a in ('-p', f'{k}:={v}')])


class _Node:
    """A node process from its installed executable, its output in a log file."""

    def __init__(self, spec: dict):
        cmd = node_command(spec)
        self.log = tempfile.NamedTemporaryFile('w+b', prefix=f'fuzz-{spec["node"]}-', suffix='.log',
                                               delete=False)
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)

    def output(self) -> str:
        self.log.flush()
        return pathlib.Path(self.log.name).read_text(errors='replace')

    def stop(self) -> None:
        from softhand_sim.ros.domain import stop_process

        stop_process(self.proc)


NODE_ARGS['task_node'] = {'exit_on_finish': 'false'}   # a started task with no simulator fails, and stays


class FuzzRun:
    """The cases of one node's spec against its running process, from a probe node of our own."""

    def __init__(self, spec: dict, pid: int, quick: bool = False):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.spec, self.pid, self.quick = spec, pid, quick
        self.name = spec['node']
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx)
        self.probe = rclpy.create_node(f'fuzz_probe_{self.name}', context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.probe)
        self.outputs = OutputWatch(self.probe, spec, _msg_class)
        self.cases, self.failures, self.accepted, self.rejections = 0, [], [], {}

    def close(self) -> None:
        import rclpy

        self.ex.shutdown()
        self.probe.destroy_node()
        rclpy.try_shutdown(context=self.ctx)

    def _wait(self, pred, timeout: float = ANSWER_TIMEOUT, give_up=None) -> bool:
        """Spin until pred(); False after `timeout` s in which the node gained no CPU time, or once
        give_up() (a bound in the node's own output: a busy node gains CPU time whatever it does)."""
        from softhand_sim.ros.domain import cpu_seconds

        start = last_sign = time.monotonic()
        cpu = cpu_seconds(self.pid)
        while not pred():
            now, used = time.monotonic(), cpu_seconds(self.pid)
            if used > cpu:
                cpu, last_sign = used, now
            if now - last_sign > timeout or now - start > HUNG_LIMIT or (give_up is not None and give_up()):
                return bool(pred())
            self.ex.spin_once(timeout_sec=0.02)
        return True

    def _wait_for_service(self, client) -> bool:
        return self._wait(client.service_is_ready)

    def _answer(self, client, request):
        """The node's answer to one request, or None (no answer from a node gaining no CPU time)."""
        return self._answers(client, [request])[0]

    def _answers(self, client, requests: list) -> list:
        """The answers to requests sent together (None where unanswered); each unanswered one is sent
        again (common.ResentCall), RESEND_AFTER s after it was sent, then twice as long, up to RESENDS
        times."""
        from softhand_sim.ros.common import ResentCall

        calls = [ResentCall(client, r, RESEND_AFTER, RESENDS) for r in requests]
        self._wait(lambda: all([c.done() for c in calls]))   # a list: every call gets its resend
        out = []
        for c in calls:
            try:
                out.append(c.result())
            except FutureTimeout:
                out.append(None)
        return out

    def responsive(self) -> bool:
        """The node answers a parameter read (its executor is not stuck)."""
        from rcl_interfaces.srv import GetParameters

        cli = self.probe.create_client(GetParameters, f'/{self.name}/get_parameters')
        if not self._wait_for_service(cli):
            return False
        names = [p['name'] for p in self.spec['parameters'][:1]] or ['use_sim_time']
        req = GetParameters.Request(names=names)
        return self._answer(cli, req) is not None

    # ---- the three kinds of cases ---------------------------------------------------------------
    def subscriptions(self) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        for sub in self.spec['subscriptions']:
            cls = _msg_class(sub['type'])
            rel = ReliabilityPolicy.BEST_EFFORT if sub['qos']['reliability'] == 'best_effort' \
                else ReliabilityPolicy.RELIABLE
            pub = self.probe.create_publisher(cls, sub['name'], QoSProfile(depth=100, reliability=rel))
            if not self._wait(lambda pub=pub: pub.get_subscription_count() > 0):
                self.failures.append(f'{sub["name"]}: no subscriber matched')
                continue
            msgs = list(hostile_messages(cls))
            sent = msgs[::4] if self.quick else msgs
            flood = msgs[0][1] if msgs else cls()
            rejected = self._rejected(sub)
            for _path, msg in sent:
                pub.publish(msg)
                self.cases += 1
                self.ex.spin_once(timeout_sec=0.002)
            # counted before the flood: a flood may push the hostile messages out of the writer's
            # history (keep-last) before they are delivered
            self._check_rejections(sub, rejected, len(sent))
            for _ in range(FLOOD_COUNT // (10 if self.quick else 1)):
                pub.publish(flood)
            self.cases += 1
            self.after_batch(sub)
            self.probe.destroy_publisher(pub)

    def settle(self) -> None:
        """Spin SETTLE s of wall time so the outputs that publish on their own show themselves."""
        end = time.monotonic() + SETTLE
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.02)
        self.outputs.settled()

    def _rejected(self, sub: dict) -> int | None:
        """The node's count of rejected messages for this subscription (the spec's ``rejections`` key of
        its /diagnostics), read from a status newer than now."""
        key = sub.get('rejections')
        if not key:
            return None
        out = self.outputs
        marks, limit = out.marks(), out.patience(OUTPUT_PATIENCE)
        self._wait(lambda: out.counts['/diagnostics'] > marks['/diagnostics'],
                   give_up=lambda: out.total(out.counts) > limit)
        value = out.diagnostic(key)
        if value is None:     # a spec naming a counter the node does not publish is a finding too
            self.failures.append(f'{sub["name"]}: the node\'s /diagnostics carry no integer {key!r}')
        return value

    def _check_rejections(self, sub: dict, before: int | None, sent: int) -> None:
        """The node's rejection counter rose for the batch: at least one (every batch holds a
        non-finite value), at most what was sent; waited for through at most REJECTION_REPORTS fresh
        /diagnostics."""
        if before is None:
            return
        key, out = sub['rejections'], self.outputs
        marks = out.marks()
        reports = lambda: out.counts['/diagnostics'] - marks['/diagnostics']  # noqa: E731
        self._wait(lambda: reports() > 0 and (out.diagnostic(key) or 0) > before,
                   give_up=lambda: reports() > REJECTION_REPORTS)
        counted = (out.diagnostic(key) or 0) - before
        self.rejections[sub['name']] = counted
        if not 0 < counted <= sent:
            self.failures.append(f'{sub["name"]}: {counted} rejections counted in /diagnostics {key} '
                                 f'for {sent} hostile messages')

    def after_batch(self, sub: dict) -> None:
        """After one subscription's batch and flood: the outputs that published on their own publish
        again (waited for while the node publishes up to OUTPUT_PATIENCE times what it did as it
        settled) and none holds a non-finite number."""
        out = self.outputs
        marks, limit = out.marks(), out.patience(OUTPUT_PATIENCE)
        if not self._wait(lambda: out.published_since(marks), give_up=lambda: out.total(out.counts) > limit):
            self.failures.append(f'{sub["name"]}: {", ".join(out.silent_since(marks))} stopped '
                                 'publishing after the batch')
        for bad in out.nonfinite():
            self.failures.append(f'{sub["name"]}: a non-finite output after the batch, {bad}')

    def services(self) -> None:
        for srv in self.spec['services']:
            cls = _msg_class(srv['type'])
            cli = self.probe.create_client(cls, srv['name'])
            if not self._wait_for_service(cli):
                self.failures.append(f'{srv["name"]}: service not available')
                continue
            answers = self._answers(cli, [cls.Request() for _ in range(CONCURRENT)])
            self.cases += CONCURRENT
            if None in answers:
                self.failures.append(f'{srv["name"]}: {answers.count(None)} of {CONCURRENT} '
                                     'concurrent calls unanswered by a node gaining no CPU time')

    def parameters(self) -> None:
        from rcl_interfaces.srv import SetParameters

        cli = self.probe.create_client(SetParameters, f'/{self.name}/set_parameters')
        if not self._wait_for_service(cli):
            self.failures.append('set_parameters not available')
            return
        for p in self.spec['parameters']:
            for label, value in _hostile_parameter_values(p):
                res = self._answer(cli, SetParameters.Request(parameters=[_param_msg(p['name'], value)]))
                self.cases += 1
                if res is None:
                    self.failures.append(f'parameter {p["name"]} = {label}: no answer')
                elif res.results and res.results[0].successful:
                    self.accepted.append(f'{p["name"]} = {label}')


def _hostile_parameter_values(p: dict) -> list:
    """(label, value) pairs a parameter of this spec entry must refuse."""
    t = p['type']
    out = [('a value of the wrong type', 'wrong' if t != 'string' else 7)]
    rng = p.get('range')
    if rng is not None and t in ('integer', 'double'):
        lo, hi = rng[0], rng[1]
        step = 1 if t == 'integer' else 1e-3 * max(1.0, abs(hi - lo))
        cast = int if t == 'integer' else float
        out += [('below its range', cast(lo - step)), ('above its range', cast(hi + step))]
    if t == 'double' and rng is not None:
        out.append(('NaN', math.nan))
    if p.get('read_only'):
        default = p.get('default')
        if default is not None:
            out.append(('its default, but read-only', default))
    return out


def _param_msg(name: str, value):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue

    v = ParameterValue()
    if isinstance(value, bool):
        v.type, v.bool_value = ParameterType.PARAMETER_BOOL, value
    elif isinstance(value, int):
        v.type, v.integer_value = ParameterType.PARAMETER_INTEGER, value
    elif isinstance(value, float):
        v.type, v.double_value = ParameterType.PARAMETER_DOUBLE, value
    elif isinstance(value, str):
        v.type, v.string_value = ParameterType.PARAMETER_STRING, value
    elif isinstance(value, list) and all(isinstance(x, str) for x in value):
        v.type, v.string_array_value = ParameterType.PARAMETER_STRING_ARRAY, value
    elif isinstance(value, list) and all(isinstance(x, int) and not isinstance(x, bool) for x in value):
        v.type, v.integer_array_value = ParameterType.PARAMETER_INTEGER_ARRAY, value
    else:
        v.type, v.double_array_value = ParameterType.PARAMETER_DOUBLE_ARRAY, [float(x) for x in value]
    return Parameter(name=name, value=v)


def fuzz_node(spec: dict, quick: bool = False) -> dict:
    """Every case of one node's spec; the node's verdict."""
    node = _Node(spec)
    run = FuzzRun(spec, node.proc.pid, quick)
    t0 = time.monotonic()
    try:
        ready = run.responsive()
        if not ready:
            run.failures.append('no answer to a parameter read after start-up')
        else:
            run.settle()
            run.subscriptions()
            run.services()
            run.parameters()
        alive = node.proc.poll() is None
        answers = alive and run.responsive()
    finally:
        run.close()
        node.stop()
    out = node.output()
    tracebacks = out.count('Traceback')
    ok = ready and alive and answers and not tracebacks and not run.failures
    return {'node': spec['node'], 'ok': ok, 'cases': run.cases, 'alive': alive, 'answers': answers,
            'crashes': int(not alive) + tracebacks, 'hangs': int(alive and not answers) + len(run.failures),
            'silent_accepts': len(run.accepted), 'periodic_outputs': sorted(run.outputs.periodic),
            'rejections_counted': run.rejections,
            'tracebacks': tracebacks, 'failures': run.failures, 'accepted': run.accepted,
            'seconds': round(time.monotonic() - t0, 1),
            'traceback_tail': out[out.rfind('Traceback'):][:1500] if tracebacks else '',
            'output_tail': '' if ok else out[-800:]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='softhand bench fuzz', description=__doc__.split('\n')[0])
    ap.add_argument('--json', action='store_true', help='one JSON object on stdout')
    ap.add_argument('--nodes', default='', help='comma-separated node names (default: every spec)')
    ap.add_argument('--quick', action='store_true', help='a quarter of the messages, a tenth of the flood, '
                    'two start-up cases a node')
    ap.add_argument('--no-startup', action='store_true', help='skip the start-up cases (a start per case)')
    ap.add_argument('--no-files', action='store_true', help='skip the grasp database file cases')
    ap.add_argument('--no-flood', action='store_true', help='skip the flood-against-control rate windows')
    args = ap.parse_args(argv)
    from softhand_sim.ros.domain import reserve_ros_domain
    from softhand_sim.ros.interface_spec import load_spec

    if 'ROS_DOMAIN_ID' not in os.environ:
        reserve_ros_domain()
    specs = load_spec(ROOT / 'interfaces_doc')
    names = [n.strip() for n in args.nodes.split(',') if n.strip()] or sorted(specs)
    unknown = [n for n in names if n not in specs]
    if unknown:
        print(f'softhand bench fuzz: no spec for {unknown}; specs: {", ".join(sorted(specs))}',
              file=sys.stderr)
        return 2
    results = []
    for n in names:
        _log(f'fuzz: {n} ...')
        r = fuzz_node(specs[n], args.quick)
        if not args.no_startup:
            start = fuzz_startup(specs[n], args.quick)
            r.update(start)
            r['cases'] += start['startup_cases']
            r['crashes'] += len(start['startup_crashes'])
            r['silent_accepts'] += len(start['startup_accepted'])
            r['accepted'] += start['startup_accepted']
            r['ok'] = r['ok'] and not start['startup_crashes'] and not start['startup_accepted']
        results.append(r)
        _log(f'fuzz: {n}: {"ok" if r["ok"] else "FAILED"}, {r["cases"]} cases, {len(r["accepted"])} '
             f'accepted, {r["seconds"] + r.get("startup_seconds", 0.0):.1f} s')
    summary = {'cases': sum(r['cases'] for r in results),
               **{k: sum(r[k] for r in results) for k in ('crashes', 'hangs', 'silent_accepts')},
               'data_lost': 0, 'all_ok': all(r['ok'] for r in results), 'nodes': results}
    if not args.no_files:
        from softhand_task.benchmarks.fuzz_files import fuzz_files
        from softhand_task.launch.demo import DEMO_DB

        _log('fuzz: grasp database files ...')
        files = fuzz_files(DEMO_DB, args.quick)
        summary['cases'] += files['file_cases']
        summary['crashes'] += files['file_crashes']
        summary['hangs'] += files['file_hangs']
        summary['silent_accepts'] += files['file_accepts']
        summary['data_lost'] = files['data_lost']
        summary['all_ok'] = summary['all_ok'] and not files['file_failures']
        summary['files'] = files
    if not args.no_flood:
        from softhand_sim.benchmarks.teleop_bench import flood_cost

        _log('fuzz: sim_node under a 2 kHz flood against the same flood on a topic nobody takes ...')
        summary['flood'] = flood_cost()
        ratio = summary['flood']['flood_vs_control']
        summary['all_ok'] = summary['all_ok'] and ratio is not None and ratio >= FLOOD_TARGET
    if args.json:
        print(json.dumps(summary))
    else:
        for r in results:
            print(f'{r["node"]:16s} {"ok" if r["ok"] else "FAILED":7s} {r["cases"]:6d} cases  '
                  f'accepted: {", ".join(r["accepted"]) or "none"}  {"; ".join(r["failures"])}')
        if 'files' in summary:
            f = summary['files']
            print(f'{"grasp_db files":16s} {"ok" if not f["file_failures"] else "FAILED":7s} '
                  f'{f["file_cases"]:6d} cases  data lost: {f["data_lost"]}  '
                  + '; '.join(f'{c["command"]} {c["file"]}: {c["verdict"]}' for c in f['file_failures']))
        if 'flood' in summary:
            f = summary['flood']
            print(f'{"2 kHz flood":16s} rate {f["rtf_flooded"]:.3f} against {f["rtf_control"]:.3f} on the '
                  f'control topic ({f["flood_vs_control"]:.3f}, target at least {FLOOD_TARGET}); quiet '
                  f'{f["rtf_quiet"]:.3f}')
            print(f'{"":16s} its CPU per sim second {f["cpu_per_sim_s_flooded"]:.3f} against '
                  f'{f["cpu_per_sim_s_control"]:.3f} ({f["cpu_control_vs_flood"]:.3f})')
    return 0 if summary['all_ok'] else 1


if __name__ == '__main__':
    sys.exit(main())
