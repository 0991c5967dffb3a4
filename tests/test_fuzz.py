"""The hostile-input suite generated from interfaces_doc/ (softhand_task.benchmarks.fuzz_bench), its
quick subset: every node survives its subscriptions' hostile fields and floods, concurrent service
calls and every refused parameter write, answers afterwards with finite outputs at its rates, counts
the messages it refused, and prints no traceback."""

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
    zero = poses['pose.orientation=zero'].pose.orientation
    assert (zero.x, zero.y, zero.z, zero.w) == (0.0, 0.0, 0.0, 0.0)
    assert 'pose.orientation=unnormalised' in poses


def test_a_non_finite_output_is_found_wherever_it_sits():
    from geometry_msgs.msg import Pose, PoseArray
    from sensor_msgs.msg import JointState

    from softhand_task.benchmarks.fuzz_outputs import nonfinite_fields

    arr = PoseArray(poses=[Pose(), Pose()])
    assert nonfinite_fields(arr) == []
    arr.poses[1].orientation.z = math.inf
    assert nonfinite_fields(arr) == ['poses[1].orientation.z']
    assert nonfinite_fields(JointState(name=['a', 'b'], position=[0.0, math.nan])) == ['position[1]']


@pytest.mark.parametrize('node', sorted(SPECS))
def test_every_node_survives_its_hostile_inputs(node):
    r = fuzz_node(SPECS[node], quick=True)
    assert r['ok'], {k: r[k] for k in ('alive', 'answers', 'failures', 'output_tail')}
    assert r['cases'] >= 20 and not r['accepted'], r
    for sub in SPECS[node]['subscriptions']:      # every refusal the spec promises was counted
        if sub.get('rejections'):
            assert r['rejections_counted'][sub['name']] > 0, r['rejections_counted']


def test_start_up_values_are_the_refused_ones():
    from softhand_task.benchmarks.fuzz_startup import startup_values

    spec = {'name': 'rate', 'type': 'double', 'range': [0.0, 10.0, 0.0], 'read_only': True, 'default': 1.0}
    texts = dict(startup_values(spec))
    assert texts == {'a value of the wrong type': 'wrong', 'below its range': '-0.01',
                     'above its range': '10.01', 'NaN': '.nan'}   # a read-only default is no case


@pytest.mark.parametrize('node', sorted(SPECS))
def test_every_node_refuses_bad_start_up_values_in_one_line(node):
    from softhand_task.benchmarks.fuzz_startup import fuzz_startup

    r = fuzz_startup(SPECS[node], quick=True)
    assert r['startup_cases'] >= 1, r
    assert not r['startup_crashes'] and not r['startup_accepted'], r
