"""MCAP bags through rosbags: ``BagWriter`` writes messages as the wire carried them (CDR bytes of a raw
subscription) into one ``.mcap`` file, ``read_bag`` reads one back. No rclpy.

A QoS is a plain dict here, ``{'reliability': 'reliable' | 'best_effort', 'durability': 'volatile' |
'transient_local', 'depth': n}``, stored with each topic as rosbag2 does (``offered_qos_profiles``), so a
player offers latched topics latched again.
"""

from __future__ import annotations

import pathlib
import shutil

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

_RELIABILITY = {'reliable': QosReliability.RELIABLE, 'best_effort': QosReliability.BEST_EFFORT}
_DURABILITY = {'volatile': QosDurability.VOLATILE, 'transient_local': QosDurability.TRANSIENT_LOCAL}
_ZERO = QosTime(0, 0)
_INFINITE = QosTime(0x7FFFFFFF, 0xFFFFFFFF)   # rosbag2's "infinite" duration


def typestore():
    """The ROS 2 Jazzy message definitions rosbags ships (every common_interfaces type and tf2_msgs)."""
    return get_typestore(Stores.ROS2_JAZZY)


def _qos_to_rosbags(qos: dict) -> Qos:
    return Qos(QosHistory.KEEP_LAST, int(qos.get('depth', 10)),
               _RELIABILITY[qos.get('reliability', 'reliable')],
               _DURABILITY[qos.get('durability', 'volatile')],
               _INFINITE, _INFINITE, QosLiveliness.AUTOMATIC, _INFINITE, False)


def _qos_from_rosbags(profiles) -> dict:
    """The first offered profile as a QoS dict (reliable, volatile, depth 10 when none is stored)."""
    if not profiles:
        return {'reliability': 'reliable', 'durability': 'volatile', 'depth': 10}
    q = profiles[0]
    return {'reliability': 'best_effort' if q.reliability == QosReliability.BEST_EFFORT else 'reliable',
            'durability': 'transient_local' if q.durability == QosDurability.TRANSIENT_LOCAL else 'volatile',
            'depth': max(1, int(q.depth))}


class BagWriter:
    """One MCAP file of raw messages. rosbags writes a bag directory (the ``.mcap`` and a
    metadata.yaml that the MCAP file repeats inside); it is written beside the target and the MCAP file
    moved into place on close, so ``path`` is a complete bag or nothing.

    ``add_topic(topic, msgtype, qos)`` once per topic, then ``write(topic, log_time_ns, cdr_bytes)``."""

    def __init__(self, path):
        self.path = pathlib.Path(path)
        if self.path.suffix != '.mcap':
            raise ValueError(f'a bag file name ends in .mcap, got {self.path}')
        if self.path.exists():
            raise FileExistsError(f'{self.path} exists already, not overwriting')
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._work = self.path.with_name(f'.{self.path.stem}.recording')
        if self._work.exists():
            shutil.rmtree(self._work)
        self.types = typestore()
        self._writer = Writer(self._work, version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections: dict = {}
        self.counts: dict = {}

    def knows(self, msgtype: str) -> bool:
        """Whether the bag can describe this message type (its definition goes into the file)."""
        return msgtype in self.types.types

    def add_topic(self, topic: str, msgtype: str, qos: dict) -> None:
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=self.types, offered_qos_profiles=[_qos_to_rosbags(qos)])
        self.counts[topic] = 0

    def has_topic(self, topic: str) -> bool:
        return topic in self._connections

    def write(self, topic: str, log_time_ns: int, data) -> None:
        self._writer.write(self._connections[topic], int(log_time_ns), data)
        self.counts[topic] += 1

    def serialize(self, message, msgtype: str):
        """A message built from ``self.types`` (e.g. a TFMessage) as CDR bytes."""
        return self.types.serialize_cdr(message, msgtype)

    def close(self) -> pathlib.Path:
        """Finish the file (index, summary) and move it to ``path``."""
        if self._writer is None:
            return self.path
        self._writer.close()
        self._writer = None
        (self._work / f'{self._work.name}.mcap').rename(self.path)
        shutil.rmtree(self._work)
        return self.path


class Bag:
    """A bag read back: ``topics`` {topic: (msgtype, qos dict, count)} and ``messages(topics)``
    yielding (topic, msgtype, log_time_ns, cdr bytes) in log-time order; ``decode`` gives rosbags'
    message objects."""

    def __init__(self, path):
        self.path = pathlib.Path(path)
        self._reader = Reader(self.path)
        self._reader.open()
        self.types = typestore()
        conns = self._reader.connections
        self.topics = {c.topic: (c.msgtype, _qos_from_rosbags(c.ext.offered_qos_profiles), c.msgcount)
                       for c in conns}
        self.start_ns, self.end_ns = self._reader.start_time, self._reader.end_time

    def messages(self, topics=None):
        conns = [c for c in self._reader.connections if topics is None or c.topic in topics]
        for conn, t, data in self._reader.messages(connections=conns):
            yield conn.topic, conn.msgtype, t, bytes(data)

    def decode(self, data, msgtype: str):
        return self.types.deserialize_cdr(data, msgtype)

    def close(self) -> None:
        self._reader.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
