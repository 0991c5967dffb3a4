"""planner_node over real DDS: an executor thread spins the node, a client node calls the service."""

import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')
from planner_graph import call_get_plan, planner_graph  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from softhand_sim.poses import Pose  # noqa: E402
from softhand_sim.ros.common import pose_from_msg  # noqa: E402

pytestmark = pytest.mark.ros


@pytest.fixture(scope='module')
def graph():
    with planner_graph('planner_test_client') as g:
        yield g


def _call(client_node, object_id, pose: Pose, timeout=60.0):
    return call_get_plan(client_node, 'plan_grasps', object_id, pose, timeout)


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
    first = pose_from_msg(res.plan.poses[0].pose)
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
    # a pose at 1e300 m once came back as 40 candidates at 1e300 with an OK status
    assert len(_call(client_node, 'soap_bar', Pose((1e300, 0.0, 0.0))).plan.poses) == 0
    # the node still answers afterwards
    assert len(_call(client_node, 'soap_bar', Pose()).plan.poses) > 0


def test_parameters_the_descriptors_cannot_check_are_refused(graph, tmp_path):
    """box_order and scene are names from a list and grasp_db a grasp database: a bad value is refused
    when it is set (not at the next request), and at start-up the node is not made."""
    from rclpy.parameter import Parameter

    from softhand_planner.ros.planner_node import PlannerNode

    node, _ = graph
    foreign = tmp_path / 'passwd'
    foreign.write_text('root:x:0:0:root:/root:/bin/bash\n')
    for name, value in (('scene', 'nonexistent'), ('grasp_db', str(foreign)),
                        ('grasp_db', str(tmp_path / 'missing.sqlite')), ('box_order', 'bogus')):
        before = node.get_parameter(name).value
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and name in result.reason, (name, value, result.reason)
        assert node.get_parameter(name).value == before
    with pytest.raises(ValueError, match='box_order must be one of'):
        PlannerNode(parameter_overrides=[Parameter('box_order', value='bogus')])


@pytest.mark.parametrize('param', ['box_order:=bogus', 'n_boxes:=0', 'scene:=nonexistent'])
def test_a_bad_start_up_parameter_is_one_line_not_a_traceback(param):
    import subprocess
    import sys

    code = ('import sys; from softhand_planner.ros.planner_node import main; '
            f'sys.exit(main(["planner_node", "--ros-args", "-p", "{param}"]))')
    run = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60)
    assert run.returncode == 2, run.stderr
    assert 'Traceback' not in run.stderr and param.split(':=')[0] in run.stderr


def test_object_paths_are_read_only_inside_object_dirs(graph, tmp_path, monkeypatch):
    """Any ROS peer can send a request: a mesh path is read only inside the object_dirs folders."""
    import trimesh
    from rclpy.parameter import Parameter

    from softhand_planner.ros.planner_node import PlannerNode

    node, client_node = graph
    mesh = tmp_path / 'meshes' / 'block.obj'
    mesh.parent.mkdir()
    trimesh.creation.box((0.05, 0.04, 0.06)).export(mesh)
    assert len(_call(client_node, str(mesh), Pose()).plan.poses) == 0      # object_dirs '' by default
    with pytest.raises(ValueError, match='not inside object_dirs'):
        node.plan(str(mesh), node._settings())
    # by default the user's softhand data folder is allowed
    monkeypatch.setenv('XDG_DATA_HOME', str(tmp_path / 'xdg'))
    user_mesh = tmp_path / 'xdg' / 'softhand' / 'block.obj'
    user_mesh.parent.mkdir(parents=True)
    trimesh.creation.box((0.05, 0.04, 0.06)).export(user_mesh)
    assert node.plan(str(user_mesh), node._settings())[1]
    allowed = PlannerNode(parameter_overrides=[Parameter('object_dirs', value=str(mesh.parent))])
    try:
        _, cands = allowed.plan(str(mesh), allowed._settings())
        assert cands
        with pytest.raises(ValueError, match='not inside object_dirs'):   # no way out by '..'
            allowed.plan(str(mesh.parent / '..' / 'meshes' / '..' / 'block.obj'), allowed._settings())
    finally:
        allowed.destroy_node()
