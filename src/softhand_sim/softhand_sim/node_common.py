"""What every softhand node's main() shares: init, spin, a clean stop on Ctrl-C or an external shutdown.

Jazzy's rclpy.init() returns None (no context manager), so the pattern is written out once here.
"""

from __future__ import annotations

import rclpy
from rclpy.executors import ExternalShutdownException


def run_node(node_factory, args=None, close=None) -> int:
    """Create the node after rclpy.init(args), spin it until Ctrl-C or shutdown, then clean up.

    close: an optional callable run with the node before it is destroyed (stop threads, save state).
    """
    rclpy.init(args=args)
    node = None
    try:
        node = node_factory()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            if close is not None:
                close(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
