"""The profile launcher supervises real processes: output, node death, ends_profile, Ctrl-C."""

import io
import os
import signal
import stat
import sys
import threading
import time

import pytest

from softhand_task.launch.launcher import PROFILES, NodeProcess, launch, parse_overrides


def _script(tmp_path, name, body):
    path = tmp_path / name
    path.write_text(f'#!{sys.executable}\n{body}\n')
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return path


def _resolver(tmp_path):
    return lambda package, executable: tmp_path / executable


def test_parse_overrides():
    assert parse_overrides(['seed:=3', 'gui:=false']) == {'seed': '3', 'gui': 'false'}
    with pytest.raises(ValueError):
        parse_overrides(['seed=3'])


def test_command_takes_only_accepted_overrides():
    n = NodeProcess('p', 'e', 'n', {'scene': 'shelf'}, accepts=frozenset({'seed'}))
    cmd = n.command('/x/e', {'seed': '4', 'other': '1'})
    assert cmd == ['/x/e', '--ros-args', '-p', 'scene:=shelf', '-p', 'seed:=4']


def test_profiles_name_installed_executables():
    exes = {'sim_node', 'teleop_keyboard', 'teleop_joy', 'planner_node', 'task_node'}
    for profile in PROFILES.values():
        for node in profile:
            assert node.executable in exes


def test_ends_profile_status_and_stops_the_others(tmp_path):
    _script(tmp_path, 'server', 'import time\nprint("server up", flush=True)\ntime.sleep(60)')
    _script(tmp_path, 'task',
            'import time, sys\ntime.sleep(0.5)\nprint("task done", flush=True)\nsys.exit(3)')
    profile = [NodeProcess('p', 'server', 'server'), NodeProcess('p', 'task', 'task', ends_profile=True)]
    out = io.StringIO()
    t0 = time.monotonic()
    rc = launch(profile, resolve=_resolver(tmp_path), out=out, stop_timeout=3.0)
    assert rc == 3
    assert time.monotonic() - t0 < 10
    text = out.getvalue()
    assert '[server] server up' in text and '[task] task done' in text


def test_a_dying_node_fails_the_profile(tmp_path):
    _script(tmp_path, 'server', 'import time\ntime.sleep(60)')
    _script(tmp_path, 'bad', 'import sys\nsys.exit(7)')
    profile = [NodeProcess('p', 'server', 'server'), NodeProcess('p', 'bad', 'bad')]
    rc = launch(profile, resolve=_resolver(tmp_path), out=io.StringIO(), stop_timeout=3.0)
    assert rc == 7


def test_sigint_stops_every_node(tmp_path):
    pidfile = tmp_path / 'pids'
    body = (f'import os, time\nopen({str(pidfile)!r}, "a").write(f"{{os.getpid()}}\\n")\n'
            'time.sleep(60)')
    _script(tmp_path, 'a', body)
    _script(tmp_path, 'b', body)
    profile = [NodeProcess('p', 'a', 'a'), NodeProcess('p', 'b', 'b')]
    threading.Timer(1.5, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
    rc = launch(profile, resolve=_resolver(tmp_path), out=io.StringIO(), stop_timeout=3.0)
    assert rc == 0
    pids = [int(x) for x in pidfile.read_text().split()]
    assert len(pids) == 2
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_record_adds_a_recorder_started_first(tmp_path):
    from softhand_task.launch.launcher import with_recorder

    profile = with_recorder(PROFILES['shelf'], tmp_path / 'run.mcap')
    assert profile[0].executable == 'recorder' and profile[0].params['out'] == str(tmp_path / 'run.mcap')
    assert profile[1:] == PROFILES['shelf']
    _script(tmp_path, 'recorder', 'import sys, time\nprint("rec", *sys.argv[1:], flush=True)\ntime.sleep(60)')
    _script(tmp_path, 'task', 'import time\ntime.sleep(0.5)')
    out = io.StringIO()
    rc = launch([NodeProcess('p', 'task', 'task', ends_profile=True)], [f'record:={tmp_path}/x.mcap'],
                resolve=_resolver(tmp_path), out=out, stop_timeout=3.0)
    assert rc == 0
    assert f'[recorder] rec --ros-args -p out:={tmp_path}/x.mcap' in out.getvalue()


# the values the profiles had on their command lines before they moved into their parameters files
PROFILE_VALUES = {
    'shelf': {'sim_node': {'scene': 'shelf', 'real_time_factor': 0.0, 'lockstep': True},
              'planner_node': {'use_sim_time': True, 'clearance': -0.003},
              'task_node': {'use_sim_time': True, 'lockstep': True, 'rehearsal_workers': -1}},
    'balls': {'sim_node': {'scene': 'balls', 'real_time_factor': 0.0, 'lockstep': True},
              'planner_node': {'use_sim_time': True, 'scene': 'balls', 'clearance': -0.003,
                               'avoid_objects': False},
              'task_node': {'use_sim_time': True, 'lockstep': True, 'scene': 'balls',
                            'rehearsal_workers': -1}},
    'teleop': {'sim_node': {'scene': 'basket', 'real_time_factor': 1.0}},
    'teleop_joy': {'sim_node': {'scene': 'basket', 'real_time_factor': 1.0}},
}


def test_the_parameters_files_keep_the_profiles_values():
    import yaml

    from softhand_task.launch.launcher import params_file_path

    for name, profile in PROFILES.items():
        files = {n.params_file for n in profile if n.params_file}
        assert files == {f'{name}.yaml'}
        doc = yaml.safe_load(params_file_path(f'{name}.yaml').read_text())
        got = {key.rsplit('/', 1)[-1]: value['ros__parameters'] for key, value in doc.items()}
        assert got == PROFILE_VALUES[name]
        for key in doc:
            assert key.startswith('/**/'), f'{key}: the keys match the node in any namespace'
        for value in got.values():
            for v in value.values():
                assert type(v) in (bool, int, float, str)


def test_command_has_the_file_then_namespace_remaps_and_parameters():
    from softhand_task.launch.launcher import params_file_path

    n = NodeProcess('p', 'e', 'n', {'a': '1'}, accepts=frozenset({'seed'}), params_file='shelf.yaml',
                    remaps={'joint_states': 'hand/joint_states'})
    assert n.command('/x/e', {'seed': '2'}, namespace='/left') == [
        '/x/e', '--ros-args', '--params-file', str(params_file_path('shelf.yaml')), '-r', '__ns:=/left',
        '-r', 'joint_states:=hand/joint_states', '-p', 'a:=1', '-p', 'seed:=2']
    assert NodeProcess('p', 'e', 'n').command('/x/e', {}) == ['/x/e']


def test_viewer_adds_a_live_view(tmp_path):
    _script(tmp_path, 'viewer', 'import time\nprint("viewing", flush=True)\ntime.sleep(60)')
    _script(tmp_path, 'task', 'import time\ntime.sleep(0.5)')
    out = io.StringIO()
    rc = launch([NodeProcess('p', 'task', 'task', ends_profile=True)], ['viewer:=true'],
                resolve=_resolver(tmp_path), out=out, stop_timeout=3.0)
    assert rc == 0 and '[viewer] viewing' in out.getvalue()


def test_a_profile_file_gives_the_dry_run_its_node_parameters():
    from softhand_task.launch.launcher import profile_parameters

    assert profile_parameters('balls.yaml', 'planner_node')['avoid_objects'] is False
    assert profile_parameters('shelf.yaml', 'planner_node') == PROFILE_VALUES['shelf']['planner_node']
    assert profile_parameters('shelf.yaml', 'no_such_node') == {}
