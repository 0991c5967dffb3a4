"""The second engine: the same hands, law and grasp trials on MuJoCo."""

import math

import numpy as np
import pytest

from softhand_sim.benchmarks.emulator_bench import TILTED, box, cylinder, side_grasp
from softhand_sim.emulator.contact_torques import ContactTorqueMap
from softhand_sim.emulator.grasp_trial import GraspTrialWorld
from softhand_sim.emulator.hand_emulator import HandEmulator
from softhand_sim.engine import as_world, check_engine, make_world
from softhand_sim.hand import softhand, write_urdf
from softhand_sim.hand.model import load_hand_model
from softhand_sim.poses import Pose
from softhand_sim.world.objects import get_object


def run(em, seconds):
    for _ in range(int(round(seconds / em.control_dt))):
        em.control_step()


def free_closure(engine, model, sigma, seconds=1.2):
    world = make_world(engine)
    try:
        em = HandEmulator(world, model, TILTED)
        em.command_synergy(sigma)
        run(em, seconds)
        q, dq = em.underactuated_state()
        names, qa, _, _ = em.joint_state()
        em.close()
    finally:
        world.close()
    return q, dq, dict(zip(names, qa))


def test_engine_names_are_checked():
    assert check_engine('mujoco') == 'mujoco'
    with pytest.raises(ValueError, match='known engines: pybullet, mujoco'):
        make_world('ode')
    w = make_world('mujoco')
    assert as_world(w) is w and w.engine == 'mujoco' and w.physics_dt == 0.001


def test_contact_force_on_a_resting_box_carries_its_weight():
    """pybullet's tuple layout and sign rule: the force on A sums to the box's weight, upward, and the
    plane gets the opposite."""
    w = make_world('mujoco')
    plane = w.load_plane(0.5)
    body = w.spawn_primitive('box', (0.1, 0.1, 0.1), 1.0, Pose((0.0, 0.0, 0.05)))
    for _ in range(200):
        w.step()

    def force_on(a):
        f = np.zeros(3)
        for c in w.contact_points(a):
            n, fn, f1, d1, f2, d2 = (np.array(c[7]), c[9], c[10], np.array(c[11]), c[12], np.array(c[13]))
            s = 1.0 if np.dot(np.cross(d1, d2), n) >= 0 else -1.0
            f += fn * n + s * (f1 * d1 + f2 * d2)
        return f
    assert force_on(body) == pytest.approx([0.0, 0.0, 9.81], abs=0.02)
    assert force_on(plane) == pytest.approx([0.0, 0.0, -9.81], abs=0.02)
    assert w.body_pose(body).position[2] == pytest.approx(0.05, abs=0.002)


@pytest.mark.parametrize('name', ['softhand', 'threefinger'])
def test_free_closure_matches_the_law_and_pybullet(name):
    """Without contact q = q_rest + D sigma (clamped to limits) within 0.02 rad on MuJoCo, the same as
    pybullet's within 0.01 rad; the matched halves follow their partners; the synergy servo reads
    sigma."""
    m = load_hand_model(name)
    ref = np.array([m.free_closure(0.6)[n] for n in m.underactuated])
    q_mj, dq_mj, all_mj = free_closure('mujoco', m, 0.6)
    q_pb, _, _ = free_closure('pybullet', m, 0.6)
    assert np.abs(q_mj - ref).max() < 0.02
    assert np.abs(q_mj - q_pb).max() < 0.01
    assert np.abs(dq_mj).max() < 0.05
    for mm, u in m.matched_to.items():
        assert abs(all_mj[mm] - all_mj[u]) < 0.005
    assert all_mj[m.synergy_joint] == pytest.approx(0.6, abs=0.01)


def test_2016_parameters_settle_each_flexion_joint_at_0439(tmp_path):
    text = softhand.generate(softhand.SoftHandParams.original_2016())
    m = load_hand_model(write_urdf(text, 'h16', tmp_path))
    q, _, _ = free_closure('mujoco', m, 1.0, 1.5)
    flex = [k for k, n in enumerate(m.underactuated) if 'abd' not in n]
    assert np.abs(q[flex] - 0.439).max() < 0.02


def test_threefinger_hand_builds_with_its_bodies_and_joints():
    m = load_hand_model('threefinger')
    w = make_world('mujoco')
    em = HandEmulator(w, m, Pose((0.0, 0.0, 0.5)))
    physical = [n for n in m.movable_joints if n not in m.actuated]
    assert w.model.njnt == len(physical) + 1                 # the hinges and the palm's free joint
    assert w.model.neq == 1 + len(m.matched_to)              # the palm weld and the rolling pairs
    assert sum(len(lk.shapes) for lk in m.links.values()) == w.model.ngeom
    assert em.base_pose().position == pytest.approx([0.0, 0.0, 0.5], abs=1e-9)
    run(em, 0.5)
    assert em.base_pose().position == pytest.approx([0.0, 0.0, 0.5], abs=1e-4)   # the weld holds it


@pytest.fixture(scope='module')
def world():
    w = GraspTrialWorld('softhand', engine='mujoco')
    yield w
    w.close()


def test_grasp_lifts_a_box_by_contact_alone(world):
    r = world.run(box(), side_grasp(0.028, 0.0, toward_fingers=0.04))
    assert r.success and r.reason == 'held' and not r.exploded
    assert r.object_rise > 0.15 and r.hand_rise == pytest.approx(0.2, abs=0.005)
    assert r.contact_count >= 3 and 0.0 <= r.peak_penetration < 0.005 and r.slip < 0.05


class _ContactPointsOnly:
    """A MuJoCo hand without its solver's J^T f: the contact-torque map sums its contact points."""

    def __init__(self, hand):
        self._hand = hand

    def __getattr__(self, name):
        if name == 'contact_force_reader':
            raise AttributeError(name)
        return getattr(self._hand, name)


def test_contact_torques_from_the_solver_match_the_contact_points(world):
    """tau_c = J^T f over MuJoCo's contact rows equals the map's sum over the contact points (pybullet's
    way: per-link wrenches, joint axes through their points) in a held grasp."""
    pairs = []

    def on_step(phase, em):
        if phase == 'hold' and len(pairs) < 3:
            points = ContactTorqueMap(em.model, _ContactPointsOnly(em.hand), em.law.A, 1)
            pairs.append((np.array(em.contact_map.compute()), np.array(points.compute())))
    r = world.run(box(), side_grasp(0.028, 0.0, toward_fingers=0.04), on_step=on_step)
    assert r.success and len(pairs) == 3
    for solver, summed in pairs:
        assert np.abs(solver).max() > 0.05             # the fingers press on the box
        assert solver == pytest.approx(summed, abs=1e-6)


def test_missed_grasp_fails_and_the_world_repeats_itself(world):
    """A reused world repeats a fresh one bit for bit (the state saved with nothing touching)."""
    far = world.run(cylinder(), side_grasp(0.12, 0.0, toward_fingers=0.045))
    assert not far.success and far.reason.startswith('dropped')
    good = side_grasp(0.033, 0.0, toward_fingers=0.04)
    a = world.run(cylinder(), good).as_dict()
    with GraspTrialWorld('softhand', engine='mujoco') as fresh:
        b = fresh.run(cylinder(), good).as_dict()
    a.pop('wall_time')
    b.pop('wall_time')
    assert a == b and a['success']


def test_mesh_object_of_convex_pieces_is_grasped(world):
    """pybullet's mug from the object library: its cached convex pieces as MuJoCo meshes."""
    mug = get_object('pb_mug')
    r = world.run(mug, side_grasp(0.05, 0.0, yaw=math.pi / 2, toward_fingers=0.04))
    assert r.success and not r.exploded and r.object_rise > 0.15


def test_an_object_away_from_the_origin_rests_where_it_was_spawned():
    """The inertial frame sits at the object's frame wherever it is spawned (an unset MjSpec ipos took
    the body's position: objects off the origin then tumbled away)."""
    w = make_world('mujoco')
    w.load_plane(0.8)
    obj = get_object('large_clamp')
    pose = Pose((0.7, -0.4, obj.rest_pose().position[2]), obj.rest_pose().quaternion)
    body = obj.spawn(w, pose)
    for _ in range(500):
        w.step()
    moved = w.body_frame_pose(body).position - pose.position
    assert np.abs(moved[:2]).max() < 0.002 and abs(moved[2]) < 0.005
    assert w.body_pose(body).position == pytest.approx(w.body_frame_pose(body).position, abs=1e-9)


def test_sim_world_runs_the_shelf_on_mujoco():
    """SimWorld(engine='mujoco'): the scene's objects settle where they were placed, as on pybullet, the
    hand closes, and a restart repeats the run."""
    from softhand_sim.emulator.sim_world import SimWorld

    w = SimWorld('softhand', 'shelf', seed=0, engine='mujoco')
    try:
        placed = [p.position for p in w.scene.object_poses]
        w.command_synergy(1.0)
        for _ in range(60):
            w.step()
        for p, q in zip(placed, w.object_poses()):
            assert np.abs(q.position - p).max() < 0.01
        first = w.emulator.joint_state()[1]
        poses = list(w.scene.object_poses)
        w.restart(poses, w.scene.hand_start)
        w.command_synergy(1.0)
        for _ in range(60):
            w.step()
        assert w.emulator.joint_state()[1] == first
        with pytest.raises(NotImplementedError):
            w.render(32, 32)
    finally:
        w.close()


def test_scene_objects_at_rest_sleep_and_wake_when_moved():
    """A MuJoCo scene world lets its objects at rest sleep (no contacts to solve) but never the hand; an
    object whose pose is set wakes and falls; a restart from the same poses repeats the run to the bit
    whatever slept before it. Grasp trial worlds keep every body awake."""
    from softhand_sim.emulator.sim_world import SimWorld

    w = SimWorld('softhand', 'shelf', seed=0, engine='mujoco')
    try:
        m, d = w.world.compiled()
        hand_tree = int(m.body_treeid[m.body(w.emulator.hand.pfx + w.model.base_link).id])

        def record(steps):
            out = []
            for _ in range(steps):
                w.step()
                out.append((w.emulator.joint_state()[1], [p.position.tolist() for p in w.object_poses()]))
            return out

        first = record(50)
        asleep = [t for t in range(m.ntree) if d.tree_asleep[t] >= 0]
        assert hand_tree not in asleep and len(asleep) == len(w.bodies.object_bodies)
        body = w.bodies.object_bodies[0]
        lifted = w.object_poses()[0]
        lifted = Pose(lifted.position + [0.0, 0.0, 0.03], lifted.quaternion)
        w.world.reset_body(body, lifted)
        record(20)
        assert w.object_poses()[0].position[2] < lifted.position[2] - 0.01   # woken: it fell
        w.restart(list(w.scene.object_poses), w.scene.hand_start)
        assert record(50) == first
    finally:
        w.close()
    trial = GraspTrialWorld(load_hand_model('softhand'), engine='mujoco')
    try:
        assert not trial.world.sleep
    finally:
        trial.close()


@pytest.mark.ros
def test_sim_node_runs_on_mujoco_without_camera_topics():
    """sim_node's read-only engine parameter: engine:=mujoco steps the same scene headless, with no
    camera topics (the pictures are pybullet's); an unknown engine is refused at start-up."""
    import sys
    import time

    import rclpy
    from rclpy.parameter import Parameter

    from softhand_sim.ros.sim_node import SimNode
    context = rclpy.context.Context()
    rclpy.init(context=context)
    switch = sys.getswitchinterval()
    sys.setswitchinterval(0.001)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    node = None
    try:
        with pytest.raises(ValueError, match='unknown physics engine'):
            SimNode(context=context, parameter_overrides=[Parameter('engine', value='ode')])
        node = SimNode(context=context, parameter_overrides=[
            Parameter('engine', value='mujoco'), Parameter('real_time_factor', value=0.0),
            Parameter('scene', value='table'), Parameter('gui', value='auto')])
        executor.add_node(node)
        end = time.monotonic() + 20
        while node.world.steps < 30 and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        assert node.world.steps >= 30 and node.world.engine == 'mujoco'
        assert node.camera_pub is None and node.camera_info_pub is None
        topics = {name for name, _ in node.get_publisher_names_and_types_by_node('sim_node', '/')}
        assert '/camera/image_raw' not in topics and '/object_poses' in topics
        assert node.get_parameter('engine').value == 'mujoco'
        placed = [p.position for p in node.world.scene.object_poses]
        for p, q in zip(placed, node.world.object_poses()):
            assert np.abs(q.position - p).max() < 0.01
    finally:
        if node is not None:
            node.close()
            executor.shutdown()
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        sys.setswitchinterval(switch)


def test_threefinger_grasp_lifts_a_box_on_both_engines():
    """The second hand needs no engine-specific file: the same grasp lifts on pybullet and MuJoCo."""
    for engine in ('pybullet', 'mujoco'):
        with GraspTrialWorld('threefinger', engine=engine) as w:
            r = w.run(box(), side_grasp(0.03, 0.0, toward_fingers=0.0))
        assert r.success and not r.exploded and r.object_rise > 0.15, (engine, r.reason)
