"""Rehearsal: an attempt played in a copy of the world predicts the real outcome, the same inputs give
the same result (in a fresh world or one reused after other rehearsals), a grasp that closes on air is
rejected with the reason the task would give, and the ranked rule picks the serial choice whatever
order the results come in."""

import numpy as np
import pytest

from softhand_planner.database.grasp_db import GraspDB
from softhand_planner.scene.scene_filter import SceneFilter
from softhand_sim.hand.model import load_hand_model
from softhand_sim.poses import Pose
from softhand_sim.world.objects import get_object
from softhand_sim.world.scenes import build_scene
from softhand_task.launch.demo import DEMO_DB
from softhand_task.rehearsal.rehearse import Job, RankedChoice, Rehearsal, WorldCache, rehearse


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


@pytest.fixture(scope='module')
def worlds():
    cache = WorldCache()
    yield cache
    cache.close()


def test_a_good_grasp_places_the_object_and_is_deterministic(soap, worlds):
    objects, grasps, palm = soap
    results = []
    for g in grasps:            # the serial rule: the first that places the object is the one
        results.append(rehearse(worlds, objects, palm, 'soap_bar', g))
        if results[-1].ok:
            break
    a = results[-1]
    assert a.placed and a.ok and a.reason == 'placed', results
    assert worlds.builds == 1                       # one world for every rehearsal of the scene
    # the same rehearsal in the reused world (after others ran in it) and in a fresh one
    b = rehearse(worlds, objects, palm, 'soap_bar', grasps[len(results) - 1])
    fresh = WorldCache()
    try:
        c = rehearse(fresh, objects, palm, 'soap_bar', grasps[len(results) - 1])
        pose_c = fresh.world('shelf', 'softhand', objects).object_poses()[0].as_list()
    finally:
        fresh.close()
    pose_b = worlds.world('shelf', 'softhand', objects).object_poses()[0].as_list()
    assert (b.placed, b.reason, b.sim_time) == (a.placed, a.reason, a.sim_time)
    assert (c.placed, c.reason, c.sim_time) == (a.placed, a.reason, a.sim_time)
    assert pose_b == pose_c                         # bit for bit


def test_a_grasp_on_air_is_rejected_with_the_tasks_reason(soap, worlds):
    objects, grasps, palm = soap
    grasp = grasps[0]
    high = Pose(grasp.position + [0.0, 0.0, 0.12], grasp.quaternion)   # 12 cm above the soap bar
    r = rehearse(worlds, objects, palm, 'soap_bar', high)
    assert not r.placed and not r.ok
    assert 'not lifted' in r.reason or 'dropped' in r.reason, r.reason


def test_bad_input_is_a_clear_error(soap, worlds):
    objects, grasps, palm = soap
    with pytest.raises(ValueError, match='not among'):
        rehearse(worlds, objects, palm, 'book', grasps[0])


def test_progress_is_reported_and_a_cancel_stops_the_rehearsal(soap, worlds):
    from softhand_task.rehearsal.rehearse import Cancelled
    objects, grasps, palm = soap
    seen = []

    def progress(t):
        seen.append(t)
        if t >= 1.0:
            raise Cancelled
    with pytest.raises(Cancelled):
        rehearse(worlds, objects, palm, 'soap_bar', grasps[0], on_progress=progress)
    assert seen and seen[-1] == pytest.approx(1.0, abs=0.011) and seen == sorted(seen)


def _r(placed, toppled=False, disturbed=()):
    return Rehearsal('a', placed, 'placed' if placed else 'dropped', disturbed, 1.0, 0.1,
                     ('book',) if toppled else ())


def _choose(results, n, **kw):
    """Feed the rule the results it asks for, in play order; (decision, jobs played)."""
    rule, played = RankedChoice(n, **kw), []
    while rule.decision() is None:
        job = rule.wanted()[0]
        rule.record(job, results[job])
        played.append(job)
    return rule.decision(), played


def test_ranked_rule_prefers_a_clean_grasp_and_falls_back_to_one_that_tips_a_neighbour():
    """The ranked rule (the rehearsal itself is tested above): the first clean placement wins; one that
    fails nudged (marginal) or knocked a neighbour over is taken only when no other was clean (last
    resort); a rehearsal that failed to run (None) is skipped; at most ``limit`` are played."""
    J = Job
    res = {J(0): _r(False), J(1): _r(True, True), J(2): _r(True)}
    assert _choose(res, 3, confirm=False) == ((2, False), [J(0), J(1), J(2)])
    res = {J(0): _r(True, True), J(1): None, J(2): _r(False)}
    assert _choose(res, 3, confirm=False)[0] == (0, True)          # only the tipping one placed
    res = {J(k): _r(False) for k in range(5)}
    assert _choose(res, 5, limit=3, confirm=False) == ((None, False), [J(0), J(1), J(2)])
    # confirming: a clean placement that fails nudged is a fallback, ahead of a tipping one
    res = {J(0): _r(True, True), J(1): _r(True), J(1, True): _r(False), J(2): _r(True), J(2, True): _r(True)}
    (k, last), played = _choose(res, 3)
    assert (k, last) == (2, False) and played == [J(0), J(1), J(1, True), J(2), J(2, True)]
    res = {J(0): _r(True, True), J(1): _r(True), J(1, True): _r(False), J(2): _r(False)}
    assert _choose(res, 3)[0] == (1, True)     # marginal: a last resort, before tipping


def test_ranked_rule_gives_the_serial_choice_in_any_order_of_results():
    """Results coming in any order (parallel workers) give the serial rule's choice; the rule asks for
    the confirming rehearsal of a grasp right after the grasp's own (played ahead on a second worker)."""
    import itertools
    J = Job
    res = {J(0): _r(False), J(0, True): _r(False), J(1): _r(True), J(1, True): _r(False),
           J(2): _r(True), J(2, True): _r(True), J(3): _r(True), J(3, True): _r(True)}
    serial, _ = _choose(res, 4)
    assert serial == (2, False)
    for order in itertools.permutations(res):
        rule = RankedChoice(4)
        for job in order:
            if rule.decision() is not None:
                break
            rule.record(job, res[job])
        assert rule.decision() == serial, order
        assert [j for j, _ in rule.used()] == [J(0), J(1), J(1, True), J(2), J(2, True)]
    assert RankedChoice(4).wanted()[:4] == [J(0), J(0, True), J(1), J(1, True)]
    from softhand_task.rehearsal.rehearse import nudged
    moved = nudged({'a': Pose((1.0, 0.0, 0.5)), 'b': Pose((0.9, 0.0, 0.5))}, 'a')
    assert moved['b'].position.tolist() == [0.9, 0.0, 0.5]
    from softhand_task.rehearsal.rehearse import CONFIRM_SHIFT
    assert np.allclose(moved['a'].position, [1.0 + CONFIRM_SHIFT, CONFIRM_SHIFT, 0.5])


def test_tilt_is_tipping_not_a_turn_about_the_vertical():
    import math

    from softhand_task.rehearsal.rehearse import TOPPLE_ANGLE, tilt
    still = Pose((1.0, 0.0, 0.5))
    turned = Pose((1.0, 0.1, 0.5), (0.0, 0.0, math.sin(1.0), math.cos(1.0)))       # 115 deg about z
    tipped = Pose((1.0, 0.0, 0.5), (math.sin(0.35), 0.0, 0.0, math.cos(0.35)))      # 40 deg about x
    assert tilt(still, turned) == pytest.approx(0.0, abs=1e-9)
    assert tilt(still, tipped) == pytest.approx(0.7, abs=1e-9) and tilt(still, tipped) > TOPPLE_ANGLE


def test_a_rehearsal_runs_on_the_engine_it_is_given(soap):
    """The rehearsal world is the real world's engine: a MuJoCo world is built for a MuJoCo rehearsal
    (kept apart from the pybullet one), and a grasp on air fails there for the same reason."""
    objects, grasps, palm = soap
    cache = WorldCache()
    try:
        high = Pose(grasps[0].position + [0.0, 0.0, 0.12], grasps[0].quaternion)
        r = rehearse(cache, objects, palm, 'soap_bar', high, engine='mujoco')
        assert cache.world('shelf', 'softhand', objects, 'mujoco').engine == 'mujoco' and cache.builds == 1
        assert not r.placed and ('not lifted' in r.reason or 'dropped' in r.reason), r.reason
        cache.world('shelf', 'softhand', objects)          # the pybullet one: a second build
        assert cache.builds == 2
    finally:
        cache.close()
