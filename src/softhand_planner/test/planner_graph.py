"""planner_node over real DDS for the node tests: an executor thread spins the node and a client node,
and one GetPlan call with a bounded wait."""

import contextlib
import threading
import time

import rclpy
from geometry_msgs.msg import PoseStamped
from nav_msgs.srv import GetPlan
from rclpy.executors import MultiThreadedExecutor

from softhand_planner.ros.planner_node import PlannerNode
from softhand_sim.ros.common import pose_to_msg


@contextlib.contextmanager
def planner_graph(client_name: str, **node_kwargs):
    """(planner node, client node), spun by a two-thread executor until the block ends."""
    rclpy.init()
    node = PlannerNode(**node_kwargs)
    client_node = rclpy.create_node(client_name)
    ex = MultiThreadedExecutor(num_threads=2)
    ex.add_node(node)
    ex.add_node(client_node)
    th = threading.Thread(target=ex.spin, daemon=True)
    th.start()
    try:
        yield node, client_node
    finally:
        ex.shutdown(timeout_sec=2.0)
        node.destroy_node()
        client_node.destroy_node()
        rclpy.try_shutdown()
        th.join(timeout=5.0)


def call_get_plan(client_node, service: str, object_id: str, pose, timeout: float):
    """Call the GetPlan service for object_id at pose (world frame); the response, or a failed assert."""
    cli = client_node.create_client(GetPlan, service)
    assert cli.wait_for_service(timeout_sec=10.0), f'{service} did not appear'
    req = GetPlan.Request()
    req.goal = PoseStamped()
    req.goal.header.frame_id = object_id
    req.goal.pose = pose_to_msg(pose)
    fut = cli.call_async(req)
    t_end = time.monotonic() + timeout
    while not fut.done() and time.monotonic() < t_end:
        time.sleep(0.02)
    assert fut.done(), f'{service} timed out'
    client_node.destroy_client(cli)
    return fut.result()
