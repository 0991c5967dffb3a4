"""`./softhand demo balls`: the competition's ball task over ROS (simulator, planner and task as separate
processes, lock-step) on a small scene of four balls, judged from the simulator's state; and the dry run
of the same scene twice, for its determinism."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from softhand_sim.world.scenes import build_scene
from softhand_task.launch.demo import BALLS_DB

pytestmark = [pytest.mark.ros, pytest.mark.slow]

BALLS = ['ball_070#0', 'ball_075#1', 'ball_080#2', 'ball_085#3']   # at seed 1: apart on the box's floor


def _in_box(position, box) -> bool:
    return box.x[0] <= position[0] <= box.x[1] and box.y[0] <= position[1] <= box.y[1] and position[2] < 0.3


@pytest.mark.timeout(900)
def test_the_ball_demo_moves_balls_into_the_second_box(tmp_path):
    out = tmp_path / 'out'
    cmd = [sys.executable, '-m', 'softhand_task.launch.demo', 'balls', '--objects', *BALLS, '--seed', '1',
           '--no-pictures', '--no-record', '--no-rebuild', '--json', '--out', str(out)]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=840, env=dict(os.environ))
    assert run.returncode == 0, run.stderr[-4000:]
    result = json.loads(run.stdout)
    assert result['db']['path'] == str(BALLS_DB) and result['db']['fresh'], result['db']
    assert result['state'] == 'done', result['reason']
    # the simulator's poses of the balls as the task last saw them, against the scene's box
    box = build_scene('balls', objects=BALLS, seed=1).regions['box']
    summary = json.loads((out / 'summary_seed1.json').read_text())   # the task's own file
    last = summary['snapshots'][-1]['objects']
    in_box = sorted(k for k, p in last.items() if _in_box(p[:3], box))
    assert len(in_box) >= 2, (in_box, result['reason'])
    assert sorted(summary['placed_objects']) == in_box
    assert result['score'] == len(in_box)   # +1 a ball, none dropped outside
    assert result['max_score'] == len(BALLS)


@pytest.mark.timeout(600)
def test_a_ball_run_is_a_function_of_its_seed():
    from softhand_task.rehearsal import dry_run
    from softhand_task.rehearsal.pool import RehearsalPool

    with RehearsalPool(2) as pool:
        runs = [dry_run.run_seed(0, BALLS_DB, pool, scene='balls', objects=BALLS[:2], max_sim=120)
                for _ in range(2)]
    a, b = runs
    assert a['transitions'] == b['transitions'] and a['score'] == b['score']
    for k in a['final_poses']:
        assert np.allclose(a['final_poses'][k], b['final_poses'][k], atol=1e-9), k
