"""player: a recorded MCAP bag published again on its topics, as the wire carried it, with /clock.

Each message goes out as the CDR bytes the recorder stored (rclpy publishes bytes as a serialized
message), at the recorded pace times ``rate``, so any node (the task, a viewer) runs against a
recording. Latched topics are offered latched again (the QoS stored with each topic).
"""

from __future__ import annotations

import threading
import time

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from softhand_sim.recording.bag import Bag
from softhand_sim.ros.common import descriptor, run_node, stamp_msg
from softhand_sim.ros.graph_tap import message_class, qos_profile, topic_list

SUBSCRIBER_WAIT = 10.0   # s at most waiting for wait_for_subscribers


class Player(Node):
    """Plays one bag, then exits (status 0).

    Parameters: bag (the .mcap file; '' = nothing to play, the node waits to be stopped), rate (1.0
    the recorded pace, 2.0 twice as fast, 0 as fast as possible), topics (comma-separated; '' = every
    recorded topic), clock (publish /clock from the recording's log time when the bag has no /clock of
    its own), delay (s before the first message, for discovery), wait_for_subscribers (before playing,
    wait up to 10 s until each topic has this many subscribers).
    Publishers: every recorded topic whose message type is installed, with its recorded QoS (depth
    1000), and /clock.
    """

    def __init__(self, **overrides):
        super().__init__('player', **overrides)
        d = self.declare_parameter
        d('bag', '', descriptor("the bag file (.mcap) to play; '' = none", read_only=True))
        d('rate', 1.0, descriptor('playback speed: 1 the recorded pace, 0 as fast as possible', 0.0, 1000.0,
                                  read_only=True))
        d('topics', '', descriptor("comma-separated topics to play; '' = every recorded topic",
                                   read_only=True))
        d('clock', True, descriptor('publish /clock from the log time when the bag has none', read_only=True))
        d('delay', 0.5, descriptor('seconds before the first message (discovery)', 0.0, 60.0, read_only=True))
        d('wait_for_subscribers', 0, descriptor('wait (10 s at most) until every played topic has this many '
                                                'subscribers', 0, 100, integer=True, read_only=True))
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        self.rate, self.delay, self.min_subscribers = gp('rate'), gp('delay'), gp('wait_for_subscribers')
        self.exit_status = None
        self.played: dict = {}
        if not gp('bag'):
            self.get_logger().warning('no bag given (parameter bag): nothing to play')
            return
        self.bag = Bag(gp('bag'))
        wanted = set(topic_list(gp('topics')))
        self.pubs = self._make_publishers(wanted)
        self.clock_pub = None
        if gp('clock') and '/clock' not in self.pubs:
            self.clock_pub = self.create_publisher(Clock, '/clock', QoSProfile(
                depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        self._thread = threading.Thread(target=self._play, daemon=True)
        self._thread.start()

    def _make_publishers(self, wanted: set) -> dict:
        pubs = {}
        for topic, (msgtype, qos, _) in sorted(self.bag.topics.items()):
            if wanted and topic not in wanted:
                continue
            try:
                cls = message_class(msgtype)
            except (ImportError, AttributeError, ValueError):
                self.get_logger().warning(f'not playing {topic}: {msgtype} is not installed here')
                continue
            pubs[topic] = self.create_publisher(cls, topic, qos_profile(qos))
        return pubs

    def _wait_for_subscribers(self) -> None:
        end = time.monotonic() + SUBSCRIBER_WAIT
        while self.min_subscribers and time.monotonic() < end:
            if all(p.get_subscription_count() >= self.min_subscribers for p in self.pubs.values()):
                return
            time.sleep(0.05)

    def _play(self) -> None:
        """Publish in log-time order, each message at start + (t - t0) / rate."""
        self._wait_for_subscribers()
        time.sleep(self.delay)
        t0, start = None, time.monotonic()
        clock = Clock()
        try:
            for topic, _, t, data in self.bag.messages(set(self.pubs)):
                if t0 is None:
                    t0 = t
                if self.rate > 0:
                    wait = start + (t - t0) * 1e-9 / self.rate - time.monotonic()
                    if wait > 0:
                        time.sleep(wait)
                if self.clock_pub is not None:
                    stamp_msg(t, clock.clock)
                    self.clock_pub.publish(clock)
                self.pubs[topic].publish(data)
                self.played[topic] = self.played.get(topic, 0) + 1
        finally:
            self.bag.close()
        self.get_logger().info(f'played {sum(self.played.values())} messages on {len(self.played)} topics')
        self.exit_status = 0


def main(args=None):
    return run_node(Player, args)


if __name__ == '__main__':
    main()
