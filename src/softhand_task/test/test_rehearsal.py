"""Rehearsal: an attempt played in a copy of the world predicts the real outcome, the same inputs give
the same result, and a grasp that closes on air is rejected with the reason the task would give."""

import numpy as np
import pytest

from softhand_planner.grasp_db import GraspDB
from softhand_planner.scene_filter import SceneFilter
from softhand_sim.hand_model import load_hand_model
from softhand_sim.objects import get_object
from softhand_sim.poses import Pose
from softhand_sim.scenes import build_scene
from softhand_task.demo import DEMO_DB
from softhand_task.rehearsal import rehearse


@pytest.fixture(scope='module')
def soap():
    scene = build_scene('shelf', objects=['soap_bar'], seed=1)
    pose = scene.object_poses[0]
    with GraspDB(DEMO_DB, readonly=True) as db:
        stored = db.grasps('soap_bar', 'softhand', mesh_hash=get_object('soap_bar').mesh_hash)
    # as the shelf profile's planner serves them: free of the shelf, best first
    free = SceneFilter(load_hand_model('softhand'), build_scene('shelf', objects=[]).fixture_boxes(),
                       clearance=-0.003).filter(stored, pose)
    assert free
    return {'soap_bar': pose}, [g.pose for g in free[:4]], scene.hand_start


def test_a_good_grasp_places_the_object_and_is_deterministic(soap):
    objects, grasps, palm = soap
    results = []
    for g in grasps:            # the task node's loop: the first that places the object is the one
        results.append(rehearse('shelf', objects, palm, 'soap_bar', g))
        if results[-1].ok:
            break
    a = results[-1]
    assert a.placed and a.ok and a.reason == 'placed', results
    b = rehearse('shelf', objects, palm, 'soap_bar', grasps[len(results) - 1])
    assert (b.placed, b.reason, b.sim_time) == (a.placed, a.reason, a.sim_time)


def test_a_grasp_on_air_is_rejected_with_the_tasks_reason(soap):
    objects, grasps, palm = soap
    grasp = grasps[0]
    high = Pose(grasp.position + [0.0, 0.0, 0.12], grasp.quaternion)   # 12 cm above the soap bar
    r = rehearse('shelf', objects, palm, 'soap_bar', high)
    assert not r.placed and not r.ok
    assert 'not lifted' in r.reason or 'dropped' in r.reason, r.reason


def test_bad_input_is_a_clear_error(soap):
    objects, grasps, palm = soap
    with pytest.raises(ValueError, match='not among'):
        rehearse('shelf', objects, palm, 'book', grasps[0])


def test_rehearse_ranked_prefers_a_clean_grasp_and_falls_back_to_one_that_tips_a_neighbour(monkeypatch):
    """The ranking of rehearsals (the rehearsal itself is tested above): the first clean placement wins;
    a placement that knocked a neighbour over is taken only when no other was clean; a rehearsal that
    raises is reported and skipped; at most ``limit`` are played."""
    from softhand_task import rehearsal as R

    def fake(outcomes):
        it = iter(outcomes)

        def play(*args, **kwargs):
            o = next(it)
            if isinstance(o, Exception):
                raise o
            placed, toppled = o
            return R.Rehearsal('a', placed, 'placed' if placed else 'dropped', (), 1.0, 0.1,
                               ('book',) if toppled else ())
        return play

    seen = []
    monkeypatch.setattr(R, 'rehearse', fake([(False, False), (True, True), (True, False)]))
    k, last, done = R.rehearse_ranked('shelf', {}, None, 'a', ['g0', 'g1', 'g2'], confirm=False,
                                      report=lambda rank, r, confirming: seen.append((rank, r.outcome)))
    assert k == 2 and not last and len(done) == 3
    assert seen[1] == (1, 'placed; knocked book over')
    monkeypatch.setattr(R, 'rehearse', fake([(True, True), RuntimeError('boom'), (False, False)]))
    errors = []

    def report(rank, r, confirming):
        if isinstance(r, Exception):
            errors.append(rank)
    k, last, done = R.rehearse_ranked('shelf', {}, None, 'a', ['g0', 'g1', 'g2'], confirm=False,
                                      report=report)
    assert k == 0 and last and errors == [1] and len(done) == 2   # only the tipping one placed: last resort
    monkeypatch.setattr(R, 'rehearse', fake([(False, False)] * 5))
    k, last, done = R.rehearse_ranked('shelf', {}, None, 'a', ['g'] * 5, limit=3, confirm=False)
    assert k is None and not last and len(done) == 3
    # confirming: a clean placement that fails nudged is a fallback, ahead of a tipping one
    monkeypatch.setattr(R, 'rehearse', fake([(True, True), (True, False), (False, False), (True, False),
                                             (True, False)]))
    k, last, done = R.rehearse_ranked('shelf', {'a': Pose((1.0, 0.0, 0.5))}, None, 'a', ['g0', 'g1', 'g2'])
    assert k == 2 and not last and len(done) == 5          # g1 failed nudged, g2 held twice
    monkeypatch.setattr(R, 'rehearse', fake([(True, True), (True, False), (False, False), (False, False)]))
    k, last, _ = R.rehearse_ranked('shelf', {'a': Pose((1.0, 0.0, 0.5))}, None, 'a', ['g0', 'g1', 'g2'])
    assert k == 1 and not last                             # marginal before tipping
    moved = R.nudged({'a': Pose((1.0, 0.0, 0.5)), 'b': Pose((0.9, 0.0, 0.5))}, 'a')
    assert moved['b'].position.tolist() == [0.9, 0.0, 0.5]
    assert np.allclose(moved['a'].position, [1.0 + R.CONFIRM_SHIFT, R.CONFIRM_SHIFT, 0.5])


def test_tilt_is_tipping_not_a_turn_about_the_vertical():
    import math

    from softhand_task.rehearsal import TOPPLE_ANGLE, tilt
    still = Pose((1.0, 0.0, 0.5))
    turned = Pose((1.0, 0.1, 0.5), (0.0, 0.0, math.sin(1.0), math.cos(1.0)))       # 115 deg about z
    tipped = Pose((1.0, 0.0, 0.5), (math.sin(0.35), 0.0, 0.0, math.cos(0.35)))      # 40 deg about x
    assert tilt(still, turned) == pytest.approx(0.0, abs=1e-9)
    assert tilt(still, tipped) == pytest.approx(0.7, abs=1e-9) and tilt(still, tipped) > TOPPLE_ANGLE
