import math

import pytest

from softhand_sim.benchmarks.emulator_bench import box, cylinder, grid, pybullet_mug, side_grasp
from softhand_sim.emulator.grasp_trial import GraspTrialWorld, TrialResult, TrialSettings, grasp_trial
from softhand_sim.poses import Pose

GOOD = side_grasp(0.033, 0.0, toward_fingers=0.045)


@pytest.fixture(scope='module')
def world():
    w = GraspTrialWorld('softhand')
    yield w
    w.close()


def test_power_grasp_of_a_cylinder_lifts_it(world):
    r = world.run(cylinder(), GOOD)
    assert isinstance(r, TrialResult)
    assert r.success and r.reason == 'held' and not r.exploded
    assert r.object_rise > 0.15 and r.hand_rise == pytest.approx(0.2, abs=0.005)
    assert r.lift_margin > 0.05 and r.contact_count >= 3
    assert 0.0 <= r.peak_penetration < 0.005 and r.slip < 0.05
    assert r.shake_survived is None
    # stopped early: the hold ends once the object is still in the hand (full run: 0.05+1+1+0.5 s)
    assert r.sim_time < 2.5 and r.wall_time > 0


def test_missed_grasp_fails_early(world):
    far = side_grasp(0.12, 0.0, toward_fingers=0.045)      # palm 9 cm from the cylinder's surface
    r = world.run(cylinder(), far)
    assert not r.success and r.reason.startswith('dropped')
    assert r.object_rise == pytest.approx(0.0, abs=0.005)
    assert r.sim_time < 0.05 + 1.0 + 0.7             # stopped during the lift, as soon as it lagged 0.1 m


def test_hand_in_the_ground_is_refused_without_simulating(world):
    low = side_grasp(0.033, -0.05, toward_fingers=0.045)   # palm edge 1 cm below the plane
    r = world.run(cylinder(), low)
    assert not r.success and r.reason.startswith('hand_in_ground') and r.sim_time == 0.0


def test_world_reuse_is_deterministic(world):
    a = world.run(box(), side_grasp(0.028, 0.0, toward_fingers=0.045))
    world.run(cylinder(), GOOD)                              # another object in between
    b = world.run(box(), side_grasp(0.028, 0.0, toward_fingers=0.045))
    assert (a.success, a.object_rise, a.slip, a.sim_time) == (b.success, b.object_rise, b.slip, b.sim_time)


# four top grasps of the large clamp (a compound of four boxes), H in the object frame
CLAMP_GRASPS = [Pose((-0.0689, 0.0, 0.0210), (0.70711, 0.70711, 0.0, 0.0)),
                Pose((0.0637, -0.0302, 0.0261), (0.99756, -0.06976, 0.00061, 0.00004)),
                Pose((0.0633, 0.0301, 0.0267), (0.99755, 0.06975, -0.00457, 0.00032)),
                Pose((-0.0275, 0.0, 0.0284), (-0.70664, 0.70757, 0.0, 0.0))]


@pytest.mark.parametrize('engine', ['pybullet', 'mujoco'])
def test_a_reused_world_repeats_a_fresh_one_bit_for_bit(engine):
    """pybullet's restoreState restores bodies, not the contact cache: a compound object resting on
    several children kept the previous trial's contact points and gave other results. MuJoCo's state
    holds no contacts or forces either: read before the next step, they were the previous trial's."""
    from softhand_sim.world.objects import get_object

    clamp, soap = get_object('large_clamp'), get_object('soap_bar')
    fresh = []
    for k, g in enumerate(CLAMP_GRASPS):
        with GraspTrialWorld('softhand', engine=engine) as w:
            fresh.append(w.run(clamp, g, seed=k, shake=True).as_dict())
    with GraspTrialWorld('softhand', engine=engine) as w:
        w.run(soap, GOOD, seed=9, shake=True)           # another object first
        reused = {k: w.run(clamp, CLAMP_GRASPS[k], seed=k, shake=True).as_dict() for k in (3, 1, 2, 0)}
    for k, a in enumerate(fresh):
        a.pop('wall_time'), reused[k].pop('wall_time')
        assert reused[k] == a, k


def test_shake_is_survived_by_a_firm_grasp(world):
    r = world.run(cylinder(), GOOD, shake=True, seed=3)
    assert r.success and r.shake_survived is True


def test_second_hand_grasps_with_the_same_function():
    r = grasp_trial('threefinger', cylinder(), side_grasp(0.04, 0.0, toward_fingers=0.0))
    assert r.success and r.contact_count >= 3


def test_grasp_frame_convention_places_the_hand():
    """The hand base = object pose * grasp * T_base_grasp^-1: the grasp frame ends where it was asked."""
    w = GraspTrialWorld('softhand', settings=TrialSettings(close_time=0.6, lift_time=0.1, hold_time=0.0))
    try:
        seen = {}

        def on_step(phase, em):
            seen.setdefault(phase, em.grasp_frame_pose())
        obj = cylinder()
        w.run(obj, GOOD, on_step=on_step)
        want = obj.rest_pose() * GOOD
        got = seen['settle']
        assert got.position == pytest.approx(want.position, abs=2e-3)
        assert abs(sum(got.quaternion * want.quaternion)) > math.cos(0.01)
    finally:
        w.close()


@pytest.mark.slow
def test_grid_of_placements_lifts_and_never_explodes(world):
    results = [world.run(obj, g) for obj, g in grid(pybullet_mug())]
    assert sum(r.exploded for r in results) == 0
    assert sum(r.success for r in results) >= 10


def test_grasp_trial_accepts_a_bad_pose_type():
    with pytest.raises((TypeError, AttributeError)):
        grasp_trial('softhand', cylinder(), 'not a pose')
    assert Pose()  # the convention module is what grasps are made of


def test_hand_inside_the_object_is_refused_without_simulating(world):
    inside = side_grasp(0.01, 0.0, toward_fingers=0.045)   # palm 2 cm inside the cylinder
    r = world.run(cylinder(), inside)
    assert not r.success and r.reason.startswith('hand_in_object') and r.sim_time == 0.0
    assert r.peak_penetration > 0.01 and not r.exploded
