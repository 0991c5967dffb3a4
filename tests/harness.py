"""System-test harness: real node processes, a probe node, bounded waits.

Nodes are started as separate processes from their installed executables (resolved through the ament
index as `ros2 run` does), on the test process's own ROS_DOMAIN_ID (tests/conftest.py reserves it), and
always stopped, SIGINT first, at the end of the test.
"""

from __future__ import annotations

import contextlib
import math
import os
import subprocess
import tempfile
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from softhand_sim.ros.common import ResentCall
from softhand_sim.ros.domain import stop_process
from softhand_sim.ros.interface_spec import LiveNode
from softhand_task.launch.launcher import find_executable

RESEND = 3.0   # s after which an unanswered idempotent call (a read, a pause) is sent again (Probe.call)


class NodeProcess:
    """A node started from its installed executable; its output goes to a log file."""

    def __init__(self, package, executable, *ros_args, params=None, remaps=None, cpus=None):
        """cpus: run pinned to these cores (taskset's list, e.g. '0'), the CPU made scarce."""
        exe = find_executable(package, executable)
        cmd = ['taskset', '-c', str(cpus), str(exe)] if cpus is not None else [str(exe)]
        extra = []
        for k, v in (params or {}).items():
            extra += ['-p', f'{k}:={_param_text(v)}']
        for a, b in (remaps or {}).items():
            extra += ['-r', f'{a}:={b}']
        extra += list(ros_args)
        if extra:
            cmd += ['--ros-args', *extra]
        self.cmd = cmd
        self.log = tempfile.NamedTemporaryFile('w+b', prefix=f'{executable}-', suffix='.log', delete=False)
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env=os.environ.copy())

    def alive(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> str:
        self.log.flush()
        with open(self.log.name, 'rb') as f:
            return f.read().decode(errors='replace')

    def stop(self, timeout=8.0) -> int:
        return stop_process(self.proc, timeout)

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)


def _param_text(v) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, (list, tuple)):
        return '[' + ','.join(_param_text(x) if not isinstance(x, str) else f"'{x}'" for x in v) + ']'
    return str(v)


@contextlib.contextmanager
def running(*args, **kwargs):
    """Context manager around NodeProcess that prints the node's output when the test fails."""
    node = NodeProcess(*args, **kwargs)
    ok = False
    try:
        yield node
        ok = True
    finally:
        node.stop()
        if not ok:
            print(f'--- output of {" ".join(node.cmd)} ---\n{node.output()[-6000:]}')


class Probe:
    """A test-side node with its own executor; every wait is bounded."""

    def __init__(self, name='probe'):
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, seconds: float):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def wait_for(self, predicate, timeout: float, what: str = 'condition'):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            value = predicate()
            if value:
                return value
            self.executor.spin_once(timeout_sec=0.05)
        raise TimeoutError(f'timed out after {timeout:.1f} s waiting for {what}')

    def publish_until(self, pub, msg, predicate, timeout: float, what: str = 'condition',
                      every: float = 0.5):
        """Publish msg every ``every`` s, as a teleop streams its command, until predicate() holds: a
        subscriber that has not yet matched a new publisher drops what it sends first. For commands
        that may arrive twice."""
        sent = [-math.inf]

        def done():
            if predicate():
                return True
            if time.monotonic() - sent[0] >= every:
                pub.publish(msg)
                sent[0] = time.monotonic()
            return False
        return self.wait_for(done, timeout, what)

    def call(self, client, request, timeout: float = 10.0, resend: float | None = None):
        """The reply to one request. resend: s after which an unanswered call is sent again, the
        interval doubling (softhand_sim.ros.common.ResentCall), for calls that may run twice."""
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f'service {client.srv_name} not available after {timeout} s')
        call = ResentCall(client, request, resend)
        self.wait_for(call.done, timeout, f'reply of {client.srv_name}')
        return call.result()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _fq(name: str, ns: str) -> str:
    return name if name.startswith('/') else (ns.rstrip('/') + '/' + name)


def _types(pairs) -> dict:
    return {name: types[0] if len(types) == 1 else ','.join(sorted(types)) for name, types in pairs}


_PARAM_TYPE_NAMES = {1: 'bool', 2: 'integer', 3: 'double', 4: 'string', 5: 'byte_array', 6: 'bool_array',
                     7: 'integer_array', 8: 'double_array', 9: 'string_array'}


def _param_value(v):
    from rcl_interfaces.msg import ParameterType as T
    return {T.PARAMETER_BOOL: lambda: v.bool_value, T.PARAMETER_INTEGER: lambda: v.integer_value,
            T.PARAMETER_DOUBLE: lambda: v.double_value, T.PARAMETER_STRING: lambda: v.string_value,
            T.PARAMETER_BYTE_ARRAY: lambda: list(v.byte_array_value),
            T.PARAMETER_BOOL_ARRAY: lambda: list(v.bool_array_value),
            T.PARAMETER_INTEGER_ARRAY: lambda: list(v.integer_array_value),
            T.PARAMETER_DOUBLE_ARRAY: lambda: list(v.double_array_value),
            T.PARAMETER_STRING_ARRAY: lambda: list(v.string_array_value)}.get(v.type, lambda: None)()


RCLPY_ENDPOINTS = ('/rosout', '/parameter_events')
_PARAMETER_SERVICES = ('/describe_parameters', '/get_parameter_types', '/get_parameters',
                       '/get_type_description', '/list_parameters', '/set_parameters',
                       '/set_parameters_atomically')


def _own_endpoints(snap) -> bool:
    """Whether a snapshot holds an endpoint the node made itself (not rclpy's log, parameter events or
    parameter services)."""
    if snap is None:
        return False
    pubs, subs, srvs = snap
    return (any(name not in RCLPY_ENDPOINTS for name, _ in pubs + subs)
            or any('/' + name.rsplit('/', 1)[-1] not in _PARAMETER_SERVICES for name, _ in srvs))


def live_interface(probe: Probe, node_name: str, namespace: str = '/', settle: float = 2.0,
                   timeout: float = 30.0, own_endpoints: bool = True) -> LiveNode:
    """Read a node's endpoints, their QoS and its parameters from the graph.

    Waits until the node is discovered and its endpoint set has not changed for `settle` seconds, with
    an endpoint of its own among them unless `own_endpoints` is False (a node that makes its endpoints
    later, as a recorder does for the topics it finds: its parameters are read through its parameter
    services, which answer once the node spins, its constructor done).
    """
    n = probe.node

    def snapshot():
        try:
            return tuple(tuple(sorted((a, tuple(b)) for a, b in get(node_name, namespace)))
                         for get in (n.get_publisher_names_and_types_by_node,
                                     n.get_subscriber_names_and_types_by_node,
                                     n.get_service_names_and_types_by_node))
        except Exception:  # the node is not discovered yet
            return None

    probe.wait_for(lambda: (node_name, namespace) in n.get_node_names_and_namespaces(), timeout,
                   f'node {node_name} in the graph')
    last, since = None, time.monotonic()
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        snap = snapshot()
        if snap != last:
            last, since = snap, time.monotonic()
        elif (_own_endpoints(snap) or (snap and not own_endpoints)) and time.monotonic() - since >= settle:
            break   # a node that is still being built (a busy machine) shows rclpy's endpoints only
        probe.spin_for(0.1)
    if last is None:
        raise TimeoutError(f'node {node_name} was seen but its endpoints could not be read in {timeout} s')
    pubs, subs, srvs = last
    live = LiveNode(publishers=_types(pubs), subscriptions=_types(subs), services=_types(srvs))
    for kind, getter, names in (('publishers', n.get_publishers_info_by_topic, live.publishers),
                                ('subscriptions', n.get_subscriptions_info_by_topic, live.subscriptions)):
        for topic in names:
            for info in getter(topic):
                if info.node_name == node_name and info.node_namespace == namespace:
                    q = info.qos_profile
                    live.qos[(kind, topic)] = {
                        'reliability': 'reliable' if q.reliability == ReliabilityPolicy.RELIABLE
                        else 'best_effort',
                        'durability': 'transient_local' if q.durability == DurabilityPolicy.TRANSIENT_LOCAL
                        else 'volatile'}
    live.parameters = _parameters(probe, _fq(node_name, namespace))
    return live


def _parameters(probe: Probe, fq_node: str) -> dict:
    from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters

    lst = probe.call(probe.node.create_client(ListParameters, f'{fq_node}/list_parameters'),
                     ListParameters.Request(), resend=RESEND)
    names = list(lst.result.names)
    if not names:
        return {}
    desc = probe.call(probe.node.create_client(DescribeParameters, f'{fq_node}/describe_parameters'),
                      DescribeParameters.Request(names=names), resend=RESEND)
    vals = probe.call(probe.node.create_client(GetParameters, f'{fq_node}/get_parameters'),
                      GetParameters.Request(names=names), resend=RESEND)
    out = {}
    for d, v in zip(desc.descriptors, vals.values):
        rng = None
        if d.floating_point_range:
            r = d.floating_point_range[0]
            rng = [r.from_value, r.to_value, r.step]
        elif d.integer_range:
            r = d.integer_range[0]
            rng = [r.from_value, r.to_value, r.step]
        out[d.name] = {'type': _PARAM_TYPE_NAMES.get(d.type, f'type{d.type}'), 'read_only': d.read_only,
                       'range': rng, 'default': _param_value(v)}
    return out
