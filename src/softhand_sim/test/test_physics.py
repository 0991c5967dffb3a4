import math

import numpy as np
import pybullet as pb
import pytest

from softhand_sim.engine import physics, spawn
from softhand_sim.poses import Pose


@pytest.fixture
def client():
    cid = physics.make_client()
    yield cid
    physics.disconnect(cid)


def test_client_settings(client):
    params = pb.getPhysicsEngineParameters(physicsClientId=client)
    assert params['fixedTimeStep'] == pytest.approx(0.001)
    assert params['numSolverIterations'] == physics.SOLVER_ITERATIONS
    assert params['gravityAccelerationZ'] == pytest.approx(-9.81)


@pytest.mark.parametrize('slope_deg, yaw_deg', [(20.0, 0.0), (25.0, 70.0)])
def test_contact_forces_with_friction_sign_rule_balance_gravity(client, slope_deg, yaw_deg):
    """A box held on a slope by friction alone: the summed contact forces on it (normal + signed
    friction, as the emulator computes them) must cancel its weight, whichever body is A."""
    a, yaw = math.radians(slope_deg), math.radians(yaw_deg)
    tilt = Pose((0, 0, 0), pb.getQuaternionFromEuler([a, 0.0, yaw]))
    ramp = spawn.spawn_primitive(client, 'box', (0.6, 0.6, 0.02), 0.0, tilt, friction=1.0)
    n = tilt.rotation()[:, 2]
    mass = 0.3
    box = spawn.spawn_primitive(client, 'box', (0.05, 0.05, 0.05), mass,
                                  Pose(0.036 * n, tilt.quaternion), friction=1.0)
    for _ in range(400):
        physics.step(client)
    def total(a, b):
        return np.sum([physics.contact_force_on_a(c) for c in physics.contact_points(client, a, b)], axis=0)
    on_box, on_ramp = total(box, ramp), total(ramp, box)
    weight = np.array([0.0, 0.0, -9.81 * mass])
    assert np.linalg.norm(on_box + weight) < 0.03 * 9.81 * mass
    assert np.linalg.norm(on_ramp - weight) < 0.03 * 9.81 * mass
    # friction carries a real share of the load on a slope: leaving it out would be wrong
    normal_only = np.sum([np.multiply(c[7], c[9]) for c in physics.contact_points(client, box, ramp)], axis=0)
    assert np.linalg.norm(normal_only + weight) > 0.2 * 9.81 * mass


def test_body_frame_pose_follows_a_reused_body_id(client):
    """The inertial frame read once per body is dropped with it: a new body given the removed one's
    id reads its own."""
    def body(turn):
        q = pb.getQuaternionFromEuler([0.0, 0.0, turn])
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.05, 0.02, 0.01], physicsClientId=client)
        return pb.createMultiBody(0.2, col, basePosition=[0.0, 0.0, 1.0],
                                  baseInertialFramePosition=[0.01, 0, 0], baseInertialFrameOrientation=q,
                                  physicsClientId=client)

    a = body(0.0)
    np.testing.assert_allclose(physics.body_frame_pose(client, a).position, [0.0, 0.0, 1.0], atol=1e-12)
    physics.remove_body(client, a)
    b = body(0.7)
    assert b == a
    frame = physics.body_frame_pose(client, b)
    np.testing.assert_allclose(frame.position, [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(frame.rotation(), np.eye(3), atol=1e-12)


def test_quat_rotate_matches_matrix():
    q = np.array([0.3, -0.2, 0.5, 0.78])
    q /= np.linalg.norm(q)
    v = (0.1, -0.7, 0.4)
    assert physics.quat_rotate(q, v) == pytest.approx(Pose((0, 0, 0), q).rotation() @ v)
