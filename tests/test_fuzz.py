"""The hostile-input suite generated from interfaces_doc/ (softhand_task.benchmarks.fuzz_bench), its
quick subset: every node survives its subscriptions' hostile fields and floods, concurrent service
calls and every refused parameter write, answers afterwards, and prints no traceback."""

import math

import pytest

from softhand_sim.ros.interface_spec import load_spec
from softhand_task.benchmarks.fuzz_bench import ROOT, fuzz_node, hostile_messages

pytestmark = [pytest.mark.ros]
SPECS = load_spec(ROOT / 'interfaces_doc')


def test_the_cases_come_from_the_message_types():
    from sensor_msgs.msg import JointState

    paths = [p for p, _ in hostile_messages(JointState)]
    assert 'position=[nan, nan, nan]' in paths and 'header.frame_id=' + repr('') in paths
    assert any(p.startswith('header.stamp.sec=') for p in paths)     # nested messages too
    from geometry_msgs.msg import PoseStamped
    poses = dict(hostile_messages(PoseStamped))
    assert math.isnan(poses['pose.orientation.w=nan'].pose.orientation.w)


@pytest.mark.parametrize('node', sorted(SPECS))
def test_every_node_survives_its_hostile_inputs(node):
    r = fuzz_node(SPECS[node], quick=True)
    assert r['ok'], r
    assert r['cases'] >= 20 and not r['accepted'], r
