"""Lint is part of the suite: ruff over the whole workspace (settings in pyproject.toml)."""

import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent


def test_ruff_is_clean():
    ruff = pathlib.Path(sys.executable).parent / 'ruff'
    r = subprocess.run([str(ruff), 'check', '--no-cache', 'src', 'tests', 'tools', 'conftest.py'],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def test_pure_cores_do_not_import_rclpy():
    """The algorithm modules stay testable without ROS (nav2 / ros2 demos style)."""
    offenders = []
    for path in (ROOT / 'src').glob('*/*/**/*.py'):
        package_dir = path.relative_to(ROOT / 'src').parts[1]
        if package_dir != path.relative_to(ROOT / 'src').parts[0]:   # tests and setup.py may use rclpy
            continue
        if path.stem.endswith('_node') or path.stem.startswith('teleop_') or path.stem == 'node_common':
            continue
        text = path.read_text()
        if 'import rclpy' in text or 'from rclpy' in text:
            offenders.append(str(path.relative_to(ROOT)))
    assert not offenders, f'rclpy imported outside node modules: {offenders}'
