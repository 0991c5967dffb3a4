"""The planner's replies on their way to the shelf machine in a node that runs on its own clock
(task_node), no rclpy: each reply with grasps rehearsed first on a RehearsalPool when there is one
(RankedRehearsals, stepped on the node's clock), then the reply the machine sees, with the grasp the
ranked rule chose. Rehearsals nobody will use (the request timed out or was superseded, the task
ended) are cancelled. As an attempt starts, the next object's grasps are rehearsed ahead in the world
the attempt's rehearsal predicts (softhand_task.rehearsal.ahead). It keeps what the summary reports:
every rehearsal the choice looked at, the choice per reply, and where the time went (planning,
rehearsing, the real attempts)."""

from __future__ import annotations

import queue
import time

from softhand_task.machine.shelf_task import PlanReply, PlanRequest
from softhand_task.rehearsal.ahead import RehearsalsAhead
from softhand_task.rehearsal.pool import RankedRehearsals


def _label(labels, rank: int, confirming: bool = False) -> str:
    return (labels[rank] or f'#{rank + 1}') + (' nudged' if confirming else '')


class PlannerReplies:
    """``asked`` when a request goes out, ``answered`` with the planner's grasps (or ``put`` an error
    reply), ``step`` on the node's clock, ``deliver`` the ready replies to the machine. ``pool`` None:
    no rehearsals, the planner's ranking as it is. ``log(level, text)`` gets the rehearsals' reports
    (level 'info', 'warning' or 'error'). ``plan_ahead(request, placing, done)`` asks the planner about
    ``request.object_id``, the object expected next, in the scene without ``placing`` (the one the
    attempt takes away), and calls ``done(grasps)`` with its ranked grasps (None: the call failed), at
    once or later; without it nothing is rehearsed ahead."""

    def __init__(self, task, pool=None, *, scene: str = 'shelf', hand: str = 'softhand',
                 engine: str = 'pybullet', limit: int = 0, confirm: bool = True, log=None,
                 clock=time.monotonic, plan_ahead=None):
        self.task = task              # the ShelfTask the replies go to
        self.pool = pool
        self.scene, self.hand, self.engine, self.limit, self.confirm = scene, hand, engine, limit, confirm
        self.log = log or (lambda level, text: None)
        self.clock = clock
        self.rehearsals = []  # every rehearsal the choice looked at: object, rank, outcome, sim and wall s
        self.choices = []     # per planner reply: object, the rank chosen (1 = the planner's best) or None
        # where the time goes: wall and sim seconds planning and rehearsing
        self.times = {'planning_wall_s': 0.0, 'rehearsing_wall_s': 0.0, 'rehearsal_sim_s': 0.0,
                      'rehearsals_run': 0}
        self.plan_ahead = plan_ahead
        self.ahead = RehearsalsAhead(pool, task.geometry) if pool is not None and plan_ahead else None
        # the planner request ahead still unanswered (a token): replies wait for its answer, so the world
        # does not move on before the scene it is about has been planned in
        self._ahead_asked = None
        self._ready = queue.Queue()     # PlanReply, rehearsed
        self._asked: dict = {}          # request id -> (object, wall time asked): the planner's part
        self._rehearsing = None         # (request, labels, grasps, RankedRehearsals, wall start) in work

    # ---- the planner's part -----------------------------------------------------------------------
    def asked(self, req) -> None:
        self._asked[req.request_id] = (req.object_id, self.clock())

    def asked_about(self, request_id: int) -> str | None:
        """The object a request was about (None: not asked)."""
        return self._asked.get(request_id, (None,))[0]

    def answered(self, req, objects: dict, grasps: list, labels: list, error: str | None = None) -> None:
        """The planner's ranked grasps for ``req`` (``objects``: every object where the request saw it,
        what a rehearsal copies): rehearsed when there is a pool and the machine still waits for them,
        else handed on as they are. ``error``: the call failed, a reply too (the machine retries or
        fails)."""
        self.times['planning_wall_s'] += self.clock() - self._asked[req.request_id][1]
        if error is not None:
            self.put(PlanReply(req.request_id, error=error))
            return
        if self.pool is not None and grasps and self.task.awaiting_plan == req.request_id:
            self._start_rehearsal(req, objects, grasps, labels)
            return
        if self.ahead is not None:
            self.ahead.drop()
        if not grasps:
            self.choices.append({'object': req.object_id, 'rank': None})
        self.put(PlanReply(req.request_id, tuple(grasps), tuple(labels)))

    def put(self, reply: PlanReply) -> None:
        self._ready.put(reply)

    @property
    def ready(self) -> bool:
        """A reply waits to be delivered."""
        return not self._ready.empty() and self._ahead_asked is None

    def deliver(self) -> None:
        while self.ready:
            self.task.on_plan(self._ready.get())

    # ---- rehearsals -------------------------------------------------------------------------------
    def _start_rehearsal(self, req, objects, grasps, labels):
        """Play the reply's best grasps on the pool (softhand_task.rehearsal.pool.RankedRehearsals)."""
        self._cancel_rehearsing()

        def report(rank, r, confirming):
            label = _label(labels, rank, confirming)
            if isinstance(r, Exception):
                self.log('error', f'rehearsal of {req.object_id} {label} failed: {r}')
                return
            self.log('info', f'rehearsal {req.object_id} {label}: {r.outcome} '
                             f'({r.sim_time:.1f} s sim in {r.wall_time:.1f} s)')

        work = RankedRehearsals(self.pool, self.scene, objects, req.palm, req.object_id, grasps,
                                self.task.cfg, limit=self.limit, hand=self.hand, engine=self.engine,
                                confirm=self.confirm, report=report, ahead=self.ahead)
        self._rehearsing = (req, labels, grasps, work, self.clock())

    def _play_ahead(self, req, work) -> None:
        """The attempt about to start was rehearsed: ask about the object the next round would ask first,
        in the world that rehearsal left, and rehearse its best grasps there on the idle workers."""
        expected = None if self.ahead is None else self.ahead.expected(self.task, work, req.object_id)
        if expected is None:
            return
        oid, objects, palm = expected
        token = self._ahead_asked = object()

        def done(grasps):
            if self._ahead_asked is not token:
                return   # cancelled meanwhile
            self._ahead_asked = None
            if grasps and not self.task.finished:
                self.ahead.play(objects, palm, oid, list(grasps), confirm=self.confirm, limit=self.limit,
                                scene=self.scene, hand=self.hand, engine=self.engine, config=self.task.cfg)

        self.plan_ahead(PlanRequest(0, oid, objects[oid], palm), req.object_id, done)

    def step(self) -> None:
        """Move the rehearsals along; their progress keeps the request alive; hand the choice over."""
        if self._rehearsing is None:
            if self.ahead is not None and self.ahead.pending:
                if self.task.finished:
                    self.ahead.drop()
                self.pool.poll()   # the rehearsals ahead go on meanwhile
            return
        req, labels, grasps, work, wall0 = self._rehearsing
        if self.task.awaiting_plan != req.request_id or self.task.finished:
            self.cancel()        # timed out, superseded or ended: nobody needs it
            return
        done = work.step()
        for _, text in self.pool.events:
            self.log('warning', text)
        self.pool.events.clear()
        self.task.plan_progress(req.request_id, work.progress_wall)
        if not done:
            return
        self._rehearsing = None
        self._account(work, wall0)
        for job, r in work.used():
            if r is None:
                continue
            self.rehearsals.append({'object': req.object_id, 'rank': job.rank + 1,
                                    'grasp': _label(labels, job.rank, job.confirming),
                                    'nudged': job.confirming, 'outcome': r.outcome,
                                    'sim_s': round(r.sim_time, 2), 'wall_s': round(r.wall_time, 2)})
        k, last_resort = work.choice()
        self.choices.append({'object': req.object_id, 'rank': None if k is None else k + 1,
                             'last_resort': last_resort})
        chosen, chosen_labels = ([grasps[k]], [f'{_label(labels, k)} rehearsed']) if k is not None \
            else ([], [])
        self.put(PlanReply(req.request_id, tuple(chosen), tuple(chosen_labels), last_resort=last_resort))
        if k is not None:
            self._play_ahead(req, work)

    def _account(self, work, wall0):
        self.times['rehearsing_wall_s'] += self.clock() - wall0
        self.times['rehearsal_sim_s'] += work.sim_time
        self.times['rehearsals_run'] += work.played

    def cancel(self) -> None:
        """Stop the rehearsals in work and ahead (nobody needs them)."""
        self._ahead_asked = None
        if self.ahead is not None:
            self.ahead.drop()
        self._cancel_rehearsing()

    def _cancel_rehearsing(self) -> None:
        if self._rehearsing is not None:
            *_, work, wall0 = self._rehearsing
            work.cancel()
            self._account(work, wall0)
            self._rehearsing = None

    def close(self) -> None:
        """Stop the rehearsal workers (at shutdown)."""
        self.cancel()
        if self.pool is not None:
            self.pool.close()
            self.pool = None

    # ---- the report -------------------------------------------------------------------------------
    def time_budget(self, task_wall: float, attempts_sim: float) -> dict:
        """Wall and sim seconds spent planning (the planner's replies), rehearsing (the machine waiting
        for the pool) and in the real attempts (the rest of the task's ``task_wall`` s;
        ``attempts_sim``: the task's sim time), the rehearsal workers, and the rehearsals played ahead
        and adopted."""
        t = self.times
        ahead = self.ahead
        return {'planning_wall_s': round(t['planning_wall_s'], 2),
                'rehearsing_wall_s': round(t['rehearsing_wall_s'], 2),
                'rehearsal_sim_s': round(t['rehearsal_sim_s'] + (ahead.dropped_sim if ahead else 0.0), 2),
                'rehearsals_run': t['rehearsals_run'],
                'attempts_wall_s': round(max(0.0, task_wall - t['planning_wall_s']
                                             - t['rehearsing_wall_s']), 2),
                'attempts_sim_s': round(attempts_sim, 2),
                'rehearsal_workers': self.pool.size if self.pool is not None else 0,
                'rehearsals_ahead': ahead.played if ahead is not None else 0,
                'rehearsals_adopted': ahead.adopted if ahead is not None else 0}
