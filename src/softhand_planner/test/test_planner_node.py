"""planner_node over real DDS: an executor thread spins the node, a client node calls the service."""

import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')
from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.srv import GetPlan  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from softhand_planner.planner_node import PlannerNode, msg_to_pose  # noqa: E402
from softhand_sim.poses import Pose  # noqa: E402

pytestmark = pytest.mark.ros


@pytest.fixture(scope='module')
def graph():
    rclpy.init()
    node = PlannerNode()
    client_node = rclpy.create_node('planner_test_client')
    ex = MultiThreadedExecutor(num_threads=2)
    ex.add_node(node)
    ex.add_node(client_node)
    th = threading.Thread(target=ex.spin, daemon=True)
    th.start()
    yield node, client_node
    ex.shutdown(timeout_sec=2.0)
    node.destroy_node()
    client_node.destroy_node()
    rclpy.try_shutdown()
    th.join(timeout=5.0)


def _call(client_node, object_id, pose: Pose, timeout=60.0):
    cli = client_node.create_client(GetPlan, 'plan_grasps')
    assert cli.wait_for_service(timeout_sec=10.0), 'plan_grasps did not appear'
    req = GetPlan.Request()
    req.goal = PoseStamped()
    req.goal.header.frame_id = object_id
    req.goal.pose.position.x, req.goal.pose.position.y, req.goal.pose.position.z = map(float, pose.position)
    q = pose.quaternion
    o = req.goal.pose.orientation
    o.x, o.y, o.z, o.w = map(float, q)
    fut = cli.call_async(req)
    t_end = time.monotonic() + timeout
    while not fut.done() and time.monotonic() < t_end:
        time.sleep(0.02)
    assert fut.done(), 'plan_grasps timed out'
    client_node.destroy_client(cli)
    return fut.result()


def test_plan_grasps_returns_world_candidates_and_markers(graph):
    node, client_node = graph
    got = []
    client_node.create_subscription(MarkerArray, 'planner_markers', got.append,
                                    node._markers.qos_profile)
    T_wo = Pose((0.5, -0.2, 0.1), (0.0, 0.0, np.sin(0.3), np.cos(0.3)))
    res = _call(client_node, 'soap_bar', T_wo)
    assert res.plan.header.frame_id == 'world'
    assert 1 <= len(res.plan.poses) <= 200
    # the same candidates as the pure core, moved into the world frame
    _, cands = node.plan('soap_bar', node._settings())
    first = msg_to_pose(res.plan.poses[0].pose)
    expect = [T_wo * c.pose for c in cands]
    assert min(np.linalg.norm(first.position - e.position) for e in expect) < 1e-9
    t_end = time.monotonic() + 5.0
    while not got and time.monotonic() < t_end:
        time.sleep(0.05)
    assert got, 'no markers received'
    assert any(m.ns == 'mvbb' for m in got[-1].markers)


def test_bad_requests_are_errors_not_crashes(graph):
    _, client_node = graph
    assert len(_call(client_node, 'no_such_object', Pose()).plan.poses) == 0
    assert len(_call(client_node, '/nonexistent/broken.obj', Pose()).plan.poses) == 0
    assert len(_call(client_node, '', Pose()).plan.poses) == 0
    # the node still answers afterwards
    assert len(_call(client_node, 'soap_bar', Pose()).plan.poses) > 0
