"""The wrist servo follows a stream of pose targets (a controller or a person at 50 Hz) smoothly."""

import math

import numpy as np
import pytest

from softhand_sim.emulator.hand_emulator import HandEmulator
from softhand_sim.engine import physics
from softhand_sim.hand.model import load_hand_model
from softhand_sim.poses import Pose, rotation_angle

START = Pose((0.0, 0.0, 0.6))


@pytest.fixture
def emulator():
    cid = physics.make_client()
    yield HandEmulator(cid, load_hand_model('softhand'), START)
    physics.disconnect(cid)


def test_streamed_targets_are_followed(emulator):
    """Targets moving at 0.15 m/s, sent every 20 ms, are tracked with a small lag."""
    em = emulator
    speed, dt_cmd = 0.15, 0.02
    lag = []
    for k in range(100):   # 2 s
        target = Pose(START.position + [speed * dt_cmd * (k + 1), 0.0, 0.0])
        em.command_wrist(target)
        em.control_step()
        em.control_step()
        lag.append(float(np.linalg.norm(em.base_pose().position - target.position)))
    assert em.base_pose().position[0] > 0.25          # it really moved (0.3 m commanded)
    assert max(lag[25:]) < 0.03                        # steady lag of a few cm at most


def test_one_far_target_is_reached_at_the_speed_limit(emulator):
    em = emulator
    goal = Pose(START.position + [0.0, 0.2, -0.1], (0.0, 0.0, math.sin(0.4), math.cos(0.4)))
    em.command_wrist(goal)
    prev = em.base_pose().position
    top = 0.0
    for _ in range(200):   # 2 s
        em.control_step()
        p = em.base_pose().position
        top = max(top, float(np.linalg.norm(p - prev)) / em.control_dt)
        prev = p
    assert np.linalg.norm(em.base_pose().position - goal.position) < 0.005
    assert rotation_angle(em.base_pose().quaternion, goal.quaternion) < 0.02
    assert top <= em.wrist_speed * 1.15


def test_a_timed_path_still_takes_its_duration(emulator):
    """The trial's lift (0.2 m over 1 s) keeps its min-jerk timing."""
    em = emulator
    goal = Pose(START.position + [0.0, 0.0, 0.2])
    em.command_wrist(goal, 1.0)
    for _ in range(50):
        em.control_step()
    mid = em.base_pose().position[2] - START.position[2]
    assert 0.07 < mid < 0.13            # half way in time is about half way for min-jerk
    for _ in range(60):
        em.control_step()
    assert abs(em.base_pose().position[2] - goal.position[2]) < 0.005
