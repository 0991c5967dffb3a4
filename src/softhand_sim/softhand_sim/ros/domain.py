"""A private ROS_DOMAIN_ID per process tree, and stopping node processes (no rclpy import).

Two runs on one machine on the same domain hear each other (a test's task node would steer a demo's
hand). ``reserve_ros_domain`` takes a free domain through ROS's own coordinator (domain_coordinator,
the lock launch_testing and colcon test use: a port bound per domain), held for the life of the
calling process, and exports it, so every node process started afterwards inherits it; discovery
stays on localhost. Tests (every conftest) and the demo use it, so they never collide with each other
nor with another ROS test suite on the machine. ``stop_process`` stops a node process as Ctrl-C would;
``cpu_seconds`` is a process's sign of life for waits that must detect a hung peer, not a slow one.
"""

from __future__ import annotations

import os
import signal
import subprocess

import domain_coordinator

_held = []   # the coordinator's reservations, released when the process exits


def reserve_ros_domain(first: int = 1, last: int = 100) -> int:
    """Reserve a free ROS_DOMAIN_ID in [first, last] for this process and export it.

    Sets ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST in os.environ, so child
    processes (nodes started by system tests or the demo) inherit the same isolated domain. The
    reservation ends when the process exits. RuntimeError when every domain of the range is taken.
    """
    if not 1 <= first <= last <= 100:
        raise ValueError(f'ROS domain range must satisfy 1 <= first <= last <= 100 (the coordinator\'s '
                         f'range), got [{first}, {last}]')
    n = last - first + 1
    tries = iter(range(100))
    start = os.getpid() % n      # processes started together try different domains first

    def selector():
        return first + (start + next(tries)) % n
    reservation = domain_coordinator.domain_id(selector)
    try:
        domain = reservation.__enter__()
    except (RuntimeError, StopIteration):
        raise RuntimeError(f'no free ROS_DOMAIN_ID in [{first}, {last}]: domain_coordinator found every '
                           'one in use') from None
    _held.append(reservation)
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_LOCALHOST_ONLY', None)
    return domain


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


def cpu_seconds(pid: int) -> float:
    """CPU time (user + system) the process has used, in s (Linux /proc); nan once it is gone.

    A peer starting or working on a starved machine gains CPU time slowly but surely; one that is dead
    or blocked gains none. Waits count their timeout from the last time this grew.
    """
    try:
        with open(f'/proc/{pid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
    except (OSError, ValueError, IndexError):
        return float('nan')
