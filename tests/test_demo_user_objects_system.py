"""`./softhand demo --objects FILE ...`: a user's mesh on the shelf, end to end. Its grasps are labelled
into the run's own database by real trials, the three nodes run the task on it, and the summary
names it by its path. A copy of the file under another name is the same object to that database."""

import json
import os
import subprocess
import sys

import pytest
import trimesh

from softhand_planner.database.grasp_db import GraspDB
from softhand_task.launch.demo import ensure_database

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.mark.timeout(900)
def test_the_demo_runs_on_a_users_mesh_by_its_path(tmp_path):
    mesh = tmp_path / 'tea_box.obj'
    trimesh.creation.box(extents=(0.06, 0.09, 0.2)).export(mesh)
    out = tmp_path / 'out'
    cmd = [sys.executable, '-m', 'softhand_task.launch.demo', '--objects', str(mesh), 'soap_bar',
           '--max-candidates', '8', '--seed', '1', '--no-pictures', '--no-record', '--json',
           '--out', str(out)]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=840, env=dict(os.environ))
    assert run.returncode == 0, run.stderr[-4000:]
    result = json.loads(run.stdout)
    db = out / 'user_grasps.sqlite'
    assert result['db']['path'] == str(db) and result['db']['rebuilt']
    assert sorted(o['object'] for o in result['objects']) == sorted([str(mesh), 'soap_bar'])
    assert result['state'] == 'done' and result['sim_s'] > 0, result['reason']
    with GraspDB(db, readonly=True) as g:
        trials = {s['object_id']: s['trials'] for s in g.stats('softhand')}
    assert len(trials) == 2 and all(n == 8 for n in trials.values()), trials
    moved = tmp_path / 'elsewhere' / 'renamed.obj'
    moved.parent.mkdir()
    moved.write_bytes(mesh.read_bytes())
    again = ensure_database(db, rebuild=False, objects=[str(moved), 'soap_bar'])
    assert again['fresh'], again['problems']
