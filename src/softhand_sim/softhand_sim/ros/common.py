"""What every softhand node shares: ``run_node`` (init, spin, a clean stop on Ctrl-C or an external
shutdown), the latched QoS, the parameter descriptor helper, stamp conversions, and the message
conversions more than one node needs.

Jazzy's rclpy.init() returns None (no context manager), so the pattern is written out once here.
"""

from __future__ import annotations

import collections
import sys
import time

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from softhand_sim.poses import Pose, PoseError


def qos_latched(depth: int = 1) -> QoSProfile:
    """Reliable and transient-local: a late subscriber still gets the last message (the hand's
    description, the scene, the task's state)."""
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def descriptor(text: str, lo=None, hi=None, step=None, *, read_only: bool = False,
               integer: bool = False, **extra) -> ParameterDescriptor:
    """A ParameterDescriptor with its description and, given ``lo`` and ``hi``, its range (integer with
    ``integer``, step 1 unless given; else floating point, step 0 = continuous)."""
    d = ParameterDescriptor(description=text, read_only=read_only, **extra)
    if lo is not None:
        if integer:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=int(step or 1))]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                         step=float(step or 0.0))]
    return d


def stamp_msg(ns: int, out=None):
    """Integer nanoseconds -> builtin_interfaces/Time: fills ``out`` (e.g. a header's stamp) or a new
    message, and returns it."""
    if out is None:
        from builtin_interfaces.msg import Time
        out = Time()
    out.sec, out.nanosec = divmod(int(ns), 1_000_000_000)
    return out


def pose_from_msg(p) -> Pose:
    """geometry_msgs/Pose -> Pose (raises PoseError for NaN or a zero quaternion)."""
    return Pose((p.position.x, p.position.y, p.position.z),
                (p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w))


def pose_to_msg(pose: Pose, out=None):
    """Pose -> geometry_msgs/Pose: fills ``out`` (e.g. a stamped message's .pose) or a new message,
    and returns it."""
    if out is None:
        from geometry_msgs.msg import Pose as PoseMsg
        out = PoseMsg()
    out.position.x, out.position.y, out.position.z = (float(x) for x in pose.position)
    out.orientation.x, out.orientation.y, out.orientation.z, out.orientation.w = (
        float(x) for x in pose.quaternion)
    return out


def objects_from_scene(msg, namespace: str = 'objects') -> dict:
    """Object id -> world pose from sim_node's scene markers (visualization_msgs/MarkerArray; namespace
    ``namespace``, the id is the marker's text). Markers with bad poses are skipped."""
    out = {}
    for m in msg.markers:
        if m.ns != namespace or not m.text:
            continue
        try:
            out[m.text] = pose_from_msg(m.pose)
        except PoseError:
            continue
    return out


class PolledGroup(CallbackGroup):
    """A callback group no executor runs: executors leave its subscriptions (and their QoS event
    handlers) out of their wait sets, and the thread that owns them reads them with ``take_latest``.
    sim_node's physics loop takes its commands so, once per control step: an executor wake-up per
    message would take the loop's GIL at flood rates (a 1 kHz flood cut the paced rate to 0.75)."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


def take_all(sub) -> list:
    """Every message waiting on a subscription, oldest first, taken without an executor."""
    out = []
    with sub.handle:
        while True:
            got = sub.handle.take_message(sub.msg_type, sub.raw)
            if got is None:
                return out
            out.append(got[0])


def take_latest(sub):
    """The newest message waiting on a subscription (None if none), taken without an executor."""
    waiting = take_all(sub)
    return waiting[-1] if waiting else None


class ResentCall:
    """A service call sent again while it is unanswered, for calls that may run twice (reads, idempotent
    commands): a new client's first reply is dropped when the server has not matched the client's
    response reader within rmw_fastrtps's 100 ms, as on a starved machine. Sent again ``after`` s
    after each send, the interval doubling, up to ``resends`` times; ``after`` None: sent once.
    The caller spins its executor and polls done()."""

    def __init__(self, client, request, after: float | None = None, resends: int = 3):
        self.client, self.request = client, request
        self.after, self.left = after, resends if after is not None else 0
        self.future, self.sent = client.call_async(request), time.monotonic()

    def done(self) -> bool:
        """True once answered; sends the request again when it is due."""
        if self.future.done():
            return True
        if self.left and time.monotonic() - self.sent > self.after:
            self.client.remove_pending_request(self.future)
            self.future, self.sent = self.client.call_async(self.request), time.monotonic()
            self.after, self.left = 2 * self.after, self.left - 1
        return False

    def result(self):
        """The answer, or None while there is none."""
        return self.future.result() if self.future.done() else None


def stamp_ns(stamp) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class SceneObjects:
    """The objects' world poses as sim_node publishes them: their ids from the ``scene`` markers (the
    marker id k of namespace 'objects' names pose k), their poses from ``object_poses``
    (geometry_msgs/PoseArray, every control step in lock-step: far cheaper to receive than the
    markers). Keeps the newest ``history`` stamped poses for requests about an earlier state."""

    def __init__(self, history: int = 1):
        self.ids: list = []
        self._history = collections.deque(maxlen=max(1, int(history)))   # (stamp ns, id -> Pose)

    def on_scene(self, msg) -> None:
        markers = sorted((m for m in msg.markers if m.ns == 'objects' and m.text), key=lambda m: m.id)
        if markers:
            self.ids = [m.text for m in markers]

    def on_poses(self, msg):
        """(stamp ns, id -> Pose) of an object_poses message, or None while the ids are not known or
        do not match it (a world rebuilt with other objects). Poses that are not valid are left out."""
        if not self.ids or len(msg.poses) != len(self.ids):
            return None
        objs = {}
        for oid, p in zip(self.ids, msg.poses):
            try:
                objs[oid] = pose_from_msg(p)
            except PoseError:
                continue
        entry = (stamp_ns(msg.header.stamp), objs)
        self._history.append(entry)
        return entry

    def at(self, stamp: int = 0) -> dict:
        """The poses stamped at or before ``stamp`` ns (what a request saw), the newest for 0 or a stamp
        older than any kept; {} before any."""
        if not self._history:
            return {}
        if stamp > 0:
            for t, objs in reversed(self._history):
                if t <= stamp:
                    return objs
        return self._history[-1][1]


# sim_node's lock-step command (sensor_msgs/JointState, as joint commands go in ROS simulators): the
# controller's answer to the state stamped t, named entries only (none: hold the last commands)
STEP_SYNERGY = 'synergy'
STEP_WRIST = ('wrist_x', 'wrist_y', 'wrist_z', 'wrist_qx', 'wrist_qy', 'wrist_qz', 'wrist_qw')


def step_command(t_ns: int, synergy: float | None = None, wrist: Pose | None = None):
    """A step_command answering the state stamped t_ns: the synergy and the wrist (base) pose in
    the world, each optional."""
    from sensor_msgs.msg import JointState
    msg = JointState()
    stamp_msg(t_ns, msg.header.stamp)
    msg.header.frame_id = 'world'
    names, values = [], []
    if synergy is not None:
        names.append(STEP_SYNERGY)
        values.append(float(synergy))
    if wrist is not None:
        names += STEP_WRIST
        values += [float(x) for x in (*wrist.position, *wrist.quaternion)]
    msg.name, msg.position = names, values
    return msg


def parse_step_command(msg) -> tuple:
    """(stamp ns, synergy or None, (position, quaternion) or None) of a step_command; ValueError when
    names and positions disagree, a name is unknown, or the wrist pose is incomplete (values are
    checked by the simulator as for the other commands)."""
    names, values = list(msg.name), list(msg.position)
    if len(names) != len(values) or len(set(names)) != len(names):
        raise ValueError(f'step_command: {len(names)} distinct names are needed for {len(values)} positions')
    unknown = set(names) - {STEP_SYNERGY, *STEP_WRIST}
    if unknown:
        raise ValueError(f'step_command: unknown names {sorted(unknown)}; known: {STEP_SYNERGY}, '
                         f'{", ".join(STEP_WRIST)}')
    got = dict(zip(names, values))
    wrist = None
    if any(n in got for n in STEP_WRIST):
        if not all(n in got for n in STEP_WRIST):
            raise ValueError(f'step_command: a wrist pose needs all of {", ".join(STEP_WRIST)}')
        v = [got[n] for n in STEP_WRIST]
        wrist = (v[:3], v[3:])
    return stamp_ns(msg.header.stamp), got.get(STEP_SYNERGY), wrist


def events_executor():
    """rclpy's EventsExecutor where it exists (Jazzy ships it as experimental), else the
    SingleThreadedExecutor. In lock-step every control step brings several messages, and rebuilding
    the SingleThreadedExecutor's wait set for each costs more than the step's physics (figures in
    softhand_task/docs/shelf_timing.md). Only for a node whose endpoints all exist before it spins
    (entities made later go unserved: the recorder's) and whose callbacks all run in the executor
    (not sim_node's polled group)."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:
        return SingleThreadedExecutor()
    return EventsExecutor()


def run_node(node_factory, args=None, close=None, executor_factory=None) -> int:
    """Create the node after rclpy.init(args), spin it until Ctrl-C or shutdown, then clean up.

    close: an optional callable run with the node before it is destroyed (stop threads, save state).
    executor_factory: makes the executor to spin in, after init (default: rclpy's global one).
    A node with an ``exit_status`` attribute ends the spin by setting it (not None); the executor
    spins half a second more so its last (latched) messages reach their subscribers, and that status
    is returned (else 0). A node that cannot be made from its parameters (ValueError or rclpy's
    ParameterException) prints one line to stderr and returns 2.
    """
    rclpy.init(args=args)
    node = None
    status = 0
    try:
        try:
            node = node_factory()
        except (ValueError, ParameterException) as exc:
            # a bad parameter value (out of its range, the wrong type, a name not in its list) is the
            # user's input: one line that names it, not a traceback
            print(f'error: {exc}', file=sys.stderr)
            return 2
        executor = executor_factory() if executor_factory is not None else rclpy.get_global_executor()
        executor.add_node(node)
        while rclpy.ok() and getattr(node, 'exit_status', None) is None:
            executor.spin_once(timeout_sec=0.1)
        status = getattr(node, 'exit_status', None)
        if status is not None:
            end = time.monotonic() + 0.5
            while rclpy.ok() and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except _rclpy.RCLError:
        if rclpy.ok():
            raise
        # a shutdown (the signal handler) between rclpy.ok() and the executor's wait: the same end
    finally:
        if node is not None:
            if close is not None:
                close(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return status or 0
