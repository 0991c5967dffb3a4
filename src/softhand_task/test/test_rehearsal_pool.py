"""The rehearsal pool: worker processes that keep their world, report progress, stop when cancelled, and
are replaced when they die or hang without the job being lost."""

import os
import signal
import time

import pytest

from softhand_sim.poses import Pose
from softhand_sim.ros.domain import cpu_seconds
from softhand_sim.world.scenes import build_scene
from softhand_task.rehearsal.pool import RehearsalPool, default_workers

ON_AIR = ('not lifted', 'dropped')   # what a grasp that closes on air fails with


@pytest.fixture(scope='module')
def job():
    """A rehearsal of the soap bar on the shelf with a grasp 12 cm above it (closes on air: about 8 s
    of sim time, a few of wall)."""
    scene = build_scene('shelf', objects=['soap_bar'], seed=1)
    soap = scene.object_poses[0]
    grasp = Pose(soap.position + [0.0, 0.0, 0.16], (1.0, 0.0, 0.0, 0.0))   # palm down, high above
    return dict(scene='shelf', hand='softhand', objects={'soap_bar': soap}, palm=scene.hand_start,
                object_id='soap_bar', grasp=grasp)


def _wait(pool, job_id, states, bound=120.0):
    end = time.monotonic() + bound
    while pool.status(job_id).state not in states:
        assert time.monotonic() < end, f'job {job_id} still {pool.status(job_id).state}'
        pool.poll(0.05)
    return pool.status(job_id)


def test_default_size_is_the_cores_less_one():
    assert default_workers() == max(1, len(os.sched_getaffinity(0)) - 1)
    with pytest.raises(ValueError, match='at least one worker'):
        RehearsalPool(0)


def test_a_job_runs_reports_progress_and_a_second_reuses_the_world(job):
    with RehearsalPool(1) as pool:
        a = pool.submit(**job)
        st = _wait(pool, a, ('done', 'failed'))
        assert st.state == 'done' and not st.result.placed and st.result.reason.startswith(ON_AIR)
        b = _wait(pool, pool.submit(**job), ('done', 'failed'))
        assert (b.result.reason, b.result.sim_time) == (st.result.reason, st.result.sim_time)


def test_a_cancelled_rehearsal_stops_using_cpu_within_a_second(job):
    with RehearsalPool(1) as pool:
        a = pool.submit(**job)
        _wait(pool, a, ('running',))
        while pool.status(a).sim_time < 0.5:          # it is stepping
            pool.poll(0.05)
        pid = pool._workers[0].process.pid
        pool.cancel(a)
        t0 = time.monotonic()
        while pool.busy():
            pool.poll(0.02)
        assert time.monotonic() - t0 < 1.0
        cpu = cpu_seconds(pid)
        time.sleep(0.5)
        assert cpu_seconds(pid) - cpu < 0.05        # idle: waiting for the next job
        assert pool.status(a).state == 'cancelled' and pool.alive() == 1
        # the worker plays the next job as usual
        assert _wait(pool, pool.submit(**job), ('done', 'failed')).state == 'done'


@pytest.mark.parametrize('fault', ['killed', 'hung'])
def test_a_lost_worker_is_replaced_and_its_job_played_again(job, fault):
    # the stall timeout is the hung worker's detection; the replacement's world build (seconds on a
    # loaded machine) comes before its first report and must fit in it
    with RehearsalPool(1, stall_timeout=10.0) as pool:
        a = pool.submit(**job)
        _wait(pool, a, ('running',))
        while pool.status(a).sim_time < 0.5:
            pool.poll(0.05)
        pid = pool._workers[0].process.pid
        os.kill(pid, signal.SIGKILL if fault == 'killed' else signal.SIGSTOP)
        st = _wait(pool, a, ('done', 'failed'))       # the pool killed the hung one itself
        assert st.state == 'done' and st.result.reason.startswith(ON_AIR) and st.tries == 2
        assert pool.lost_workers == 1 and pool.alive() == 1 and pool._workers[0].process.pid != pid
        assert 'replaced' in pool.events[0][1]
