"""ROS_DOMAIN_ID reservation through ROS's domain_coordinator: processes started together get
different domains, and a domain held by another ROS tool (its coordinator port bound) is skipped."""

import os
import socket
import subprocess
import sys

from domain_coordinator.impl import PORT_BASE

from softhand_sim.ros.domain import reserve_ros_domain

_HOLD = ('import sys, time; from softhand_sim.ros.domain import reserve_ros_domain; '
         'print(reserve_ros_domain(int(sys.argv[1]), int(sys.argv[2])), flush=True); time.sleep(5)')


def test_processes_started_together_get_different_domains():
    procs = [subprocess.Popen([sys.executable, '-c', _HOLD, '90', '99'], stdout=subprocess.PIPE, text=True)
             for _ in range(4)]
    try:
        domains = [int(p.stdout.readline()) for p in procs]
    finally:
        for p in procs:
            p.kill()
            p.wait()
    assert len(set(domains)) == 4 and all(90 <= d <= 99 for d in domains)


def test_a_domain_another_ros_tool_holds_is_skipped_and_exported():
    held = {}
    for d in range(80, 90):   # what launch_testing does for a domain it uses
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            s.bind(('', PORT_BASE + d))
            held[d] = s
        except OSError:       # held by another process of the suite already: skipped all the same
            s.close()
    assert held, 'every domain of 80-89 is held by other processes'
    free = max(held)          # the one domain of the range this test leaves free
    held.pop(free).close()
    before = os.environ['ROS_DOMAIN_ID']
    try:
        got = reserve_ros_domain(80, 89)
        assert got not in held and 80 <= got <= 89 and os.environ['ROS_DOMAIN_ID'] == str(got)
        assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    finally:
        os.environ['ROS_DOMAIN_ID'] = before   # the rest of this process keeps its own domain
        for s in held.values():
            s.close()
