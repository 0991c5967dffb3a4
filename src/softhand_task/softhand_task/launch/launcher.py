"""Scripted startup of the softhand graph: profiles of nodes run as separate processes.

ROS 2 launch is not available with the PyPI wheels, so this module does the part of it the project
needs: start every node of a profile as its own process (executables resolved through the ament index,
exactly as `ros2 run` does), prefix their output with the node name, stop them all on Ctrl-C or SIGTERM,
and stop the rest when a node exits. The exit status is non-zero when a node died (exited non-zero
without being asked to stop); when a node marked ``ends_profile`` exits, its status is the profile's.
A profile's node parameters are in its ros__parameters file (config/<profile>.yaml, installed in
share/softhand_task/config), which ros2 run and ros2 launch read as they are; ``namespace:=/NS`` runs
a profile in a namespace, ``record:=FILE.mcap`` adds a recorder of the whole graph, ``viewer:=true``
a live view of it for Foxglove. No rclpy import:
this is process supervision only.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import selectors
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field


@dataclass(frozen=True)
class NodeProcess:
    """One node of a profile: package, executable, its parameters file, parameters and remappings."""

    package: str
    executable: str
    name: str
    params: dict = field(default_factory=dict)
    # parameter names this node takes from the command line (`./softhand launch shelf seed:=3`)
    accepts: frozenset = frozenset()
    # when this node exits the whole profile stops with its exit status (a task that finished)
    ends_profile: bool = False
    # a node that reads the keyboard keeps the terminal's standard input
    needs_stdin: bool = False
    # a ros__parameters file of softhand_task's config/ (installed in share/softhand_task/config)
    params_file: str = ''
    namespace: str = ''
    remaps: dict = field(default_factory=dict)

    def command(self, exe_path, overrides: dict, namespace: str = '') -> list:
        """The node's command line: its parameters file, then its namespace (``namespace``, else its
        own), remappings and parameters (``params``, then the accepted overrides; they win over the
        file)."""
        params = {**self.params, **{k: v for k, v in overrides.items() if k in self.accepts}}
        ros = ['--params-file', str(params_file_path(self.params_file))] if self.params_file else []
        ns = namespace or self.namespace
        if ns:
            ros += ['-r', f'__ns:={ns}']
        ros += [a for k, v in self.remaps.items() for a in ('-r', f'{k}:={v}')]
        ros += [a for k, v in params.items() for a in ('-p', f'{k}:={v}')]
        return [str(exe_path), '--ros-args', *ros] if ros else [str(exe_path)]


def params_file_path(name: str) -> pathlib.Path:
    """A parameters file of softhand_task's share/softhand_task/config (where ros2 launch finds it)."""
    from ament_index_python.packages import get_package_share_directory

    return pathlib.Path(get_package_share_directory('softhand_task')) / 'config' / name


def _pick_profile(params_file: str) -> list:
    """Simulator, planner and task on sim time, lock-step (the shelf's and the balls' profiles)."""
    return [
        NodeProcess('softhand_sim', 'sim_node', 'sim', params_file=params_file,
                    accepts=frozenset({'seed', 'real_time_factor', 'gui', 'hand', 'objects', 'lockstep',
                                       'engine'})),
        NodeProcess('softhand_planner', 'planner_node', 'planner', params_file=params_file,
                    accepts=frozenset({'seed', 'hand', 'grasp_db', 'engine'})),
        NodeProcess('softhand_task', 'task_node', 'task', params_file=params_file,
                    accepts=frozenset({'seed', 'autostart', 'max_attempts', 'rehearse', 'rehearse_confirm',
                                       'lockstep', 'rehearsal_workers', 'engine'}),
                    ends_profile=True),
    ]


def profile_parameters(params_file: str, node: str) -> dict:
    """The ros__parameters a profile's file gives ``node`` (its '/**/node' key), for code that plays a
    node's part without ROS (the dry-run parts)."""
    import yaml

    data = yaml.safe_load(params_file_path(params_file).read_text(encoding='utf-8')) or {}
    return dict((data.get(f'/**/{node}') or {}).get('ros__parameters') or {})


# Each profile's node parameters are in its ros__parameters file, config/<profile>.yaml.
PROFILES = {
    # The competition's simulation task 2: the shelf.
    'shelf': _pick_profile('shelf.yaml'),
    # The competition's simulation task 1: the balls.
    'balls': _pick_profile('balls.yaml'),
    # Hand-in-hand: a person drives the hand in the basket scene with the keyboard.
    'teleop': [
        NodeProcess('softhand_sim', 'sim_node', 'sim', params_file='teleop.yaml',
                    accepts=frozenset({'seed', 'gui', 'hand', 'real_time_factor'})),
        NodeProcess('softhand_sim', 'teleop_keyboard', 'teleop',
                    accepts=frozenset({'speed', 'turn'}), needs_stdin=True),
    ],
    # Drive the hand with any sensor_msgs/Joy source (a joystick driver publishing /joy).
    'teleop_joy': [
        NodeProcess('softhand_sim', 'sim_node', 'sim', params_file='teleop_joy.yaml',
                    accepts=frozenset({'seed', 'gui', 'hand'})),
        NodeProcess('softhand_sim', 'teleop_joy', 'teleop_joy'),
    ],
}

# `record:=FILE.mcap` on any profile: this node, started first, records the whole graph into FILE
RECORDER = NodeProcess('softhand_sim', 'recorder', 'recorder')
RECORD_ARG = 'record'
# `viewer:=true` on any profile: this node serves the whole graph to Foxglove (ws://127.0.0.1:8765)
VIEWER = NodeProcess('softhand_sim', 'viewer', 'viewer')
VIEWER_ARG = 'viewer'
# `namespace:=/NS` on any profile: every node runs in that namespace (its parameters file still applies)
NAMESPACE_ARG = 'namespace'


def with_recorder(profile, path, exclude: str | None = None) -> list:
    """The profile with a recorder of every topic started before its nodes (it subscribes to each
    topic as it appears; latched ones are received whenever it comes). exclude: topics left out."""
    params = {'out': str(pathlib.Path(path).resolve())}
    if exclude is not None:
        params['exclude'] = exclude
    return [dataclasses.replace(RECORDER, params=params), *profile]


def parse_overrides(extra_args) -> dict:
    """`name:=value` pairs from the command line; anything else is an error."""
    overrides = {}
    for a in extra_args or []:
        if ':=' not in a:
            raise ValueError(f'launch arguments are name:=value, got {a!r}')
        k, v = a.split(':=', 1)
        overrides[k] = v
    return overrides


def find_executable(package: str, executable: str) -> pathlib.Path:
    """Resolve an executable exactly as `ros2 run` does.

    The first AMENT_PREFIX_PATH entry that registers the package in the ament index is its prefix; the
    executable is a file of that exact name with the executable bit anywhere under <prefix>/lib/<pkg>/.
    """
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = pathlib.Path(get_package_prefix(package))
    except PackageNotFoundError:
        raise LookupError(f'package {package!r} not found in AMENT_PREFIX_PATH '
                         f'({os.environ.get("AMENT_PREFIX_PATH", "")!r})') from None
    base = prefix / 'lib' / package
    matches = sorted(p for p in base.rglob(executable)
                     if p.is_file() and os.access(p, os.X_OK)) if base.is_dir() else []
    if not matches:
        available = sorted(p.name for p in base.rglob('*') if p.is_file() and os.access(p, os.X_OK)) \
            if base.is_dir() else []
        raise LookupError(f'no executable {executable!r} in package {package!r} '
                         f'(available: {", ".join(available) or "none"})')
    if len(matches) > 1:
        raise LookupError(f'several executables named {executable!r}: '
                         + ', '.join(map(str, matches)))
    return matches[0]


class _Stop(Exception):
    pass


def launch(profile, extra_args=(), resolve=find_executable, stop_timeout: float = 8.0,
           out=sys.stdout) -> int:
    """Run a profile until Ctrl-C, SIGTERM, a node's death, or the exit of an ``ends_profile`` node."""
    # start, watch and stop read best in one place: the stop path must see every process started
    try:
        overrides = parse_overrides(extra_args)
    except ValueError as e:
        print(f'softhand launch: {e}', file=sys.stderr)
        return 2
    if RECORD_ARG in overrides:
        profile = with_recorder(profile, overrides.pop(RECORD_ARG))
    if overrides.pop(VIEWER_ARG, 'false').strip().lower() in ('true', '1', 'on', 'yes'):
        profile = [*profile, VIEWER]
    namespace = overrides.pop(NAMESPACE_ARG, '')
    unknown = set(overrides) - set().union(*(n.accepts for n in profile))
    if unknown:
        print(f'softhand launch: no node of this profile takes {", ".join(sorted(unknown))}', file=sys.stderr)
        return 2

    try:
        exes = {n.name: resolve(n.package, n.executable) for n in profile}
    except LookupError as e:
        print(f'softhand launch: {e} (was the workspace built?)', file=sys.stderr)
        return 2

    def on_signal(signum, frame):
        raise _Stop(signal.Signals(signum).name)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    procs: dict[str, subprocess.Popen] = {}
    sel = selectors.DefaultSelector()
    status = 0
    try:
        for node in profile:
            cmd = node.command(exes[node.name], overrides, namespace)
            print(f'[launch] {node.name}: {" ".join(cmd)}', file=out, flush=True)
            p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                 stdin=None if node.needs_stdin else subprocess.DEVNULL,
                                 bufsize=0, env=os.environ.copy())
            procs[node.name] = p
            sel.register(p.stdout, selectors.EVENT_READ, node.name)
        by_name = {n.name: n for n in profile}
        buffers = {name: b'' for name in procs}
        while True:
            for key, _ in sel.select(timeout=0.2):
                name = key.data
                chunk = os.read(key.fileobj.fileno(), 65536)
                if not chunk:
                    sel.unregister(key.fileobj)
                    continue
                buffers[name] += chunk
                *lines, buffers[name] = buffers[name].split(b'\n')
                for line in lines:
                    out.write(f'[{name}] {line.decode(errors="replace")}\n')
                out.flush()
            for name, p in procs.items():
                rc = p.poll()
                if rc is None:
                    continue
                if by_name[name].ends_profile:
                    print(f'[launch] {name} finished with status {rc}; stopping the others', file=out)
                    status = rc
                else:
                    print(f'[launch] {name} died with status {rc}; stopping the others', file=out)
                    status = rc or 1
                raise _Stop(name)
    except _Stop as why:
        if str(why) in ('SIGINT', 'SIGTERM'):
            print(f'[launch] {why}: stopping all nodes', file=out, flush=True)
    finally:
        _stop_all(procs, stop_timeout, out)
        for s, h in old.items():
            signal.signal(s, h)
    return status


def _stop_all(procs, timeout, out):
    alive = [p for p in procs.values() if p.poll() is None]
    for p in alive:
        p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout
    for p in alive:
        try:
            p.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.terminate()
            try:
                p.wait(2.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    for name, p in procs.items():
        rest = p.stdout.read() if p.stdout else b''
        for line in rest.decode(errors='replace').splitlines():
            out.write(f'[{name}] {line}\n')
    out.flush()
