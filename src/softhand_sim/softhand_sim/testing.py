"""Test isolation helpers shared by every package's tests (no rclpy import).

Each test process takes its own ROS_DOMAIN_ID (softhand_sim.ros_domain.reserve_ros_domain, re-exported
here), reserved by an exclusive lock file, so that parallel test processes (colcon test runs packages
side by side) and a demo running at the same time never hear each other; discovery stays on localhost.
"""

import signal
import subprocess

from softhand_sim.ros_domain import reserve_ros_domain

__all__ = ['configure_pytest', 'reserve_ros_domain', 'stop_process']


def stop_process(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """Stop a node process as Ctrl-C would (SIGINT), then kill it if it does not exit in `timeout` s."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return proc.returncode


def configure_pytest(config) -> None:
    """Register the project's markers (call from each conftest's pytest_configure)."""
    config.addinivalue_line('markers', 'slow: a test that takes more than about 10 s')
    config.addinivalue_line('markers', 'ros: a test that talks over DDS')
