"""The graph served live to Foxglove over WebSocket (foxglove-sdk's server, protocol foxglove.sdk.v1).
No rclpy.

``FoxgloveSink`` has the BagWriter's interface (softhand_sim.ros.graph_tap hands it the graph): one
channel per topic, its messages the CDR bytes of the wire and its schema the ROS 2 message definition
(rosbags), which Foxglove decodes itself. A client that subscribes to a latched topic (the robot
description, /tf_static) gets its last message again, as a transient-local reader would. Assets
(meshes) are served by the asset handler given, so markers name URIs, never local paths.
"""

from __future__ import annotations

import threading

import foxglove
import foxglove.websocket

from softhand_sim.recording.bag import typestore


class _Listener(foxglove.websocket.ServerListener):
    """The server's callbacks: a subscription to a latched topic sends its last message again; the
    messages clients publish (Foxglove's teleop panel: a Twist on cmd_vel) go to the sink's
    on_client_message."""

    def __init__(self, sink):
        self.sink = sink
        self._client_channels: dict = {}    # (client id, channel id) -> ClientChannel

    def on_subscribe(self, client, channel) -> None:
        self.sink.resend_latched(channel.topic)

    def on_client_advertise(self, client, channel) -> None:
        self._client_channels[(client.id, channel.id)] = channel

    def on_client_unadvertise(self, client, client_channel_id: int) -> None:
        self._client_channels.pop((client.id, client_channel_id), None)

    def on_message_data(self, client, client_channel_id: int, data: bytes) -> None:
        channel = self._client_channels.get((client.id, client_channel_id))
        if channel is not None and self.sink.on_client_message is not None:
            self.sink.on_client_message(channel.topic, channel.schema_name, channel.encoding, bytes(data))


class FoxgloveSink:
    """A Foxglove WebSocket server on host:port (port 0: any free one; ``port`` tells which) with a
    channel per topic. assets: URI -> bytes or None. on_client_message(topic, schema name, encoding,
    bytes): a message a client published (CDR, the only encoding offered); None refuses them."""

    def __init__(self, host: str = '127.0.0.1', port: int = 8765, name: str = 'softhand', assets=None,
                 on_client_message=None):
        self.types = typestore()
        self._channels: dict = {}
        self._latched: dict = {}      # topic -> (log time, bytes) of its last message, for new subscribers
        self._lock = threading.Lock()
        self.counts: dict = {}
        self.on_client_message = on_client_message
        publish = [foxglove.Capability.ClientPublish] if on_client_message is not None else []
        self.server = foxglove.start_server(name=name, host=host, port=port, asset_handler=assets,
                                            server_listener=_Listener(self), capabilities=publish,
                                            supported_encodings=['cdr'] if publish else None)
        self.port = self.server.port

    def knows(self, msgtype: str) -> bool:
        return msgtype in self.types.types

    def add_topic(self, topic: str, msgtype: str, qos: dict) -> None:
        msgdef, _ = self.types.generate_msgdef(msgtype, ros_version=2)
        schema = foxglove.Schema(name=msgtype, encoding='ros2msg', data=msgdef.encode())
        self._channels[topic] = foxglove.Channel(topic, schema=schema, message_encoding='cdr')
        self.counts[topic] = 0
        if qos.get('durability') == 'transient_local':
            self._latched[topic] = None

    def has_topic(self, topic: str) -> bool:
        return topic in self._channels

    def write(self, topic: str, log_time_ns: int, data) -> None:
        data = bytes(data)
        self._channels[topic].log(data, log_time=int(log_time_ns))
        self.counts[topic] += 1
        if topic in self._latched:
            with self._lock:
                self._latched[topic] = (int(log_time_ns), data)

    def serialize(self, message, msgtype: str):
        return self.types.serialize_cdr(message, msgtype)

    def resend_latched(self, topic: str) -> None:
        """A latched topic's last message once more (a client just subscribed to it)."""
        with self._lock:
            last = self._latched.get(topic)
        if last is not None:
            self._channels[topic].log(last[1], log_time=last[0])

    def close(self) -> None:
        self.server.stop()
        for ch in self._channels.values():
            ch.close()
