"""viewer: the running graph served live to Foxglove (foxglove-sdk's WebSocket server).

The graph is taken by softhand_sim.ros.graph_tap (every topic, raw CDR, the publishers' QoS, and the
TF tree of the hand and objects) and served by softhand_sim.recording.live. Connect Foxglove to
ws://HOST:PORT (Open connection -> Foxglove WebSocket): the 3D panel shows the hand's links from /tf
and the robot description, the objects' meshes (fetched from this server), the contacts, the camera,
the joint states and the task's state and score. What a client publishes (the teleop panel's Twist
on cmd_vel) goes onto the graph.
"""

from __future__ import annotations

import sys

from softhand_sim.recording.live import FoxgloveSink
from softhand_sim.ros.common import descriptor, run_node
from softhand_sim.ros.graph_tap import GraphTap, message_class
from softhand_sim.world.mesh_assets import mesh_asset


class Viewer(GraphTap):
    """Serves the graph to Foxglove over WebSocket until it is stopped.

    Parameters: host (the address to listen on; 127.0.0.1 = this machine only), port (8765, Foxglove's
    default; when it is taken, any free port, named in the log), and the graph tap's: topics, exclude,
    tf, discovery_period, poll_period (graph_tap.GraphTap).
    Subscriptions: every served topic, raw, with its publishers' QoS (alone in a graph: /rosout).
    Publishers: what Foxglove clients publish (CDR), on their topics and types, created as they come
    (the teleop panel's geometry_msgs/Twist on cmd_vel drives sim_node). Services: none. Assets: the
    objects' meshes (softhand_sim.world.objects.mesh_uri).
    """

    def __init__(self, **overrides):
        super().__init__('viewer', **overrides)
        self.declare_parameter('host', '127.0.0.1', descriptor(
            'address to listen on (127.0.0.1: this machine only; 0.0.0.0: every interface)', read_only=True))
        self.declare_parameter('port', 8765, descriptor('WebSocket port (0: any free one)', 0, 65535,
                                                        integer=True, read_only=True))
        host, port = self.get_parameter('host').value, self.get_parameter('port').value
        self._client_pubs: dict = {}    # (topic, type) -> publisher of what Foxglove clients publish
        try:
            self.sink = FoxgloveSink(host, port, assets=mesh_asset, on_client_message=self._on_client)
        except RuntimeError as e:   # the port is taken: a free one, so the graph is still served
            self.get_logger().warning(f'cannot listen on {host}:{port} ({e}); taking a free port')
            self.sink = FoxgloveSink(host, 0, assets=mesh_asset, on_client_message=self._on_client)
        self.start()
        self.get_logger().info(f'serving {", ".join(sorted(self.wanted)) or "every topic"} to Foxglove at '
                               f'ws://{host}:{self.sink.port}')

    def _on_client(self, topic: str, msgtype: str, encoding: str, data: bytes) -> None:
        """A message a Foxglove client published (the teleop panel's Twist on cmd_vel), onto the graph
        as it came: CDR bytes, on the client's topic and type."""
        key = (topic, msgtype)
        pub = self._client_pubs.get(key)
        if pub is None:
            try:
                cls = message_class(msgtype)
            except (ImportError, AttributeError, ValueError):
                self.get_logger().warning(f'a client published {topic} as {msgtype!r}, not a type installed '
                                          'here: dropped', throttle_duration_sec=5.0)
                return
            pub = self._client_pubs[key] = self.create_publisher(cls, topic, 10)
        if encoding == 'cdr':
            pub.publish(data)

    def close(self) -> None:
        self.stop()
        self.sink.close()
        print(f'viewer: served {sum(self.sink.counts.values())} messages on {len(self.sink.counts)} topics',
              file=sys.stderr)


def main(args=None):
    return run_node(Viewer, args, close=Viewer.close)


if __name__ == '__main__':
    main()
