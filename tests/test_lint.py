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


# each engine's boundary modules in softhand_sim/engine/: they alone import that engine
ENGINE_BOUNDARY = {
    'pybullet': ('physics.py', 'spawn.py', 'render.py'),
    'mujoco': ('mujoco_engine.py', 'mujoco_spawn.py', 'mujoco_hand.py'),
}


def test_each_engine_only_behind_its_boundary():
    """pybullet is imported by softhand_sim/engine's pybullet modules alone, mujoco by its mujoco modules
    alone (everything else reaches an engine through a World: softhand_sim.engine)."""
    offenders = []
    for path in (ROOT / 'src').glob('*/*/**/*.py'):
        parts = path.relative_to(ROOT / 'src').parts
        if parts[1] != parts[0]:   # tests and setup.py may use an engine
            continue
        text = path.read_text()
        in_engine = parts[0] == 'softhand_sim' and parts[2:-1] == ('engine',)
        for engine, modules in ENGINE_BOUNDARY.items():
            if in_engine and path.name in modules:
                continue
            if re.search(rf'^\s*(import {engine}\b|from {engine}\w* import)', text, re.M):
                offenders.append(f'{path.relative_to(ROOT)} imports {engine}')
    assert not offenders, f'an engine imported outside its boundary modules: {offenders}'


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
