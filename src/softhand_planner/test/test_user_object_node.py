"""planner_node's filter_grasps for a user's mesh given by path, over real DDS: the grasps built from
one file are served for a moved and renamed copy of it (the same content), not for an edited one, and
not for a file outside object_dirs."""

import shutil

import pytest
import trimesh

rclpy = pytest.importorskip('rclpy')
from planner_graph import call_get_plan, planner_graph  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from test_scene_filter import OBJECT  # noqa: E402
from test_scene_filter_node import HeldFactory, shelf_candidates  # noqa: E402

from softhand_planner.database.builder import TrialConfig, build  # noqa: E402

pytestmark = pytest.mark.ros


@pytest.fixture(scope='module')
def graph(tmp_path_factory):
    root = tmp_path_factory.mktemp('objects')
    built = root / 'built' / 'tea_box.obj'
    built.parent.mkdir()
    trimesh.creation.box(extents=(0.05, 0.08, 0.03)).export(str(built))
    db = tmp_path_factory.mktemp('db') / 'grasps.sqlite'
    build(db, [str(built)], config=TrialConfig('softhand'), workers=0, factory=HeldFactory(),
          candidates_fn=shelf_candidates, progress=False)
    with planner_graph('user_object_client', parameter_overrides=[
            Parameter('grasp_db', value=str(db)), Parameter('object_dirs', value=str(root))]) as g:
        yield g, root, built


def test_a_moved_copy_is_served_an_edited_one_and_one_outside_object_dirs_are_not(graph, tmp_path):
    (_, client_node), root, built = graph
    moved = root / 'elsewhere' / 'my_box.obj'
    moved.parent.mkdir()
    shutil.copy(built, moved)
    assert len(call_get_plan(client_node, 'filter_grasps', str(moved), OBJECT, 30.0).plan.poses) == 1
    edited = root / 'elsewhere' / 'my_box_v2.obj'
    trimesh.creation.box(extents=(0.05, 0.08, 0.031)).export(str(edited))
    assert call_get_plan(client_node, 'filter_grasps', str(edited), OBJECT, 30.0).plan.poses == []
    outside = tmp_path / 'tea_box.obj'
    shutil.copy(built, outside)
    assert call_get_plan(client_node, 'filter_grasps', str(outside), OBJECT, 30.0).plan.poses == []
