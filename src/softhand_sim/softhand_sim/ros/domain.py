"""A private ROS_DOMAIN_ID per process tree, and stopping node processes (no rclpy import).

Two runs on one machine on the same domain hear each other (a test's task node would steer a demo's
hand). ``reserve_ros_domain`` takes a free domain, held by an exclusive lock file for the life of the
calling process, and exports it, so every node process started afterwards inherits it; discovery
stays on localhost. Tests (every conftest) and the demo use it. ``stop_process`` stops a node
process as Ctrl-C would.
"""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import tempfile

_LOCK_DIR = os.path.join(tempfile.gettempdir(), 'softhand_ros_domains')
_held = []


def reserve_ros_domain(first: int = 1, last: int = 101) -> int:
    """Reserve a free ROS_DOMAIN_ID in [first, last] for this process and export it.

    Sets ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST in os.environ, so child
    processes (nodes started by system tests or the demo) inherit the same isolated domain. The lock
    is released when the process exits. RuntimeError when every domain of the range is taken.
    """
    if not 0 <= first <= last <= 232:
        raise ValueError(f'ROS domain range must satisfy 0 <= first <= last <= 232, got [{first}, {last}]')
    os.makedirs(_LOCK_DIR, exist_ok=True)
    start = os.getpid() % (last - first + 1)
    for k in range(last - first + 1):
        domain = first + (start + k) % (last - first + 1)
        fd = os.open(os.path.join(_LOCK_DIR, f'{domain}.lock'), os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _held.append(fd)  # released when the process exits
        os.environ['ROS_DOMAIN_ID'] = str(domain)
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        os.environ.pop('ROS_LOCALHOST_ONLY', None)
        return domain
    raise RuntimeError(f'no free ROS_DOMAIN_ID in [{first}, {last}]: {_LOCK_DIR} holds all locks')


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
