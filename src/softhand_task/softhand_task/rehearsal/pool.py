"""Rehearsals in parallel worker processes (no rclpy): the pool, and one planner reply's rehearsals on it.

``RehearsalPool`` keeps ``workers`` processes, each with a WorldCache (its world is rebuilt only when the
scene changes), and runs jobs on them: one rehearsal each (softhand_task.rehearsal.rehearse.rehearse). A busy
worker reports its sim time every PROGRESS_EVERY s of simulation; that report is its sign of life. A
worker whose process died, or that was silent for ``stall_timeout`` wall seconds while busy, is
replaced and its job given to another once (a second loss reports the job failed). A new worker gets
jobs only once it has said it is ready, so its start (a fresh interpreter's imports, slow on a loaded
machine) never counts as a stall; its first report follows its world's build. A cancelled job
stops at its next control step.

``RankedRehearsals`` plays one planner reply on the pool: the jobs
softhand_task.rehearsal.rehearse.RankedChoice may need, in its order, as many at once as the pool has
workers, cancelling those it no longer needs. Its choice is the one of the serial rule, whatever order
the workers finish in, because every rehearsal is a function of its inputs alone.

Work is bounded in sim time (REHEARSAL_SIM_LIMIT per rehearsal); the only wall-clock bound is the
stall timeout, which detects a dead or hung worker from its last report.
"""

from __future__ import annotations

import itertools
import multiprocessing as mp
import os
import time
from dataclasses import dataclass, field
from multiprocessing.connection import wait as wait_connections

from softhand_task.rehearsal.rehearse import REHEARSAL_SIM_LIMIT, REHEARSALS, Job, RankedChoice, nudged

PROGRESS_EVERY = 0.25   # s of sim time between a busy worker's progress reports
STALL_TIMEOUT = 60.0    # wall s without a report from a busy worker before it counts as hung
START_TIMEOUT = 120.0   # wall s for a new worker to start (interpreter, imports) and say it is ready
RETRIES = 1             # a job whose worker was lost is given to another worker this often


def available_cores() -> int:
    """The cores this process may run on (its affinity: fewer under taskset)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:   # not on Linux
        return os.cpu_count() or 1


def default_workers() -> int:
    """The cores less one for the rest of the graph, at least one."""
    return max(1, available_cores() - 1)


@dataclass
class JobStatus:
    """What the pool knows of one job."""

    state: str = 'queued'       # queued | running | done | failed | cancelled
    result: object = None       # the Rehearsal when done; the reason (str) when failed
    sim_time: float = 0.0       # s simulated so far
    tries: int = 0


@dataclass
class _Worker:
    process: object
    conn: object
    cancel: object              # shared int: the job id to stop
    job: int | None = None
    heard: float = field(default_factory=time.monotonic)   # wall time of the last message
    ready: bool = False         # it said so: only then does it get jobs (a start is no sign of a hang)


def _worker_main(conn, cancel) -> None:
    """A worker process: play the jobs sent on conn, report progress and results on it."""
    from softhand_sim.engine import stdout_to_stderr
    with stdout_to_stderr():
        from softhand_task.rehearsal.rehearse import Cancelled, WorldCache, rehearse
    worlds = WorldCache()
    conn.send(('ready', None, None))
    try:
        while True:
            msg = conn.recv()
            if msg is None:
                return
            job_id, kw = msg
            next_report = [0.0]   # the first control step reports: the world is built, the job is running

            def progress(t, job_id=job_id, next_report=next_report):
                if cancel.value == job_id:
                    raise Cancelled
                if t >= next_report[0]:
                    next_report[0] = t + PROGRESS_EVERY
                    conn.send(('progress', job_id, t))
            try:
                with stdout_to_stderr():
                    r = rehearse(worlds, on_progress=progress, **kw)
                conn.send(('done', job_id, r))
            except Cancelled:
                conn.send(('cancelled', job_id, None))
            except Exception as e:  # noqa: BLE001 -- a broken rehearsal is a failed job, the worker goes on
                conn.send(('failed', job_id, f'{type(e).__name__}: {e}'))
    except (EOFError, KeyboardInterrupt, BrokenPipeError):
        return
    finally:
        worlds.close()


class RehearsalPool:
    """Worker processes that play rehearsals. submit() a job, poll() to move work along, status() to read
    it, cancel() what is no longer needed, close() at the end (or use it as a context manager)."""

    def __init__(self, workers: int | None = None, *, stall_timeout: float = STALL_TIMEOUT):
        n = default_workers() if workers is None else int(workers)
        if n < 1:
            raise ValueError(f'a rehearsal pool needs at least one worker, got {workers}')
        if not stall_timeout > 0:
            raise ValueError(f'stall_timeout must be > 0, got {stall_timeout}')
        self.size = n
        self.stall_timeout = float(stall_timeout)
        self._ctx = mp.get_context('spawn')   # fresh interpreters: no forked DDS threads or pybullet state
        self._workers: list[_Worker] = [self._start_worker() for _ in range(n)]
        self._queue: list[int] = []           # job ids waiting, in submission order
        self._jobs: dict[int, dict] = {}      # job id -> rehearse() keywords
        self._status: dict[int, JobStatus] = {}
        self._ids = itertools.count(1)
        self.lost_workers = 0                 # workers that died or hung and were replaced
        self.events: list = []                # (kind, text) of lost workers, for the caller's log

    def _start_worker(self) -> _Worker:
        parent, child = self._ctx.Pipe()
        cancel = self._ctx.RawValue('q', -1)
        proc = self._ctx.Process(target=_worker_main, args=(child, cancel), name='rehearsal worker',
                                 daemon=True)
        proc.start()
        child.close()
        return _Worker(proc, parent, cancel)

    # ---- the caller's side ------------------------------------------------------------------------
    def submit(self, **rehearse_kwargs) -> int:
        """Queue one rehearsal (the keyword arguments of softhand_task.rehearsal.rehearse.rehearse, world
        excluded)."""
        job = next(self._ids)
        self._jobs[job] = rehearse_kwargs
        self._status[job] = JobStatus()
        self._queue.append(job)
        self._dispatch()
        return job

    def status(self, job: int) -> JobStatus:
        return self._status[job]

    def cancel(self, job: int) -> None:
        """Stop a job: dropped from the queue, or stopped at its worker's next control step."""
        st = self._status.get(job)
        if st is None or st.state in ('done', 'failed', 'cancelled'):
            return
        if job in self._queue:
            self._queue.remove(job)
        for w in self._workers:
            if w.job == job:
                w.cancel.value = job
        st.state = 'cancelled'

    def busy(self) -> int:
        """Workers playing a job now (a cancelled one counts until it has stopped)."""
        return sum(w.job is not None for w in self._workers)

    def alive(self) -> int:
        return sum(w.process.is_alive() for w in self._workers)

    def poll(self, timeout: float = 0.0) -> float | None:
        """Read every report (waiting up to timeout s for the first), replace lost workers, start queued
        jobs on idle ones. Returns the wall time of the newest report from a busy worker (None: none)."""
        conns = {w.conn: w for w in self._workers}
        ready = wait_connections(list(conns), timeout=max(0.0, timeout))
        newest = None
        for conn in ready:
            w = conns[conn]
            try:
                while conn.poll():
                    self._on_message(w, conn.recv())
                    newest = w.heard
            except (EOFError, OSError):
                self._lose(w, 'its process ended')
        now = time.monotonic()
        for w in list(self._workers):
            if not w.process.is_alive():
                self._lose(w, f'its process ended (exit code {w.process.exitcode})')
            elif w.job is not None and now - w.heard > self.stall_timeout:
                self._lose(w, f'no report for {self.stall_timeout:.0f} s')
            elif not w.ready and now - w.heard > START_TIMEOUT:
                self._lose(w, f'not ready after {START_TIMEOUT:.0f} s')
        self._dispatch()
        return newest

    def close(self) -> None:
        for w in self._workers:
            try:
                w.conn.send(None)
            except (OSError, ValueError):
                pass
        end = time.monotonic() + 2.0
        for w in self._workers:
            w.process.join(max(0.0, end - time.monotonic()))
            if w.process.is_alive():
                w.process.kill()
                w.process.join(1.0)
            w.conn.close()
        self._workers = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ---- inside ------------------------------------------------------------------------------------
    def _on_message(self, w: _Worker, msg) -> None:
        kind, job, payload = msg
        w.heard = time.monotonic()
        if kind == 'ready':
            w.ready = True
            return
        st = self._status.get(job)
        if kind == 'progress':
            if st is not None and st.state == 'running':
                st.sim_time = float(payload)
            return
        w.job = None                       # done, failed or cancelled: the worker is free
        if st is None or st.state == 'cancelled':
            return
        if kind == 'done':
            st.state, st.result, st.sim_time = 'done', payload, float(payload.sim_time)
        elif kind == 'failed':
            st.state, st.result = 'failed', str(payload)

    def _lose(self, w: _Worker, why: str) -> None:
        """Replace a dead or hung worker; its job goes back to the queue (once) or fails."""
        if w not in self._workers:
            return
        if w.process.is_alive():
            w.process.kill()
        w.process.join(1.0)
        w.conn.close()
        self._workers[self._workers.index(w)] = self._start_worker()
        self.lost_workers += 1
        self.events.append(('worker lost', f'rehearsal worker {w.process.pid} replaced: {why}'))
        st = self._status.get(w.job) if w.job is not None else None
        if st is not None and st.state == 'running':
            if st.tries <= RETRIES:
                st.state = 'queued'
                self._queue.insert(0, w.job)
            else:
                st.state, st.result = 'failed', f'its worker was lost {st.tries} times ({why})'

    def _dispatch(self) -> None:
        for w in self._workers:
            if not self._queue:
                return
            if w.job is not None or not w.ready or not w.process.is_alive():
                continue
            job = self._queue.pop(0)
            st = self._status[job]
            st.state, st.tries = 'running', st.tries + 1
            w.cancel.value = -1
            w.job, w.heard = job, time.monotonic()
            try:
                w.conn.send((job, self._jobs[job]))
            except (OSError, ValueError):
                self._lose(w, 'its pipe is closed')


class RankedRehearsals:
    """The rehearsals of one planner reply (ranked grasps of one object) played on a pool.

    step() moves them along and returns True once the choice is made; choice() gives (index of the grasp
    to try or None, whether it is a last resort); used() the rehearsals the serial rule looked at. A
    rehearsal that failed to run is reported as an exception and skipped, as the rule says."""

    def __init__(self, pool: RehearsalPool, scene: str, objects: dict, palm, object_id: str, grasps,
                 config=None, *, limit: int = REHEARSALS, hand: str = 'softhand', engine: str = 'pybullet',
                 confirm: bool = True, max_sim_time: float = REHEARSAL_SIM_LIMIT, report=None):
        self.pool = pool
        self.grasps = list(grasps)
        self.rule = RankedChoice(len(self.grasps), limit, confirm)
        self._base = dict(scene=scene, hand=hand, engine=engine, palm=palm, object_id=object_id,
                          config=config, max_sim_time=max_sim_time)
        self._objects = {False: dict(objects), True: nudged(objects, object_id) if confirm else None}
        self._running: dict[Job, int] = {}      # job -> pool job id
        self._report = report
        self.progress_wall = time.monotonic()   # wall time of the newest sign of progress
        self.sim_time = 0.0                     # s simulated by its rehearsals (cancelled ones too)
        self.played = 0                         # rehearsals run (to the end or cancelled on the way)
        self._choice = None
        self._launch()

    def _launch(self) -> None:
        wanted = self.rule.wanted()
        for job in list(self._running):         # no longer needed: stop it
            if job not in wanted:
                self.pool.cancel(self._running.pop(job))
        for job in wanted:
            if len(self._running) >= self.pool.size:
                break
            if job not in self._running:
                self._running[job] = self.pool.submit(
                    objects=self._objects[job.confirming], grasp=self.grasps[job.rank], **self._base)

    def step(self, timeout: float = 0.0) -> bool:
        if self._choice is not None:
            return True
        heard = self.pool.poll(timeout)
        if heard is not None:
            self.progress_wall = max(self.progress_wall, heard)
        for job, pid in list(self._running.items()):
            st = self.pool.status(pid)
            if st.state not in ('done', 'failed'):
                continue
            del self._running[job]
            result = st.result if st.state == 'done' else None
            self.rule.record(job, result)
            self.played += 1
            self.sim_time += st.sim_time
            if self._report is not None:
                self._report(job.rank, result if result is not None else RuntimeError(st.result),
                             job.confirming)
        decided = self.rule.decision()
        if decided is not None:
            self._choice = decided
            self.cancel()
            return True
        self._launch()
        return False

    def run(self, poll: float = 0.05):
        """Block until the choice is made; returns (rank or None, last resort): the dry run's loop."""
        while not self.step(poll):
            pass
        return self._choice

    def choice(self):
        return self._choice

    def used(self) -> list:
        return self.rule.used()

    def cancel(self) -> None:
        """Stop every rehearsal of this reply still running or queued."""
        for pid in self._running.values():
            st = self.pool.status(pid)
            if st.state == 'running':
                self.played += 1
                self.sim_time += st.sim_time
            self.pool.cancel(pid)
        self._running.clear()


__all__ = ['JobStatus', 'PROGRESS_EVERY', 'STALL_TIMEOUT', 'RankedRehearsals', 'RehearsalPool',
           'available_cores', 'default_workers']
