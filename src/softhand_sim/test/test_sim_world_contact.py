"""SimWorld in contact: the wrist target stays on a leash, the servo force is bounded, fingers keep
their limits and a palm-down pick of a tennis ball from the basket lands it in a target box."""

import numpy as np
import pytest

from softhand_sim.emulator.sim_world import SimWorld

OBJECTS = ['tennis_ball', 'foam_brick', 'rubiks_cube']


@pytest.fixture(scope='module')
def world():
    w = SimWorld(scene='basket', objects=OBJECTS, seed=0)
    yield w
    w.close()


def _grasp_frame(w):
    return w.emulator.grasp_frame_pose().position


def _go(w, goal, speed, tol=0.004, t_max=8.0):
    """Twist toward goal (a person steering), then stop."""
    for _ in range(int(t_max / w.control_dt)):
        d = np.asarray(goal, float) - _grasp_frame(w)
        n = float(np.linalg.norm(d))
        if n < tol:
            break
        w.command_twist(d / n * min(speed, 4.0 * n), (0.0, 0.0, 0.0))
        w.step()
    w.stop_twist()
    for _ in range(5):
        w.step()


@pytest.mark.slow
def test_pressing_down_keeps_the_target_near_the_palm_and_a_pick_lands(world):
    w = world
    for _ in range(50):
        w.step()
    k = w.scene.object_ids().index('tennis_ball')
    ball = w.object_poses()[k].position
    _go(w, [ball[0] - 0.045, ball[1], 0.72], 0.2)
    # press down at 0.1 m/s for 3.5 s although the ball stops the palm after ~2.3 s
    w.command_twist((0.0, 0.0, -0.1), (0.0, 0.0, 0.0))
    lead = []
    for _ in range(350):
        w.step()
        em = w.emulator
        lead.append(float(np.linalg.norm(em.wrist_target().position - em.base_pose().position)))
    assert w.held                                   # blocked, and the target waits at the leash
    assert max(lead) <= w.leash + 0.003             # leash + one step of integration and servo lag
    assert _grasp_frame(w)[2] > ball[2]             # the palm is on the ball, not through it
    w.stop_twist()
    w.command_synergy(1.0)
    for _ in range(80):
        w.step()
    _go(w, _grasp_frame(w) * [1, 1, 0] + [0, 0, 0.72], 0.1)
    assert w.object_poses()[k].position[2] > ball[2] + 0.15       # lifted with the hand
    box = w.scene.regions['target_0']
    _go(w, [np.mean(box.x) - 0.03, np.mean(box.y), 0.62], 0.2)
    w.command_synergy(0.0)
    for _ in range(150):
        w.step()
    p = w.object_poses()[k].position
    assert box.x[0] <= p[0] <= box.x[1] and box.y[0] <= p[1] <= box.y[1] and p[2] < box.z + 0.1
    assert w.limit_excess_max < 0.02                # fingers kept their limits (rad)
    assert w.boosted_steps > 0                      # the contact solver setting was used


def test_bad_leash_settings_are_rejected():
    with pytest.raises(ValueError, match='leash'):
        SimWorld(scene='table', objects=['tennis_ball'], leash=0.0)
    with pytest.raises(ValueError, match='solver_iterations'):
        SimWorld(scene='table', objects=['tennis_ball'], solver_iterations=80, contact_solver_iterations=40)


def test_object_poses_of_some_objects_are_those_of_all(world):
    every = world.object_poses()
    some = world.object_poses([2, 0])
    assert [p.as_list() for p in some] == [every[2].as_list(), every[0].as_list()]
    assert world.object_poses([]) == []
