"""A launch profile's ros__parameters file, read by a real node run in a namespace, as `./softhand
launch shelf namespace:=/left` (and ros2 run --params-file) start it."""

import pytest
from rcl_interfaces.srv import GetParameters

from harness import RESEND, Probe
from softhand_sim.ros.domain import stop_process
from softhand_task.launch.launcher import PROFILES, find_executable

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.fixture
def probe():
    p = Probe('params_probe')
    yield p
    p.close()


@pytest.mark.timeout(120)
def test_sim_node_takes_the_shelf_file_in_a_namespace(probe, tmp_path):
    import subprocess

    node = next(n for n in PROFILES['shelf'] if n.executable == 'sim_node')
    cmd = node.command(find_executable(node.package, node.executable), {'seed': '3'}, namespace='/left')
    log = tmp_path / 'sim_node.log'
    proc = subprocess.Popen(cmd + ['-p', 'camera_rate:=0.0'], stdout=log.open('wb'),
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        client = probe.node.create_client(GetParameters, '/left/sim_node/get_parameters')
        names = ['scene', 'real_time_factor', 'lockstep', 'seed']
        reply = probe.call(client, GetParameters.Request(names=names), timeout=60.0, resend=RESEND)
        values = [reply.values[0].string_value, reply.values[1].double_value, reply.values[2].bool_value,
                  reply.values[3].integer_value]
        assert values == ['shelf', 0.0, True, 3]
        probe.wait_for(lambda: '/left/joint_states' in dict(probe.node.get_topic_names_and_types()), 30,
                       'sim_node\'s topics in the namespace')
    finally:
        rc = stop_process(proc)
        assert rc == 0, log.read_text(errors='replace')[-2000:]
