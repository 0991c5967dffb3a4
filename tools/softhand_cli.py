"""The subcommands of ./softhand, run inside the prepared environment (venv, colcon install sourced).

Kept free of rclpy: it only resolves executables and starts processes.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import subprocess
import sys
import xml.etree.ElementTree as ET

ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGES = ('softhand_sim', 'softhand_planner', 'softhand_task')
# the system tests' pytest processes, run side by side: (name, pytest targets)
SYSTEM_STREAMS = (('system_shelf', ('tests/test_shelf_system.py', 'tests/test_demo_user_objects_system.py')),
                  ('system', ('tests', '--ignore=tests/test_shelf_system.py',
                              '--ignore=tests/test_demo_user_objects_system.py')))

# bench NAME -> module with main(argv) (and its arguments, BENCH_ARGS); each prints one JSON object with
# --json.
BENCHMARKS = {
    'emulator': 'softhand_sim.benchmarks.emulator_bench',
    'teleop': 'softhand_sim.benchmarks.teleop_bench',
    'mvbb': 'softhand_planner.benchmarks.mvbb_bench',
    'db': 'softhand_planner.benchmarks.db_bench',
    'objects': 'softhand_planner.benchmarks.objects_bench',
    'shelf': 'softhand_task.benchmarks.shelf_bench',
    'balls': 'softhand_task.benchmarks.shelf_bench',
    'fuzz': 'softhand_task.benchmarks.fuzz_bench',
    'record': 'softhand_task.benchmarks.record_bench',
    'faults': 'softhand_task.benchmarks.fault_bench',
}


def _exec(package: str, executable: str, argv, cmd: str = 'run') -> int:
    """Replace this process by an installed executable, resolved as `ros2 run` does."""
    from softhand_task.launch.launcher import find_executable

    try:
        exe = find_executable(package, executable)
    except LookupError as e:
        print(f'softhand {cmd}: {e}', file=sys.stderr)
        return 2
    os.execv(str(exe), [str(exe), *argv])
    return 0  # not reached


def cmd_run(args) -> int:
    return _exec(args.package, args.executable, args.args)


def cmd_launch(args) -> int:
    from softhand_task.launch.launcher import PROFILES, launch

    if args.profile not in PROFILES:
        print(f'softhand launch: unknown profile {args.profile!r}; profiles: {", ".join(sorted(PROFILES))}',
              file=sys.stderr)
        return 2
    return launch(PROFILES[args.profile], extra_args=args.args)


def _exec_node(executable: str, params: dict, cmd: str) -> int:
    """Replace this process by one of softhand_sim's nodes with these parameters."""
    return _exec('softhand_sim', executable,
                 ['--ros-args', *[a for k, v in params.items() for a in ('-p', f'{k}:={v}')]], cmd)


def cmd_record(args) -> int:
    if not args.out.endswith('.mcap'):
        print(f'softhand record: the bag is one .mcap file, got --out {args.out}', file=sys.stderr)
        return 2
    params = {'out': os.path.abspath(args.out), 'topics': ','.join(args.topics)}
    if args.exclude is not None:
        params['exclude'] = ','.join(args.exclude)
    if args.no_tf:
        params['tf'] = 'false'
    return _exec_node('recorder', params, 'record')


def cmd_play(args) -> int:
    if not os.path.isfile(args.bag):
        print(f'softhand play: no bag file {args.bag}', file=sys.stderr)
        return 2
    if not args.rate >= 0:
        print('softhand play: --rate must be >= 0', file=sys.stderr)
        return 2
    return _exec_node('player', {'bag': os.path.abspath(args.bag), 'rate': args.rate,
                                 'topics': ','.join(args.topics or [])}, 'play')


def cmd_picture(args) -> int:
    return subprocess.call([sys.executable, '-m', 'softhand_sim.recording.bag_picture', *args.args])


BENCH_ARGS = {'balls': ('--scene', 'balls')}   # the ball task's seeds on the shelf benchmark


def cmd_bench(args) -> int:
    if args.name not in BENCHMARKS:
        print(f'softhand bench: unknown benchmark {args.name!r}; benchmarks: {", ".join(BENCHMARKS)}',
              file=sys.stderr)
        return 2
    argv = [*(['--json'] if args.json else []), *BENCH_ARGS.get(args.name, ()), *args.args]
    return subprocess.call([sys.executable, '-m', BENCHMARKS[args.name], *argv])


def cmd_demo(args) -> int:
    return subprocess.call([sys.executable, '-m', 'softhand_task.launch.demo', *args.args])


def _junit_counts(paths) -> dict:
    total = {'tests': 0, 'failures': 0, 'errors': 0, 'skipped': 0}
    for path in paths:
        try:
            root = ET.parse(path).getroot()
        except (ET.ParseError, OSError):
            continue
        suites = [root] if root.tag == 'testsuite' else root.findall('testsuite')
        for s in suites:
            for k in total:
                total[k] += int(s.get(k, 0))
    return total


def cmd_test(args) -> int:
    """Package unit tests through `colcon test` (colcon.meta gives their pytest arguments) and, beside
    them, the system tests in tests/ with pytest. Fails when any test fails or when no test ran."""
    os.chdir(ROOT)
    extra = list(args.args)
    results = ROOT / 'build' / 'softhand-test-results'
    results.mkdir(parents=True, exist_ok=True)
    for old in results.glob('*.xml'):
        old.unlink()

    # The system tests spend much of their time waiting on DDS and on lock-step peers, the package
    # tests mostly on one core: they run side by side (each test process in its own ROS domain), the
    # shelf's system tests (the longest, a seed replayed on one core) in a stream of their own; the
    # streams' output is kept in files and printed after the package tests'.
    streams = []
    try:
        for name, targets in SYSTEM_STREAMS:
            junit, log_path = results / f'{name}.xml', results / f'{name}.log'
            print(f'== system tests ({" ".join(targets)}) started beside the package tests; output: '
                  f'{log_path} ==', flush=True)
            with open(log_path, 'wb') as log:
                streams.append((name, junit, log_path, subprocess.Popen(
                    [sys.executable, '-m', 'pytest', *targets, '-v', '-rfEs', f'--junitxml={junit}', *extra],
                    stdout=log, stderr=subprocess.STDOUT)))
        print('== package tests (colcon test) ==', flush=True)
        colcon = [str(pathlib.Path(sys.executable).parent / 'colcon'), '--log-base', 'log', 'test',
                  '--event-handlers', 'console_direct+']
        if extra:
            colcon += ['--pytest-args', *extra]
        rc_colcon = subprocess.call(colcon)
        rc_sys = [proc.wait() for *_, proc in streams]
    except BaseException:
        for *_, proc in streams:
            proc.kill()
        raise
    for name, _, log_path, _ in streams:
        print(f'== system tests: {name} ==', flush=True)
        sys.stdout.buffer.write(log_path.read_bytes())
        sys.stdout.flush()

    xmls = [ROOT / 'build' / p / 'pytest.xml' for p in PACKAGES] + [junit for _, junit, *_ in streams]
    c = _junit_counts(p for p in xmls if p.exists())
    failed = c['failures'] + c['errors']
    passed = c['tests'] - failed - c['skipped']
    print(f'\nsofthand test: colcon exit {rc_colcon}, system tests exit {", ".join(map(str, rc_sys))}')
    print(f'{passed} passed, {failed} failed, {c["skipped"]} skipped')
    if c['tests'] == 0:
        print('softhand test: no test ran: that is a failure', file=sys.stderr)
        return 1
    # a stream whose tests a -k filter left out collects none (pytest's 5): the count above decides
    if rc_colcon != 0 or any(rc not in (0, 5) for rc in rc_sys) or failed:
        return 1
    return 0


def cmd_env(args) -> int:
    for key in ('VIRTUAL_ENV', 'PATH', 'AMENT_PREFIX_PATH', 'PYTHONPATH', 'LD_LIBRARY_PATH',
                'ROS_AUTOMATIC_DISCOVERY_RANGE', 'RMW_IMPLEMENTATION'):
        if key in os.environ:
            print(f'export {key}="{os.environ[key]}"')
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog='softhand', description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest='cmd', required=True)
    s = sub.add_parser('demo', help='the shelf-picking demo (./softhand demo --help)', add_help=False)
    s.add_argument('args', nargs=argparse.REMAINDER)
    s.set_defaults(func=cmd_demo)
    s = sub.add_parser('test', help='the whole test suite; extra args go to pytest', add_help=False)
    s.add_argument('args', nargs=argparse.REMAINDER)
    s.set_defaults(func=cmd_test)
    s = sub.add_parser('run', help='run an installed executable as `ros2 run PKG EXE` does')
    s.add_argument('package')
    s.add_argument('executable')
    s.add_argument('args', nargs=argparse.REMAINDER)
    s.set_defaults(func=cmd_run)
    s = sub.add_parser('launch', help='start a profile of nodes as separate processes')
    s.add_argument('profile')
    s.add_argument('args', nargs=argparse.REMAINDER, help='extra arguments, e.g. seed:=3')
    s.set_defaults(func=cmd_launch)
    s = sub.add_parser('record', help='record topics of the graph (default: all) into an MCAP bag, with TF')
    s.add_argument('topics', nargs='*', help='topics to record (default: every topic)')
    s.add_argument('--out', required=True, help='the bag file, FILE.mcap (must not exist)')
    s.add_argument('--exclude', nargs='*', help='topics left out (default: /parameter_events)')
    s.add_argument('--no-tf', action='store_true', help='do not compute /tf and /tf_static')
    s.set_defaults(func=cmd_record)
    s = sub.add_parser('play', help='publish a recorded bag again on its topics, with /clock')
    s.add_argument('bag', help='FILE.mcap')
    s.add_argument('--rate', type=float, default=1.0, help='speed: 1 as recorded, 0 as fast as possible')
    s.add_argument('--topics', nargs='*', help='only these topics (default: every recorded topic)')
    s.set_defaults(func=cmd_play)
    s = sub.add_parser('picture', help='a PNG of a recorded bag: frames re-posed from it, synergy and palm '
                       'height over time (./softhand picture --help)', add_help=False)
    s.add_argument('args', nargs=argparse.REMAINDER)
    s.set_defaults(func=cmd_picture)
    s = sub.add_parser('bench', help='run a benchmark: ' + ', '.join(BENCHMARKS))
    s.add_argument('name')
    s.add_argument('--json', action='store_true', help='print one JSON object')
    s.add_argument('args', nargs=argparse.REMAINDER)
    s.set_defaults(func=cmd_bench)
    s = sub.add_parser('env', help='print export lines for the project environment')
    s.set_defaults(func=cmd_env)
    # Options meant for the program behind a subcommand (demo --json, test -k x) pass through untouched.
    args, unknown = p.parse_known_args(argv)
    if unknown:
        if not hasattr(args, 'args'):
            p.error(f'unrecognized arguments: {" ".join(unknown)}')
        args.args = [*unknown, *args.args]
    try:
        return args.func(args)
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
