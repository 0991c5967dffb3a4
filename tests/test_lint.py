"""Lint is part of the suite: ruff over the whole workspace (settings in pyproject.toml)."""

import pathlib
import re
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent


def test_ruff_is_clean():
    ruff = pathlib.Path(sys.executable).parent / 'ruff'
    r = subprocess.run([str(ruff), 'check', '--no-cache', 'src', 'tests', 'tools', 'conftest.py'],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def test_pure_cores_do_not_import_rclpy():
    """rclpy only in each package's ros/ room (and benchmarks that drive nodes): the cores stay testable
    without ROS (nav2 / ros2 demos style)."""
    offenders = []
    for path in (ROOT / 'src').glob('*/*/**/*.py'):
        package_dir = path.relative_to(ROOT / 'src').parts[1]
        if package_dir != path.relative_to(ROOT / 'src').parts[0]:   # tests and setup.py may use rclpy
            continue
        rooms = path.relative_to(ROOT / 'src').parts[2:-1]
        if rooms[:1] in (('ros',), ('benchmarks',)):   # the ROS face, and benchmarks that drive nodes
            continue
        text = path.read_text()
        if 'import rclpy' in text or 'from rclpy' in text:
            offenders.append(str(path.relative_to(ROOT)))
    assert not offenders, f'rclpy imported outside node modules: {offenders}'


def test_pybullet_only_behind_the_engine_boundary():
    """pybullet is imported by softhand_sim's engine/ room alone (a second engine goes beside it)."""
    offenders = []
    for path in (ROOT / 'src').glob('*/*/**/*.py'):
        parts = path.relative_to(ROOT / 'src').parts
        if parts[1] != parts[0] or parts[2] == 'engine':   # tests and setup.py may use pybullet
            continue
        if re.search(r'^\s*(import pybullet|from pybullet\w* import)', path.read_text(), re.M):
            offenders.append(str(path.relative_to(ROOT)))
    assert not offenders, f'pybullet imported outside softhand_sim/engine: {offenders}'


def test_every_project_import_resolves():
    """Each `from softhand_* import name` in the workspace names a module or an attribute that exists
    (a command such as `./softhand bench shelf` imports inside main(), where no other test reaches)."""
    import ast
    import importlib

    bad = []
    files = [p for pattern in ('src/*/*/**/*.py', 'src/*/test/*.py', 'tests/*.py', 'tools/*.py')
             for p in sorted(ROOT.glob(pattern))]
    for path in files:
        for node in ast.walk(ast.parse(path.read_text())):
            if not (isinstance(node, ast.ImportFrom) and node.module and node.module.startswith('softhand_')):
                continue
            try:
                module = importlib.import_module(node.module)
            except ImportError as e:
                bad.append(f'{path.relative_to(ROOT)}: {node.module}: {e}')
                continue
            for alias in node.names:
                if hasattr(module, alias.name):
                    continue
                try:
                    importlib.import_module(f'{node.module}.{alias.name}')
                except ImportError:
                    bad.append(f'{path.relative_to(ROOT)}: {alias.name} is not in {node.module}')
    assert not bad, bad
