"""What every softhand node's main() shares: init, spin, a clean stop on Ctrl-C or an external shutdown;
and the message conversions more than one node needs.

Jazzy's rclpy.init() returns None (no context manager), so the pattern is written out once here.
"""

from __future__ import annotations

import rclpy
from rclpy.executors import ExternalShutdownException

from softhand_sim.poses import Pose, PoseError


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
