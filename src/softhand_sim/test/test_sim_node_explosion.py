"""sim_node in-process: a real blown-up physics step is reported on /diagnostics and the world reset;
the command checks (sim_world) and the twist/pose handling, without ROS where possible."""

import math
import time

import numpy as np
import pybullet as p
import pytest

from softhand_sim.emulator.sim_world import CommandError, Workspace, check_pose, check_synergy, check_twist
from softhand_sim.poses import Pose


def test_check_synergy():
    assert check_synergy(0.4) == (0.4, [])
    v, w = check_synergy(1.7)
    assert v == 1.0 and 'outside [0, 1]' in w[0]
    assert check_synergy(-2)[0] == 0.0
    for bad in (math.nan, math.inf, 'x', None):
        with pytest.raises(CommandError):
            check_synergy(bad)


def test_check_pose():
    ws = Workspace((-1, -1, 0), (1, 1, 1))
    pose, w = check_pose((0.1, 0.2, 0.3), (0, 0, 0, 2.0), 'world', ws)
    assert pose.quaternion.tolist() == [0, 0, 0, 1] and 'normalised' in w[0]
    pose, w = check_pose((5.0, 0.0, -1.0), (0, 0, 0, 1), '', ws)          # '' = world
    assert pose.position.tolist() == [1.0, 0.0, 0.0] and 'outside the workspace' in w[0]
    with pytest.raises(CommandError, match="frame 'map'"):
        check_pose((0, 0, 0.5), (0, 0, 0, 1), 'map', ws)
    with pytest.raises(CommandError, match='zero quaternion'):
        check_pose((0, 0, 0.5), (0, 0, 0, 0), 'world', ws)
    with pytest.raises(CommandError, match='not finite'):
        check_pose((0, math.nan, 0.5), (0, 0, 0, 1), 'world', ws)


def test_check_twist_frames_and_limits():
    base = Pose((0, 0, 0), (0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)))   # 90 deg about z
    v, w, warns = check_twist((0.1, 0, 0), (0, 0, 0), 'palm_link', 'palm_link', base, 0.5, 2.0)
    assert v == pytest.approx([0.0, 0.1, 0.0]) and not warns        # hand frame rotated into the world
    v, w, warns = check_twist((3.0, 4.0, 0), (0, 0, 10.0), 'world', 'palm_link', base, 0.5, 2.0)
    assert np.linalg.norm(v) == pytest.approx(0.5) and v[0] / v[1] == pytest.approx(0.75)
    assert np.linalg.norm(w) == pytest.approx(2.0) and len(warns) == 2
    with pytest.raises(CommandError, match='base_link'):
        check_twist((0, 0, 0.1), (0, 0, 0), 'base_link', 'palm_link', base, 0.5, 2.0)
    with pytest.raises(CommandError, match='not finite'):
        check_twist((0, 0, math.inf), (0, 0, 0), 'world', 'palm_link', base, 0.5, 2.0)


def test_a_huge_twist_is_scaled_to_the_limit_not_to_zero():
    """The norm of (1e300, 1e300, 1e300) overflows: the twist was warned as scaled down and then
    scaled to nothing, so the hand did not move."""
    v, w, warns = check_twist((1e300, 1e300, 1e300), (0, -1e308, 1e308), 'world', 'palm_link', Pose(),
                              0.5, 2.0)
    assert v == pytest.approx([0.5 / math.sqrt(3)] * 3) and len(warns) == 2
    assert w == pytest.approx([0.0, -math.sqrt(2), math.sqrt(2)])


@pytest.mark.ros
def test_blown_up_step_is_reported_and_the_world_reset():
    import sys

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.parameter import Parameter

    from softhand_sim.ros.sim_node import SimNode
    context = rclpy.context.Context()
    rclpy.init(context=context)
    # as sim_node's main(): the executor thread gets the GIL back from the free-running physics thread
    # within 1 ms (with the default 5 ms, after other tests in this process, creating the probe took
    # minutes while the physics thread ran)
    switch = sys.getswitchinterval()
    sys.setswitchinterval(0.001)
    probe = rclpy.create_node('explosion_probe', context=context)
    diags = []
    probe.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    node = SimNode(context=context, parameter_overrides=[
        Parameter('real_time_factor', value=0.0), Parameter('camera_rate', value=0.0),
        Parameter('scene', value='table'), Parameter('seed', value=2)])
    executor.add_node(node)
    try:
        end = time.monotonic() + 20
        while node.world.steps < 20 and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        start_poses = node.world.scene.object_poses
        world = node.world
        # a real blow-up: throw an object at 1e6 m/s (the loop checks the state every 10 steps)
        p.resetBaseVelocity(world.bodies.object_bodies[0], [1e6, 0, 0], [0, 0, 0], physicsClientId=world.cid)
        end = time.monotonic() + 20
        while node.explosions == 0 and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        assert node.explosions == 1, 'the blow-up was not detected'
        assert 'flew to' in node.last_explosion or 'exploded' in node.last_explosion
        end = time.monotonic() + 10
        while not any(d.status[0].level == DiagnosticStatus.ERROR for d in diags) and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        err = [d for d in diags if d.status[0].level == DiagnosticStatus.ERROR]
        assert err, 'no ERROR on /diagnostics'
        values = {kv.key: kv.value for kv in err[0].status[0].values}
        assert values['explosions'] == '1' and values['last_explosion']
        # the world was rebuilt with the same seed and keeps running
        steps = node.world.steps
        end = time.monotonic() + 10
        while node.world.steps < steps + 20 and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        assert node.world.steps >= steps + 20
        assert [q.as_list() for q in node.world.scene.object_poses] == [q.as_list() for q in start_poses]
        pos = node.world.object_poses()[0].position
        assert np.linalg.norm(pos - start_poses[0].position) < 0.05
    finally:
        node.close()
        executor.shutdown()
        node.destroy_node()
        probe.destroy_node()
        rclpy.try_shutdown(context=context)
        sys.setswitchinterval(switch)
