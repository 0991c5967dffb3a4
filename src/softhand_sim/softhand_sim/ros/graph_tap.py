"""A node's tap on the graph: every topic (or the ones named) taken raw and handed to a sink - a bag
(recorder), a live view (viewer) - with the TF tree of the run computed from the hand's messages.

Messages stay as the wire carried them: raw subscriptions hand over the CDR bytes. Topics are found
by polling the graph, each subscribed with the QoS its publishers offer (latched topics latched), as
ros2 bag record does. From the hand's robot_description, joint_states, wrist_pose, the scene markers
and object_poses the tap also writes /tf_static and /tf (softhand_sim.recording.tf_tree), so a viewer
shows the hand's links and the objects moving.

A sink has ``types`` (rosbags' typestore), ``knows(msgtype)``, ``add_topic(topic, msgtype, qos)``,
``write(topic, log_time_ns, cdr)`` and ``serialize(message, msgtype)`` (recording.bag.BagWriter,
recording.live.FoxgloveSink).
"""

from __future__ import annotations

import importlib
import threading
import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from softhand_sim.recording import cdr
from softhand_sim.recording.tf_tree import TF_TYPE, HandTfTree, PoseTf
from softhand_sim.ros.common import PolledGroup, SceneObjects, descriptor

DEPTH = 1000             # a reader's history: a slow moment never drops a reliable message
TF_TOPICS = ('/tf', '/tf_static')
SCENE_EVERY_NS = 1_000_000_000
DEFAULT_EXCLUDE = '/parameter_events'
REQUALIFY_EVERY = 5      # looks at the graph between checks of the known topics' publishers' QoS


def message_class(msgtype: str):
    """'pkg/msg/Type' -> the Python message class (ImportError or AttributeError when not installed)."""
    pkg, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


def topic_list(text: str) -> list:
    """A comma- or space-separated topic list, each made absolute."""
    return ['/' + t.strip().lstrip('/') for t in text.replace(',', ' ').split() if t.strip()]


def offered_qos(infos) -> dict | None:
    """The QoS that matches every publisher of a topic: reliable and transient-local only when all of
    them offer it (a stricter reader would not match the rest); None without a publisher."""
    if not infos:
        return None
    q = [i.qos_profile for i in infos]
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in q)
    latched = all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in q)
    return {'reliability': 'reliable' if reliable else 'best_effort',
            'durability': 'transient_local' if latched else 'volatile',
            'depth': max(int(p.depth) for p in q)}


def qos_profile(qos: dict) -> QoSProfile:
    """A QoS dict (softhand_sim.recording.bag) as rclpy's profile, keeping the last DEPTH messages."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(DEPTH, int(qos.get('depth', 1))),
                      reliability=ReliabilityPolicy.BEST_EFFORT if qos['reliability'] == 'best_effort'
                      else ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if qos['durability'] == 'transient_local'
                      else DurabilityPolicy.VOLATILE)


class GraphTap(Node):
    """Takes every topic of the graph (or the ones named) as raw CDR messages and hands them to a
    sink (a bag, a live view), with the TF tree computed from them. A subclass makes ``self.sink``
    and calls ``start()``.

    Parameters: topics (comma-separated; '' = every topic of the graph), exclude (topics left out;
    default /parameter_events), tf (write /tf_static and /tf computed from the hand's URDF),
    discovery_period (s between looks at the graph), poll_period (s between takes of the waiting
    messages).
    Subscriptions: every topic taken, raw, with its publishers' QoS (alone in a graph: /rosout); one
    that comes later with a weaker QoS gets the subscription made again with it.

    The subscriptions are polled (common.PolledGroup) by one thread, which also looks at the graph:
    an executor wake-up per message would cost more than a lock-step simulator's control step. Each
    message keeps the time DDS received it as its log time, and they go to the sink in that order.
    """

    def __init__(self, name: str, **overrides):
        super().__init__(name, **overrides)
        d = self.declare_parameter
        d('topics', '', descriptor("comma-separated topics; '' = every topic of the graph", read_only=True))
        d('exclude', DEFAULT_EXCLUDE, descriptor('comma-separated topics left out', read_only=True))
        d('tf', True, descriptor('write /tf_static and /tf from robot_description, joint_states, '
                                 'wrist_pose, scene and object_poses', read_only=True))
        d('discovery_period', 0.1, descriptor('seconds between looks at the graph for new topics',
                                              0.01, 10.0, read_only=True))
        d('poll_period', 0.02, descriptor('seconds between takes of the messages waiting on the topics',
                                          0.001, 1.0, read_only=True))
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        self.wanted = set(topic_list(gp('topics')))
        self.excluded = set(topic_list(gp('exclude'))) | set(TF_TOPICS if gp('tf') else ())
        self._with_tf = bool(gp('tf'))
        self._periods = (gp('discovery_period'), gp('poll_period'))
        self.sink = None
        self.tf = None
        self._polled = PolledGroup()
        self._subs: dict = {}          # topic -> (subscription, its TF handler or None)
        self._qos: dict = {}           # topic -> the QoS dict it is subscribed with
        self._looks = 0
        self._skipped: set = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        """Begin taking topics into ``self.sink``."""
        self.tf = TfWriter(self.sink) if self._with_tf else None
        self._thread.start()

    def stop(self) -> None:
        """Take the last messages and stop the thread (the sink stays open)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(10.0)

    def _run(self) -> None:
        discovery, poll = self._periods
        next_look = 0.0
        try:
            while not self._stop.is_set():
                if time.monotonic() >= next_look:
                    next_look = time.monotonic() + discovery
                    self._discover()
                self._take()
                self._stop.wait(poll)
            self._take()
        except Exception:
            # a signal shuts the context down under this thread (before close() stops it): the end
            if self.context.ok():
                raise

    def _discover(self) -> None:
        self._looks += 1
        requalify = self._looks % REQUALIFY_EVERY == 0
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs:
                if requalify:
                    self._match_new_publishers(topic)
                continue
            if topic in self._skipped or topic in self.excluded:
                continue
            if self.wanted and topic not in self.wanted:
                continue
            qos = offered_qos(self.get_publishers_info_by_topic(topic))
            if qos is not None:
                self._subscribe(topic, types, qos)

    def _subscribe(self, topic: str, types, qos: dict) -> None:
        msgtype = types[0]
        try:
            cls = message_class(msgtype)
        except (ImportError, AttributeError, ValueError):
            cls = None
        if len(types) != 1 or cls is None or not self.sink.knows(msgtype):
            self._skipped.add(topic)
            self.get_logger().warning(f'leaving out {topic}: type {", ".join(types)} is not known here')
            return
        self.sink.add_topic(topic, msgtype, qos)
        sub = self.create_subscription(cls, topic, lambda data: None, qos_profile(qos), raw=True,
                                       callback_group=self._polled)
        self._subs[topic] = (sub, self.tf.handler(topic, cls) if self.tf else None)
        self._qos[topic] = qos

    def _match_new_publishers(self, topic: str) -> None:
        """A publisher that came later with a weaker QoS (volatile on a latched topic, best effort on
        a reliable one) would not match the subscription: it is made again with the QoS all offer."""
        if self._qos[topic]['reliability'] == 'best_effort' and self._qos[topic]['durability'] == 'volatile':
            return
        qos = offered_qos(self.get_publishers_info_by_topic(topic))
        if qos is None or all(qos[k] == self._qos[topic][k] for k in ('reliability', 'durability')):
            return
        qos = {k: qos[k] if qos[k] in ('best_effort', 'volatile') else self._qos[topic][k] for k in
               ('reliability', 'durability')} | {'depth': qos['depth']}
        self._take()
        sub, on_tf = self._subs[topic]
        self.destroy_subscription(sub)
        sub = self.create_subscription(sub.msg_type, topic, lambda data: None, qos_profile(qos), raw=True,
                                       callback_group=self._polled)
        self._subs[topic], self._qos[topic] = (sub, on_tf), qos

    def _take(self) -> None:
        """Every waiting message into the sink, in the order DDS received them."""
        got = []
        for topic, (sub, on_tf) in self._subs.items():
            with sub.handle:
                while (taken := sub.handle.take_message(sub.msg_type, True)) is not None:
                    data, info = taken
                    got.append((info.get('received_timestamp') or time.time_ns(), topic, data, on_tf))
        got.sort(key=lambda m: m[0])
        for t, topic, data, on_tf in got:
            self.sink.write(topic, t, data)
            if on_tf is not None:
                on_tf(t, data)


class TfWriter:
    """The TF tree of the hand and objects, written into the sink beside the messages it comes
    from (same log time; stamps of the source messages). Joint states and wrist poses that arrive
    before the robot description (latched, it may come after them) wait for it, and object poses for
    the first scene markers, up to PENDING of each."""

    PENDING = 10_000

    def __init__(self, sink, world_frame: str = 'world'):
        self.sink, self.world_frame = sink, world_frame
        self.tree: HandTfTree | None = None
        self._pending: list = []   # (handler, log time, message) before the description
        self.poses = PoseTf(sink.types)
        self.object_ids: list = []
        self._objects_pending: list = []   # (log time, object_poses) before the first scene
        self._scene_read = None    # log time the scene markers were last read
        for topic, durability in (('/tf', 'volatile'), ('/tf_static', 'transient_local')):
            sink.add_topic(topic, TF_TYPE, {'reliability': 'reliable', 'durability': durability,
                                            'depth': 100})

    def handler(self, topic: str, cls):
        """The TF source a topic is (a callable of (log time, bytes)), or None. Joint states, wrist
        and object poses are read straight from their CDR bytes (recording.cdr: a tenth of rclpy's
        deserialization, which was most of a recorder's CPU time)."""
        name, kind = topic.rsplit('/', 1)[-1], cls.__name__
        if (name, kind) == ('robot_description', 'String'):
            return lambda t, data: self._on_description(t, deserialize_message(data, cls))
        if (name, kind) == ('scene', 'MarkerArray'):
            return lambda t, data: self._scene_due(t) and self._on_scene(t, deserialize_message(data, cls))
        on, read = {('joint_states', 'JointState'): (self._on_joints, cdr.JointStates()),
                    ('wrist_pose', 'PoseStamped'): (self._on_wrist, cdr.pose_stamped),
                    ('object_poses', 'PoseArray'): (self._on_objects, cdr.pose_array)}.get((name, kind),
                                                                                          (None, None))
        return None if on is None else (lambda t, data: on(t, read(data)))

    def _on_description(self, t: int, msg) -> None:
        self.tree = HandTfTree.from_description(msg.data, self.sink.types, self.world_frame)
        self.sink.write('/tf_static', t, self.sink.serialize(self.tree.static_message(0), TF_TYPE))
        pending, self._pending = self._pending, []
        for on, t_msg, m in pending:
            on(t_msg, m)

    def _wait_for_tree(self, on, t: int, msg) -> bool:
        """True (and the message kept for later) while there is no robot description yet."""
        if self.tree is not None:
            return False
        if len(self._pending) < self.PENDING:
            self._pending.append((on, t, msg))
        return True

    def _on_joints(self, t: int, msg) -> None:
        """msg: cdr.joint_state's (stamp, names, positions)."""
        if not self._wait_for_tree(self._on_joints, t, msg):
            stamp, names, positions = msg
            self.sink.write('/tf', t, self.tree.joint_cdr(stamp, names, positions))

    def _on_wrist(self, t: int, msg) -> None:
        """world -> the hand's base link (the palm): the wrist pose is that link's frame. msg:
        cdr.pose_stamped's (stamp, frame, position, orientation)."""
        if self._wait_for_tree(self._on_wrist, t, msg):
            return
        stamp, frame, p, q = msg
        self.sink.write('/tf', t, self.poses.cdr(stamp, frame or self.world_frame, [self.tree.base_frame],
                                                [p], [q]))

    def _scene_due(self, t: int) -> bool:
        """The scene markers are read for the object ids alone (a MarkerArray costs twenty joint states
        to decode): while none are known or object_poses no longer matches them, else once a second."""
        return self._scene_read is None or t - self._scene_read >= SCENE_EVERY_NS

    def _on_scene(self, t: int, msg) -> None:
        objects = SceneObjects()
        objects.on_scene(msg)
        if objects.ids:
            first = not self.object_ids
            self.object_ids = objects.ids
            self._scene_read = t
            pending, self._objects_pending = self._objects_pending, []
            for t_msg, m in pending if first else ():
                self._on_objects(t_msg, m)

    def _on_objects(self, t: int, msg) -> None:
        """world -> each object (its centre-of-mass frame as published), named by the scene markers.
        msg: cdr.pose_array's (stamp, frame, (n, 7) poses)."""
        ids = self.object_ids
        if not ids and len(self._objects_pending) < self.PENDING:
            self._objects_pending.append((t, msg))   # the first scene markers are still to come
            return
        stamp, frame, poses = msg
        if len(ids) != len(poses):
            self._scene_read = None    # a world rebuilt with other objects: read the next scene
            return
        self.sink.write('/tf', t, self.poses.cdr(stamp, frame or self.world_frame, ids, poses[:, :3],
                                                poses[:, 3:]))
