"""planner_node's filter_grasps over real DDS: database grasps of an object on the shelf, filtered."""


import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')
from planner_graph import call_get_plan, planner_graph  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from test_scene_filter import FREE, LIP, OBJECT, WALL  # noqa: E402

from softhand_planner.grasp_db_builder import TrialConfig, build  # noqa: E402
from softhand_sim.node_common import pose_from_msg  # noqa: E402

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
    node.set_parameters([Parameter('grasp_db', value='/nonexistent/grasps.sqlite')])
    try:
        assert _call(client_node, 'soap_bar', OBJECT).plan.poses == []
    finally:
        node.set_parameters([Parameter('grasp_db', value='')])
