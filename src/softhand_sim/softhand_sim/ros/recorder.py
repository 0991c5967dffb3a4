"""recorder: every topic of the graph (or the ones named) into one MCAP bag, with the TF tree of the run.

The graph is taken by softhand_sim.ros.graph_tap (raw CDR messages, the publishers' QoS, TF from the
hand's messages) and written unchanged through rosbags' MCAP writer (softhand_sim.recording.bag).
"""

from __future__ import annotations

import datetime
import os
import pathlib
import sys

from softhand_sim.recording.bag import BagWriter
from softhand_sim.ros.common import descriptor, run_node
from softhand_sim.ros.graph_tap import GraphTap


def default_bag_path() -> pathlib.Path:
    """Beside ROS's own logs: $ROS_HOME/recordings (~/.ros/recordings), named by the UTC time."""
    home = pathlib.Path(os.environ.get('ROS_HOME', pathlib.Path.home() / '.ros'))
    stamp = datetime.datetime.now(datetime.UTC).strftime('%Y%m%d_%H%M%S')
    return home / 'recordings' / f'recording_{stamp}.mcap'


class Recorder(GraphTap):
    """Records topics into an MCAP bag until it is stopped (Ctrl-C, SIGTERM); then the file is complete.

    Parameters: out (the .mcap file; '' = $ROS_HOME/recordings/recording_<UTC time>.mcap), and the
    graph tap's: topics, exclude, tf, discovery_period, poll_period (graph_tap.GraphTap).
    Subscriptions: every recorded topic, raw, with its publishers' QoS (alone in a graph: /rosout).
    Publishers, services: none.
    """

    def __init__(self, **overrides):
        super().__init__('recorder', **overrides)
        self.declare_parameter('out', '', descriptor(
            "the bag file (.mcap); '' = $ROS_HOME/recordings/recording_<UTC>.mcap", read_only=True))
        out = self.get_parameter('out').value
        self.path = pathlib.Path(out) if out else default_bag_path()
        self.sink = BagWriter(self.path)
        self.start()
        self.get_logger().info(f'recording {", ".join(sorted(self.wanted)) or "every topic"} to {self.path}')

    def close(self) -> None:
        """Take the last messages and finish the bag (after the ROS context ended: the line goes to
        stderr, not the log topic)."""
        self.stop()
        path = self.sink.close()
        counts = self.sink.counts
        print(f'recorder: {sum(counts.values())} messages on {len(counts)} topics in {path}', file=sys.stderr)


def main(args=None):
    return run_node(Recorder, args, close=Recorder.close)


if __name__ == '__main__':
    main()
