"""The node's planner replies without ROS: choices, rehearsals handed over, cancelled, and the time budget."""

from types import SimpleNamespace

import pytest

from softhand_sim.poses import Pose
from softhand_task.machine.shelf_task import PlanReply, PlanRequest, TaskConfig
from softhand_task.rehearsal import replies as replies_mod
from softhand_task.rehearsal.replies import PlannerReplies


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


class FakeTask:
    def __init__(self):
        self.cfg = TaskConfig()
        self.awaiting_plan = None
        self.finished = False
        self.got = []
        self.progress = []

    def on_plan(self, reply):
        self.got.append(reply)

    def plan_progress(self, rid, wall):
        self.progress.append((rid, wall))


class FakeWork:
    """RankedRehearsals as the replies see it: done after ``steps`` steps, choosing ``choice``."""

    made = []

    def __init__(self, pool, scene, objects, palm, object_id, grasps, cfg, *, limit, hand, engine, confirm,
                 report):
        self.kw = dict(scene=scene, object_id=object_id, limit=limit, hand=hand, engine=engine,
                       confirm=confirm)
        self.steps, self.choice_ = 2, (1, False)
        self.sim_time, self.played, self.progress_wall = 12.5, 3, 7.0
        self.cancelled = False
        self.report = report
        FakeWork.made.append(self)

    def step(self):
        self.steps -= 1
        return self.steps <= 0

    def used(self):
        r = SimpleNamespace(outcome='placed', sim_time=4.123, wall_time=2.345)
        return [(SimpleNamespace(rank=0, confirming=False), None),
                (SimpleNamespace(rank=1, confirming=False), r),
                (SimpleNamespace(rank=1, confirming=True), r)]

    def choice(self):
        return self.choice_

    def cancel(self):
        self.cancelled = True


def _req(rid=1, oid='soap'):
    return PlanRequest(rid, oid, Pose((1.0, 0.0, 0.6)), None)


@pytest.fixture
def work(monkeypatch):
    FakeWork.made = []
    monkeypatch.setattr(replies_mod, 'RankedRehearsals', FakeWork)
    return FakeWork.made


def test_without_a_pool_the_replies_go_on_as_they_are():
    task, clock = FakeTask(), Clock()
    r = PlannerReplies(task, None, clock=clock)
    r.asked(_req(1))
    assert r.asked_about(1) == 'soap' and r.asked_about(2) is None
    clock.now += 1.5
    g = [Pose((1.0, 0.0, 0.7))]
    r.answered(_req(1), {}, g, ['top'])
    r.asked(_req(2, 'drill'))
    clock.now += 0.5
    r.answered(_req(2, 'drill'), {}, [], [])
    r.asked(_req(3))
    r.answered(_req(3), {}, [], [], error='planner call failed: boom')
    assert r.ready and not task.got
    r.deliver()
    assert not r.ready
    assert [x.request_id for x in task.got] == [1, 2, 3]
    assert task.got[0].grasps == tuple(g) and task.got[0].labels == ('top',)
    assert task.got[2].error == 'planner call failed: boom'
    assert r.choices == [{'object': 'drill', 'rank': None}]   # only an empty reply is a choice
    assert r.times['planning_wall_s'] == pytest.approx(2.0)
    budget = r.time_budget(10.0, 33.333)
    assert budget == {'planning_wall_s': 2.0, 'rehearsing_wall_s': 0.0, 'rehearsal_sim_s': 0.0,
                      'rehearsals_run': 0, 'attempts_wall_s': 8.0, 'attempts_sim_s': 33.33,
                      'rehearsal_workers': 0}


def test_a_rehearsed_reply_offers_the_chosen_grasp(work):
    task, clock = FakeTask(), Clock()
    pool = SimpleNamespace(events=[(0, 'worker 1 lost')], size=2)
    logs = []
    r = PlannerReplies(task, pool, scene='shelf', hand='softhand', engine='mujoco', limit=4, confirm=True,
                       log=lambda level, text: logs.append((level, text)), clock=clock)
    task.awaiting_plan = 1
    r.asked(_req(1))
    g = [Pose((1.0, 0.0, 0.7)), Pose((1.0, 0.1, 0.7))]
    r.answered(_req(1), {'soap': Pose()}, g, ['', 'side'])
    assert len(work) == 1 and work[0].kw == dict(scene='shelf', object_id='soap', limit=4, hand='softhand',
                                                 engine='mujoco', confirm=True)
    assert not r.ready
    clock.now += 3.0
    r.step()
    assert not r.ready and task.progress == [(1, 7.0)] and logs == [('warning', 'worker 1 lost')]
    assert pool.events == []
    r.step()
    assert r.ready
    r.deliver()
    (reply,) = task.got
    assert reply == PlanReply(1, (g[1],), ('side rehearsed',), last_resort=False)
    assert r.rehearsals == [
        {'object': 'soap', 'rank': 2, 'grasp': 'side', 'nudged': False, 'outcome': 'placed', 'sim_s': 4.12,
         'wall_s': 2.35},
        {'object': 'soap', 'rank': 2, 'grasp': 'side nudged', 'nudged': True, 'outcome': 'placed',
         'sim_s': 4.12, 'wall_s': 2.35}]
    assert r.choices == [{'object': 'soap', 'rank': 2, 'last_resort': False}]
    b = r.time_budget(10.0, 5.0)
    assert (b['rehearsing_wall_s'], b['rehearsal_sim_s'], b['rehearsals_run'], b['rehearsal_workers']) == \
        (3.0, 12.5, 3, 2)
    # the report callback logs the rehearsals as they finish
    work[0].report(0, SimpleNamespace(outcome='dropped', sim_time=1.0, wall_time=0.5), False)
    work[0].report(1, RuntimeError('gone'), True)
    assert logs[1:] == [('info', 'rehearsal soap #1: dropped (1.0 s sim in 0.5 s)'),
                        ('error', 'rehearsal of soap side nudged failed: gone')]


def test_rehearsals_nobody_needs_are_cancelled(work):
    task, clock = FakeTask(), Clock()
    pool = SimpleNamespace(events=[], size=1, close=lambda: closed.append(True))
    closed = []
    r = PlannerReplies(task, pool, limit=3, clock=clock)
    task.awaiting_plan = 1
    r.asked(_req(1))
    r.answered(_req(1), {}, [Pose()], [''])
    task.awaiting_plan = None            # the request timed out
    clock.now += 2.0
    r.step()
    assert work[0].cancelled and not r.ready and r.times['rehearsing_wall_s'] == pytest.approx(2.0)
    # a reply the machine no longer waits for is not rehearsed
    r.asked(_req(2))
    r.answered(_req(2), {}, [Pose()], [''])
    assert len(work) == 1 and r.ready
    task.awaiting_plan = 3
    r.asked(_req(3))
    r.answered(_req(3), {}, [Pose()], [''])
    r.close()
    assert work[1].cancelled and closed == [True] and r.pool is None
    assert r.time_budget(1.0, 0.0)['rehearsal_workers'] == 0
