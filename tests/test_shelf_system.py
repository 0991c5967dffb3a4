"""The shelf task end to end with real node processes (sim_node, planner_node, task_node) over DDS.

The verdict comes from the simulator's own scene topic, never from the task's belief. The planner
serves the shipped demo grasp database (softhand_task.launch.demo.DEMO_DB) through filter_grasps.
"""

import json
import time

import pytest
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from harness import Probe, running
from softhand_sim.ros.common import objects_from_scene
from softhand_sim.world.scenes import build_scene
from softhand_task.launch.demo import DEMO_DB
from softhand_task.machine.shelf_task import TaskGeometry
from softhand_task.ros.task_node import LATCHED, SCENE_QOS

pytestmark = [pytest.mark.ros, pytest.mark.slow]

GEOM = TaskGeometry.from_scene(build_scene('shelf', objects=[]))
SMALL_SCENE = 'large_clamp,soap_bar'   # both have grasps in the shipped database that are free at seed 1
PLANNER = {'use_sim_time': True, 'grasp_db': str(DEMO_DB), 'clearance': -0.003}   # as the shelf profile


@pytest.fixture
def probe():
    p = Probe('shelf_probe')
    yield p
    p.close()


def _watch(probe):
    seen = {'state': [], 'objects': {}}
    probe.node.create_subscription(String, 'state', lambda m: seen['state'].append(m.data), LATCHED)
    probe.node.create_subscription(
        MarkerArray, 'scene', lambda m: seen['objects'].update(objects_from_scene(m)), SCENE_QOS)
    return seen


def _wait_exit(probe, proc, timeout, what):
    probe.wait_for(lambda: not proc.alive(), timeout, what)
    return proc.proc.returncode


SIM = {'scene': 'shelf', 'objects': SMALL_SCENE, 'seed': 1, 'real_time_factor': 0.0, 'camera_rate': 0.0,
       'lockstep': True}   # as the shelf profile


def _run_small_scene(probe, tmp_path, cpus=None):
    """One run of the task on the small scene, its nodes (and the rehearsal workers the task spawns)
    pinned to ``cpus`` if given: (summary, the simulator's last object poses)."""
    summary = tmp_path / 'summary.json'
    seen = _watch(probe)
    with running('softhand_sim', 'sim_node', params=SIM, cpus=cpus), \
            running('softhand_planner', 'planner_node', params=PLANNER, cpus=cpus), \
            running('softhand_task', 'task_node', params={'use_sim_time': True, 'autostart': True,
                                                          'max_attempts': 5, 'lockstep': True,
                                                          'summary_path': str(summary)}, cpus=cpus) as task:
        rc = _wait_exit(probe, task, 400.0, 'the task to finish')
        assert rc == 0, task.output()[-4000:]
        probe.spin_for(1.0)
        objs = dict(seen['objects'])
    assert seen['state'] and seen['state'][-1].startswith('done')
    for sub in list(probe.node.subscriptions):
        probe.node.destroy_subscription(sub)
    return json.loads(summary.read_text()), objs


@pytest.mark.timeout(1200)
def test_objects_end_in_the_box_by_the_simulators_state_and_a_seed_replays_under_load(probe, tmp_path,
                                                                                      graph_bag):
    """The second run of the seed has every node pinned to one core (the CPU made scarce: four
    processes and the rehearsal worker on one core): lock-step and rehearsals bounded in sim time make
    it the same run, only slower."""
    assert DEMO_DB.exists(), f'the shipped grasp database {DEMO_DB} is missing: run ./softhand demo once'
    (tmp_path / 'a').mkdir()
    (tmp_path / 'b').mkdir()
    s, objs = _run_small_scene(probe, tmp_path / 'a')
    assert set(objs) == {'large_clamp', 'soap_bar'}
    in_box = sorted(k for k, p in objs.items() if GEOM.in_box(p.position))
    assert s['state'] == 'done', s['reason']
    assert in_box, f'no object in the box by the simulator; task says {s["objects"]}'
    assert s['score'] == 5 * len(in_box)
    assert sorted(r['object'] for r in s['objects'] if r['result'] == 'placed') == in_box
    assert s['rehearsals'] and all(c['rank'] is not None for c in s['choices'] if c['object'] in in_box)
    # the same seed again with the CPU made scarce: the same run, to the transition times and the poses
    s2, objs2 = _run_small_scene(probe, tmp_path / 'b', cpus='0')
    assert s2['transitions'] == s['transitions']
    key = [(r['object'], r['grasp'], r['outcome'], r['sim_s']) for r in s['rehearsals']]
    assert [(r['object'], r['grasp'], r['outcome'], r['sim_s']) for r in s2['rehearsals']] == key
    assert s2['choices'] == s['choices']
    assert s2['sim_time'] == s['sim_time']
    final = {k: p.position.tolist() for k, p in objs.items()}
    assert {k: p.position.tolist() for k, p in objs2.items()} == final


@pytest.mark.timeout(400)
def test_killing_the_planner_mid_task_ends_cleanly_never_hangs(probe, tmp_path, graph_bag):
    summary = tmp_path / 'summary.json'
    seen = _watch(probe)
    with running('softhand_sim', 'sim_node', params=SIM), \
            running('softhand_planner', 'planner_node', params=PLANNER) as planner, \
            running('softhand_task', 'task_node', params={
                'use_sim_time': True, 'autostart': True, 'summary_path': str(summary), 'lockstep': True,
                'planner_timeout': 5.0, 'planner_retries': 2}) as task:
        probe.wait_for(lambda: any(s in ('parking', 'aligning') for s in seen['state']), 240.0,
                       'the task to start an attempt')
        planner.kill()
        t0 = time.monotonic()
        rc = _wait_exit(probe, task, 300.0, 'the task to end without its planner')
        assert time.monotonic() - t0 < 300.0
    s = json.loads(summary.read_text())
    # either the planner was not needed any more (done) or the task failed cleanly naming it
    assert (rc, s['state']) in ((0, 'done'), (1, 'failed')), s
    if s['state'] == 'failed':
        assert 'planner' in s['reason']
    assert seen['state'][-1].startswith(s['state'])
