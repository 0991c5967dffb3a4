"""The one pose convention's interpolation helpers: slerp (the wrist tracker's substeps and the shelf
task's motions) and min_jerk."""

import math

import numpy as np
import pytest

from softhand_sim.poses import Pose, min_jerk, rotation_angle, slerp


def _random_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_slerp_ends_short_way_and_constant_speed():
    rng = np.random.default_rng(0)
    for qa, qb in zip(_random_quats(rng, 200), _random_quats(rng, 200)):
        assert rotation_angle(slerp(qa, qb, 0.0), qa) < 1e-7
        assert rotation_angle(slerp(qa, qb, 1.0), qb) < 1e-7
        total = rotation_angle(qa, qb)               # <= pi: the short way round
        mid = slerp(qa, qb, 0.25)
        assert math.isclose(np.linalg.norm(mid), 1.0, abs_tol=1e-12)
        assert rotation_angle(qa, mid) == pytest.approx(0.25 * total, abs=1e-7)
        assert rotation_angle(mid, qb) == pytest.approx(0.75 * total, abs=1e-7)


def test_slerp_of_a_quaternion_and_its_negative_stays_put_and_a_given_half_angle_is_used():
    q = Pose((0, 0, 0), (0.1, 0.2, 0.3, 0.9)).quaternion
    assert rotation_angle(slerp(q, -q, 0.5), q) < 1e-7
    qb = Pose((0, 0, 0), (0.0, 0.0, math.sin(0.3), math.cos(0.3))).quaternion   # 0.6 rad about z
    qa = np.array([0.0, 0.0, 0.0, 1.0])
    assert slerp(qa, qb, 0.5, half=0.3) == pytest.approx(slerp(qa, qb, 0.5), abs=1e-15)
    assert rotation_angle(slerp(qa, qb, 0.5), qa) == pytest.approx(0.3, abs=1e-12)


def test_min_jerk_is_clamped_and_symmetric():
    assert min_jerk(-1.0) == 0.0 and min_jerk(2.0) == 1.0 and min_jerk(0.5) == pytest.approx(0.5)
    for s in np.linspace(0.0, 1.0, 11):
        assert min_jerk(s) + min_jerk(1.0 - s) == pytest.approx(1.0)
