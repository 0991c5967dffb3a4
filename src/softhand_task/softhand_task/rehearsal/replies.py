"""The planner's replies on their way to the shelf machine in a node that runs on its own clock
(task_node), no rclpy: each reply with grasps rehearsed first on a RehearsalPool when there is one
(RankedRehearsals, stepped on the node's clock), then the reply the machine sees, with the grasp the
ranked rule chose. Rehearsals nobody will use (the request timed out or was superseded, the task
ended) are cancelled. It keeps what the summary reports of them: every rehearsal the choice looked at,
the choice per reply, and where the time went (planning, rehearsing, the real attempts)."""

from __future__ import annotations

import queue
import time

from softhand_task.machine.shelf_task import PlanReply
from softhand_task.rehearsal.pool import RankedRehearsals


def _label(labels, rank: int, confirming: bool = False) -> str:
    return (labels[rank] or f'#{rank + 1}') + (' nudged' if confirming else '')


class PlannerReplies:
    """``asked`` when a request goes out, ``answered`` with the planner's grasps (or ``put`` an error
    reply), ``step`` on the node's clock, ``deliver`` the ready replies to the machine. ``pool`` None:
    no rehearsals, the planner's ranking as it is. ``log(level, text)`` gets the rehearsals' reports
    (level 'info', 'warning' or 'error')."""

    def __init__(self, task, pool=None, *, scene: str = 'shelf', hand: str = 'softhand',
                 engine: str = 'pybullet', limit: int = 0, confirm: bool = True, log=None,
                 clock=time.monotonic):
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
        if not grasps:
            self.choices.append({'object': req.object_id, 'rank': None})
        self.put(PlanReply(req.request_id, tuple(grasps), tuple(labels)))

    def put(self, reply: PlanReply) -> None:
        self._ready.put(reply)

    @property
    def ready(self) -> bool:
        """A reply waits to be delivered."""
        return not self._ready.empty()

    def deliver(self) -> None:
        while not self._ready.empty():
            self.task.on_plan(self._ready.get())

    # ---- rehearsals -------------------------------------------------------------------------------
    def _start_rehearsal(self, req, objects, grasps, labels):
        """Play the reply's best grasps on the pool (softhand_task.rehearsal.pool.RankedRehearsals)."""
        self.cancel()

        def report(rank, r, confirming):
            label = _label(labels, rank, confirming)
            if isinstance(r, Exception):
                self.log('error', f'rehearsal of {req.object_id} {label} failed: {r}')
                return
            self.log('info', f'rehearsal {req.object_id} {label}: {r.outcome} '
                             f'({r.sim_time:.1f} s sim in {r.wall_time:.1f} s)')

        work = RankedRehearsals(self.pool, self.scene, objects, req.palm, req.object_id, grasps,
                                self.task.cfg, limit=self.limit, hand=self.hand, engine=self.engine,
                                confirm=self.confirm, report=report)
        self._rehearsing = (req, labels, grasps, work, self.clock())

    def step(self) -> None:
        """Move the rehearsals along; their progress keeps the request alive; hand the choice over."""
        if self._rehearsing is None:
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

    def _account(self, work, wall0):
        self.times['rehearsing_wall_s'] += self.clock() - wall0
        self.times['rehearsal_sim_s'] += work.sim_time
        self.times['rehearsals_run'] += work.played

    def cancel(self) -> None:
        """Stop the rehearsals in work (nobody needs them)."""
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
        """Wall and sim seconds spent planning (the planner's replies), rehearsing (the pool) and in the
        real attempts (the rest of the task's ``task_wall`` s; ``attempts_sim``: the task's sim time),
        and the rehearsal workers."""
        t = self.times
        return {'planning_wall_s': round(t['planning_wall_s'], 2),
                'rehearsing_wall_s': round(t['rehearsing_wall_s'], 2),
                'rehearsal_sim_s': round(t['rehearsal_sim_s'], 2), 'rehearsals_run': t['rehearsals_run'],
                'attempts_wall_s': round(max(0.0, task_wall - t['planning_wall_s']
                                             - t['rehearsing_wall_s']), 2),
                'attempts_sim_s': round(attempts_sim, 2),
                'rehearsal_workers': self.pool.size if self.pool is not None else 0}
