"""The viewer node serves a running sim_node to a Foxglove WebSocket client: every kind of message a
viewer shows (the hand's TF and description, joint states, contacts, the scene, the camera, the task's
state) arrives on its channel, and an object's mesh is served by the asset handler."""

import json
import socket
import struct
import time

import pytest
import websocket
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from harness import Probe, running
from softhand_sim.recording.bag import typestore
from softhand_sim.world.mesh_assets import MESH_URI, mesh_asset

pytestmark = [pytest.mark.ros, pytest.mark.slow]

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
# what a viewer shows, one topic of each kind; /state stands for the task's (published by the probe)
KINDS = ('/tf', '/tf_static', '/robot_description', '/joint_states', '/contacts', '/scene',
         '/object_poses', '/camera/image_raw', '/camera/camera_info', '/state')
MESSAGE_DATA, FETCH_ASSET_RESPONSE = 0x01, 0x04


@pytest.fixture
def probe():
    p = Probe('viewer_probe')
    yield p
    p.close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _connect(port: int, timeout: float):
    end = time.monotonic() + timeout
    while True:
        try:
            return websocket.create_connection(f'ws://127.0.0.1:{port}', subprotocols=['foxglove.sdk.v1'],
                                               timeout=2.0)
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.2)


class Client:
    """A Foxglove WebSocket client: channels as advertised, the messages of the subscribed ones.

    foxglove-sdk's server sends a channel's advertisement before it records the channel as advertised
    to that client, so a prompt subscription may be refused as an unknown channel: as Foxglove's own
    client would, this one subscribes again on the next call."""

    UNKNOWN_CHANNEL = 'Unknown channel ID: '

    def __init__(self, ws):
        self.ws, self.channels, self.messages, self.assets = ws, {}, {}, {}
        self._subscribed = {}
        self._next_sub = 1
        self.refused = 0

    def poll(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                frame = self.ws.recv()
            except websocket.WebSocketTimeoutException:
                continue
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get('op') == 'advertise':
                    for ch in msg['channels']:
                        self.channels[ch['topic']] = ch
                elif msg.get('op') == 'status' and msg.get('message', '').startswith(self.UNKNOWN_CHANNEL):
                    self._refused(int(msg['message'][len(self.UNKNOWN_CHANNEL):]))
            elif frame[0] == MESSAGE_DATA:
                sub_id, = struct.unpack_from('<I', frame, 1)
                self.messages.setdefault(self._subscribed[sub_id], []).append(frame[13:])
            elif frame[0] == FETCH_ASSET_RESPONSE:
                req, status, n = struct.unpack_from('<IBI', frame, 1)
                self.assets[req] = (status, frame[10 + n:])

    def _refused(self, channel_id: int) -> None:
        self.refused += 1
        for sub_id, topic in list(self._subscribed.items()):
            if self.channels[topic]['id'] == channel_id and not self.messages.get(topic):
                del self._subscribed[sub_id]

    def subscribe(self, topics) -> None:
        subs = []
        for topic in topics:
            if topic in self.channels and topic not in self._subscribed.values():
                sub_id, self._next_sub = self._next_sub, self._next_sub + 1
                self._subscribed[sub_id] = topic
                subs.append({'id': sub_id, 'channelId': self.channels[topic]['id']})
        if subs:
            self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))

    def fetch(self, uri: str, request_id: int) -> None:
        self.ws.send(json.dumps({'op': 'fetchAsset', 'uri': uri, 'requestId': request_id}))


@pytest.mark.timeout(240)
def test_a_foxglove_client_receives_every_kind_of_message_and_the_meshes(probe):
    port = _free_port()
    state = probe.node.create_publisher(String, '/state', LATCHED)
    state.publish(String(data='select: started'))
    with running('softhand_sim', 'sim_node', params={'gui': False}), \
            running('softhand_sim', 'viewer', params={'port': port}) as viewer:
        client = Client(_connect(port, 60.0))
        end = time.monotonic() + 120
        while not all(client.messages.get(t) for t in KINDS) and time.monotonic() < end:
            client.poll(0.5)
            client.subscribe(KINDS)
            probe.spin_for(0.05)
        missing = [t for t in KINDS if not client.messages.get(t)]
        assert not missing, f'no message on {missing}; channels {sorted(client.channels)}\n' + \
            viewer.output()[-3000:]
        types = typestore()
        assert client.channels['/joint_states']['encoding'] == 'cdr'
        assert client.channels['/tf']['schemaName'] == 'tf2_msgs/msg/TFMessage'
        tf = types.deserialize_cdr(client.messages['/tf'][-1], 'tf2_msgs/msg/TFMessage')
        assert tf.transforms
        scene = types.deserialize_cdr(client.messages['/scene'][-1], 'visualization_msgs/msg/MarkerArray')
        meshes = [m.mesh_resource for m in scene.markers if m.ns == 'objects']
        assert meshes and all(u.startswith(MESH_URI) for u in meshes), meshes
        client.fetch(meshes[0], 1)
        client.fetch('file:///etc/passwd', 2)
        client.poll(2.0)
        status, data = client.assets[1]
        assert status == 0 and data == mesh_asset(meshes[0]) and b'\nv ' in data
        assert client.assets[2][0] != 0, 'only the meshes are served'
        assert types.deserialize_cdr(client.messages['/state'][-1], 'std_msgs/msg/String').data == \
            'select: started'
        _teleop_panel_drives_cmd_vel(probe, client, types)
        client.ws.close()


def _teleop_panel_drives_cmd_vel(probe, client, types):
    """A client publishing a Twist on cmd_vel (as Foxglove's teleop panel does) reaches the graph."""
    from geometry_msgs.msg import Twist

    got = []
    probe.node.create_subscription(Twist, '/cmd_vel', got.append, 10)
    client.ws.send(json.dumps({'op': 'advertise', 'channels': [
        {'id': 9, 'topic': '/cmd_vel', 'encoding': 'cdr', 'schemaName': 'geometry_msgs/msg/Twist'}]}))
    T = types.types
    twist = T['geometry_msgs/msg/Twist'](linear=T['geometry_msgs/msg/Vector3'](x=0.05, y=0.0, z=0.0),
                                         angular=T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0))
    frame = struct.pack('<BI', MESSAGE_DATA, 9) + bytes(types.serialize_cdr(twist, 'geometry_msgs/msg/Twist'))
    end = time.monotonic() + 30
    while not got and time.monotonic() < end:
        client.ws.send_binary(frame)
        probe.spin_for(0.2)
    assert got and got[-1].linear.x == 0.05
