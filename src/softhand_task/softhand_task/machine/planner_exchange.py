"""The machine's side of the planner exchange in SELECT: a round over the remaining objects, one
request out at a time, the replies, a retry after an error, the timeout counted from the planner's
last sign of progress, and the last resort (marginal grasps and grasps that knock a neighbour over,
tried after every other object of the round). Plain Python, no ROS: ShelfTask owns one."""

from __future__ import annotations

import math
from dataclasses import dataclass

from softhand_sim.poses import Pose


@dataclass(frozen=True)
class PlanRequest:
    """Ask the planner for ranked grasps (poses of H in the world) of one object at its pose."""

    request_id: int
    object_id: str
    object_pose: Pose
    palm: Pose | None


@dataclass(frozen=True)
class PlanReply:
    """The planner's answer to one PlanRequest: ranked grasps (poses of H in the world, may be empty)
    with their labels, or ``error``, why the call failed (service missing, call failed).
    ``last_resort``: the grasps are marginal or knock a neighbour over (rehearsals saw it), tried only
    when no other object of the round has a grasp."""

    request_id: int
    grasps: tuple = ()
    labels: tuple = ()
    error: str | None = None
    last_resort: bool = False


@dataclass(frozen=True)
class GiveUp:
    """The planner failed or stayed silent too often: the task fails for ``reason``."""

    reason: str


@dataclass(frozen=True)
class NoGraspLeft:
    """Every object of the round was asked and none has a grasp to try."""

    object_ids: tuple


class PlannerExchange:
    """``step(obs, choose)`` once per SELECT update returns a PlanRequest to send, ``GiveUp``,
    ``NoGraspLeft``, or None (waiting, or ``choose`` started an attempt). ``choose(request, grasps,
    labels)`` is the machine's pick from a reply: True when it started an attempt."""

    def __init__(self, cfg):
        self.cfg = cfg                # planner_timeout, planner_retries, planner_retry_delay
        self.queue: list | None = None   # objects still to ask about this round (None: no round)
        self.no_grasp: list = []      # objects with no untried grasp in this round
        self.last_resort: list = []   # (request, grasps, labels) of last-resort replies
        self.deferred: set = set()    # objects whose newest reply was a last resort: asked last
        self.pending: PlanRequest | None = None
        self.pending_wall = 0.0       # wall time of the pending request's last sign of progress
        self.tries = 0                # consecutive failed or silent requests
        self.retry_at: float | None = None
        self._next_id = 1
        self._replies: list = []

    # ---- inputs -----------------------------------------------------------------------------------
    def on_reply(self, reply: PlanReply) -> None:
        self._replies.append(reply)

    def progress(self, request_id: int, wall: float) -> None:
        """A sign of progress on request_id at wall time ``wall``: the timeout counts from the newest."""
        if self.pending is not None and self.pending.request_id == request_id and math.isfinite(wall):
            self.pending_wall = max(self.pending_wall, float(wall))

    @property
    def awaiting(self) -> int | None:
        return self.pending.request_id if self.pending is not None else None

    @property
    def waiting(self) -> bool:
        """A request out or a retry due."""
        return self.pending is not None or self.retry_at is not None

    # ---- the round --------------------------------------------------------------------------------
    def new_round(self, object_ids) -> None:
        """Ask about object_ids in their order, the ones deferred by a previous round last: the
        others may well have a clean grasp, and asking a deferred one again costs its rehearsals."""
        ids = list(object_ids)
        self.queue = [k for k in ids if k not in self.deferred] + [k for k in ids if k in self.deferred]
        self.no_grasp = []
        self.last_resort = []

    def end_round(self) -> None:
        self.queue = None

    def step(self, obs, choose):
        out = self._take_replies(obs, choose)
        if out is not _GO_ON:
            return out
        if self.pending is not None:
            if obs.wall - self.pending_wall <= self.cfg.planner_timeout:
                return None
            self.tries += 1
            oid = self.pending.object_id
            self.pending = None
            if self.tries > self.cfg.planner_retries:
                return GiveUp(f'planner silent for {self.cfg.planner_timeout:.0f} s on {oid} (no reply and '
                              f'no sign of progress), {self.tries} times: stopping')
            self.queue.insert(0, oid)
            self.retry_at = obs.wall   # a timeout already waited long enough
        if self.retry_at is not None and obs.wall < self.retry_at:
            return None
        self.retry_at = None
        while self.queue:
            oid = self.queue.pop(0)
            pose = obs.objects.get(oid)
            if pose is None:
                continue
            self.pending = PlanRequest(self._next_id, oid, pose, obs.palm)
            self._next_id += 1
            self.pending_wall = obs.wall
            return self.pending
        # every remaining object asked: none has a clean untried grasp; a last resort then
        while self.last_resort:
            req, grasps, labels = self.last_resort.pop(0)
            if choose(req, grasps, labels):
                self.last_resort = []
                return None
            self.no_grasp.append(req.object_id)
        left, self.no_grasp = tuple(self.no_grasp), []
        return NoGraspLeft(left)

    def _take_replies(self, obs, choose):
        replies, self._replies = self._replies, []
        for reply in replies:
            if self.pending is None or reply.request_id != self.pending.request_id:
                continue   # a late reply to a request already given up: ignored
            req = self.pending
            self.pending = None
            if reply.error:
                self.tries += 1
                self.retry_at = obs.wall + self.cfg.planner_retry_delay
                if self.tries > self.cfg.planner_retries:
                    return GiveUp(f'planner failed {self.tries} times for {req.object_id}: {reply.error}')
                self.queue.insert(0, req.object_id)
                continue
            self.tries = 0
            grasps, labels = list(reply.grasps), list(reply.labels)
            if reply.last_resort and grasps:
                self.last_resort.append((req, grasps, labels))   # after every other object
                self.deferred.add(req.object_id)
                continue
            self.deferred.discard(req.object_id)
            if choose(req, grasps, labels):
                return None
            self.no_grasp.append(req.object_id)
        return _GO_ON


_GO_ON = object()   # the replies decided nothing: go on with timeouts and requests
