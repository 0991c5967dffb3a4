"""The run's report without ROS: snapshots, the summary, diagnostics values, the file written once."""

import json

from softhand_sim.poses import Pose
from softhand_sim.world.scenes import build_scene
from softhand_task.machine.report import RunReport
from softhand_task.machine.shelf_task import Observation, ShelfTask, TaskGeometry


def _task():
    task = ShelfTask(TaskGeometry.from_scene(build_scene('shelf', objects=[])))
    task.start()
    objects = {'soap': Pose((0.95, 0.0, 0.56)), 'drill': Pose((1.0, 0.1, 0.56))}
    task.update(Observation(0.0, 0.0, Pose((0.0, 0.0, 0.65)), objects))
    return task, objects


def test_summary_and_diagnostics():
    task, objects = _task()
    report = RunReport(task, 7)
    report.snapshot(1.23456, Pose((0.1, 0.2, 0.3)), 0.123456, objects)
    report.snapshot(2.0, None, 0.0, {})
    assert report.snapshots[0] == {'t': 1.235, 'state': 'select', 'object': '',
                                   'wrist': [0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0], 'synergy': 0.123,
                                   'objects': {'drill': objects['drill'].as_list(),
                                               'soap': objects['soap'].as_list()}}
    assert report.snapshots[1]['wrist'] is None
    budget = {'planning_wall_s': 1.0}
    s = report.summary(12.34567, 3.21098, [{'object': 'soap'}], [{'rank': 1}], budget)
    assert list(s) == ['state', 'reason', 'score', 'placed', 'placed_objects', 'objects', 'seed', 'sim_time',
                       'task_wall_s', 'transitions', 'rehearsals', 'choices', 'time', 'snapshots']
    assert (s['state'], s['seed'], s['sim_time'], s['task_wall_s'], s['placed']) == ('select', 7, 12.346,
                                                                                     3.211, 0)
    assert s['transitions'] == [[0.0, 'wait', 'select', 'started']]
    assert s['rehearsals'] == [{'object': 'soap'}] and s['choices'] == [{'rank': 1}] and s['time'] is budget
    assert [o['object'] for o in s['objects']] == ['drill', 'soap']
    d = report.diagnostics(12.34567, 3.21098, budget)
    assert d == {'state': 'select', 'score': 0, 'placed': 0, 'objects': 2, 'current_object': '',
                 'attempts': 0, 'sim_time': 12.35, 'wall_time': 3.21, 'planning_wall_s': 1.0}


def test_the_file_is_written_once(tmp_path):
    task, _ = _task()
    path = tmp_path / 'out' / 'summary.json'
    report = RunReport(task, 0, str(path))
    assert report.write({'score': 5}) is None and report.written
    assert json.loads(path.read_text()) == {'score': 5}
    assert report.write({'score': 10}) is None
    assert json.loads(path.read_text()) == {'score': 5}
    assert not (tmp_path / 'out' / 'summary.json.tmp').exists()


def test_no_path_writes_nothing_and_a_bad_path_says_why(tmp_path):
    task, _ = _task()
    quiet = RunReport(task, 0)
    assert quiet.write({}) is None and quiet.written
    (tmp_path / 'file').write_text('')
    bad = RunReport(task, 0, str(tmp_path / 'file' / 'summary.json'))
    why = bad.write({})
    assert why.startswith('could not write the summary to ') and bad.written
