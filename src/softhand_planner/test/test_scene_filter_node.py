"""planner_node's filter_grasps over real DDS: database grasps of an object on the shelf, filtered."""


import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')
from planner_graph import call_get_plan, planner_graph  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from test_scene_filter import FREE, LIP, OBJECT, WALL  # noqa: E402

from softhand_planner.database.builder import TrialConfig, build  # noqa: E402
from softhand_sim.ros.common import pose_from_msg  # noqa: E402

pytestmark = pytest.mark.ros


class HeldFactory:
    """Every trial held, with a quality that falls with the candidate index (the trial is not what
    this test is about; the database, the filter and the service are)."""

    def __call__(self, config):
        return lambda spec: {'success': True, 'lift_margin': 0.15 - 0.01 * spec.candidate_index, 'slip': 0.0,
                             'reason': 'held'}


def shelf_candidates(obj, hand_model, max_candidates, seed):
    return [(OBJECT.inverse() * w, 0, 1.0) for w in (WALL, LIP, FREE)]


@pytest.fixture(scope='module')
def graph(tmp_path_factory):
    db = tmp_path_factory.mktemp('db') / 'grasps.sqlite'
    build(db, ['soap_bar'], config=TrialConfig('softhand'), workers=0, factory=HeldFactory(),
          candidates_fn=shelf_candidates, progress=False)
    with planner_graph('filter_test_client',
                       parameter_overrides=[Parameter('grasp_db', value=str(db))]) as g:
        yield g


def _call(client_node, object_id, pose, timeout=30.0):
    return call_get_plan(client_node, 'filter_grasps', object_id, pose, timeout)


def test_filter_grasps_keeps_the_free_grasp_in_world_frame(graph):
    _, client_node = graph
    res = _call(client_node, 'soap_bar', OBJECT)
    assert res.plan.header.frame_id == 'world'
    assert len(res.plan.poses) == 1
    got = pose_from_msg(res.plan.poses[0].pose)
    np.testing.assert_allclose(got.matrix(), FREE.matrix(), atol=1e-9)


def test_filter_grasps_bad_requests(graph):
    node, client_node = graph
    assert _call(client_node, 'mug', OBJECT).plan.poses == []          # not in the database
    assert _call(client_node, '', OBJECT).plan.poses == []
    # a database that is not there is refused when it is set; the node keeps the one it has
    result = node.set_parameters([Parameter('grasp_db', value='/nonexistent/grasps.sqlite')])[0]
    assert not result.successful and 'grasp_db' in result.reason
    assert len(_call(client_node, 'soap_bar', OBJECT).plan.poses) == 1


def test_filter_grasps_uses_the_scene_of_the_requests_stamp(graph):
    """Neighbours come from the object_poses message of the goal's stamp (the newest at or before it;
    the ids from the scene markers), so a world that moved on after the task asked does not change the
    answer; unstamped: the latest."""
    import time

    from geometry_msgs.msg import PoseArray, PoseStamped
    from nav_msgs.srv import GetPlan
    from visualization_msgs.msg import Marker, MarkerArray

    from softhand_sim.poses import Pose
    from softhand_sim.ros.common import pose_to_msg

    node, client_node = graph
    ids = ('soap_bar', 'cracker_box')
    scene_pub = client_node.create_publisher(MarkerArray, 'scene', 10)
    poses_pub = client_node.create_publisher(PoseArray, 'object_poses', 10)

    def poses(sec, neighbour):
        arr = PoseArray(poses=[pose_to_msg(OBJECT), pose_to_msg(neighbour)])
        arr.header.stamp.sec = sec
        return arr

    away = Pose(OBJECT.position + np.array([0.0, 1.5, 0.0]), OBJECT.quaternion)
    end = time.monotonic() + 20.0
    while (scene_pub.get_subscription_count() == 0 or poses_pub.get_subscription_count() == 0) \
            and time.monotonic() < end:
        time.sleep(0.05)
    scene_pub.publish(MarkerArray(markers=[Marker(ns='objects', id=k, text=oid)
                                           for k, oid in enumerate(ids)]))
    end = time.monotonic() + 20.0
    while node._scene.ids != list(ids):
        assert time.monotonic() < end, 'the planner never saw the scene markers'
        time.sleep(0.05)
    poses_pub.publish(poses(1, away))        # t = 1 s: the neighbour far away
    poses_pub.publish(poses(2, OBJECT))      # t = 2 s: where the soap bar is (every grasp hits it)
    end = time.monotonic() + 20.0
    while 'cracker_box' not in node.scene_objects(3_000_000_000) or \
            node.scene_objects(3_000_000_000)['cracker_box'].position[1] > OBJECT.position[1] + 0.1:
        assert time.monotonic() < end, 'the planner never saw the object poses'
        time.sleep(0.05)

    cli = client_node.create_client(GetPlan, 'filter_grasps')
    assert cli.wait_for_service(timeout_sec=10.0)

    def ask(sec):
        req = GetPlan.Request(goal=PoseStamped())
        req.goal.header.frame_id = 'soap_bar'
        req.goal.header.stamp.sec = sec
        req.goal.pose = pose_to_msg(OBJECT)
        fut = cli.call_async(req)
        t_end = time.monotonic() + 30.0
        while not fut.done() and time.monotonic() < t_end:
            time.sleep(0.02)
        assert fut.done(), 'filter_grasps timed out'
        return len(fut.result().plan.poses)

    assert ask(1) == 1        # the scene the request is about: the neighbour away
    assert ask(2) == 0        # the neighbour on the object
    assert ask(0) == 0        # unstamped: the latest scene
    assert ask(5) == 0        # newer than any kept: the newest not after it
    client_node.destroy_publisher(scene_pub)
    client_node.destroy_publisher(poses_pub)
