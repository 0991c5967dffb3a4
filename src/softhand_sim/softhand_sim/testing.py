"""Test isolation helpers shared by every package's tests (no rclpy import).

Each test process takes its own ROS_DOMAIN_ID, reserved by an exclusive lock file, so that parallel
test processes (colcon test runs packages side by side) never hear each other; discovery stays on
localhost.
"""

import fcntl
import os
import tempfile

_LOCK_DIR = os.path.join(tempfile.gettempdir(), 'softhand_ros_domains')
_held = []


def reserve_ros_domain(first: int = 1, last: int = 101) -> int:
    """Reserve a free ROS_DOMAIN_ID in [first, last] for this process and export it.

    Sets ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST in os.environ, so child
    processes (nodes started by system tests) inherit the same isolated domain.
    """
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


def configure_pytest(config) -> None:
    """Register the project's markers (call from each conftest's pytest_configure)."""
    config.addinivalue_line('markers', 'slow: a test that takes more than about 10 s')
    config.addinivalue_line('markers', 'ros: a test that talks over DDS')
