"""The pick-from-shelf state machine (competition task 2; paper Sect. 7.2, online phase).

Plain Python, no rclpy: the task node feeds it observations (sim time, wall time, the pose of the grasp
frame H, the objects' poses from the simulator's scene, service replies) and executes what it returns
(a target pose of H, a synergy command, a request to the planner). Every pose is of the grasp frame H
(z out of the palm toward the object, y along the fingers) in the world frame; the node converts to the
hand base with the hand model's T_base_grasp.

One attempt, after the 2016 team's machine (reference competition.md):

    wait -> select -> parking -> aligning -> approaching -> grasping -> lifting -> withdrawing
         -> moving -> releasing -> verifying -> select ...

- select: remaining objects (still on the shelf, not given up), front-most first; ask the planner for
  each until one has a grasp not tried yet. None for any: done, saying why.
- parking: rotate to the grasp orientation at a safe pose in front of the shelf (TaskGeometry.is_safe).
- aligning: straight to the pre-grasp, ``standoff`` behind the grasp along -z of H; for a top grasp
  under the shelf's top (softhand_planner.scene.approach, the planner's rule too) in front of the shelf,
  raised ``SLIDE_DROP`` above the grasp.
- approaching: straight line to the grasp (a slid top grasp: level into the shelf, then down).
  grasping: close. lifting: +``lift`` in world z, at least what the planner checked (``lip_clear``) and
  more only where the whole hand (``hand_points``; without them a top grasp's ``palm_back``) has room
  under the shelf's top; the object must have risen with the hand, and a sagging object is lifted on
  (within that room and ``lift_max``) until it clears the shelf's lip. withdrawing: back along the
  approach line (a slid grasp: level), out to the safe pose (raised).
- moving: above the box; the object counts as dropped when more than ``drop_distance`` from the palm.
- releasing: open, then shake along the palm normal so the object falls. verifying: the simulator's
  scene must show the object at rest inside the box: +5.
- recovering (after a failed grasp): a raised hand in the shelf first sets the object back down at
  the grasp; open on a ramp; back out of the shelf along the approach line (once withdrawing, straight
  on out, never back in); the object is tried again with its next grasp (grasps are remembered in
  the object frame, so a moved object does not get the same grasp twice) until ``max_attempts``.
- failed: the simulator reset (its clock went back, or the hand jumped: a reset puts it back at the
  start, farther than the servoed wrist can move between two observations), it stopped advancing,
  or the planner did not answer after bounded retries. Nothing waits without a bound.

Motion targets are min-jerk interpolations (position lerp, quaternion slerp) evaluated on a motion clock
that advances with sim time but at most ``max_motion_step`` per update, so a starved task moves slower,
never in jumps. Determinism: the same observations give the same commands.

ShelfTask here keeps the transitions, the objects' records and SELECT; beside it: the vocabulary
(task_types: states, geometry, configuration, observation, command, records), the motion (motion: paths
on the motion clock, ramps), one attempt's phases parking .. verifying and recovering (attempt) and
the planner exchange (planner_exchange). Their public names are importable from here.
"""

from __future__ import annotations

import math

import numpy as np

from softhand_planner.scene.approach import SLIDE_DROP, ApproachRule
from softhand_sim.poses import Pose, min_jerk, rotation_angle
from softhand_task.machine.attempt import LIFT_TOLERANCE, Attempt
from softhand_task.machine.motion import Motion, interpolate, ramp, slerp, translated
from softhand_task.machine.planner_exchange import (
    GiveUp,
    NoGraspLeft,
    PlannerExchange,
    PlanReply,
    PlanRequest,
)
from softhand_task.machine.task_types import (
    FINAL_STATES,
    OPEN_RESULTS,
    Command,
    ObjectRecord,
    Observation,
    Result,
    State,
    TaskConfig,
    TaskError,
    TaskGeometry,
)

# the machine's names, where its users import them from
__all__ = ['FINAL_STATES', 'LIFT_TOLERANCE', 'Command', 'ObjectRecord', 'Observation',
           'PlanReply', 'PlanRequest', 'Result', 'ShelfTask', 'State', 'TaskConfig', 'TaskError',
           'TaskGeometry', 'interpolate', 'min_jerk', 'ramp', 'slerp', 'translated']



class ShelfTask:
    """The state machine. Call update(obs) at every tick and execute the returned Command; answer each
    PlanRequest with on_plan(); start() leaves WAIT. summary(), score and reason report the run."""

    def __init__(self, geometry: TaskGeometry, config: TaskConfig | None = None, hand_points=None):
        """hand_points: (N, 3) points in H that bound the open and the closed hand
        (HandModel.extent_points), for the room a grasp has to rise under the shelf's top; None: a
        grasp from the front rises only what the planner checked (lip_clear), a top grasp to
        palm_back under the top."""
        self.geometry = geometry
        self.hand_points = (None if hand_points is None
                            else np.asarray(hand_points, dtype=float).reshape(-1, 3))
        self.cfg = config or TaskConfig()
        self.approach = ApproachRule(self.cfg.standoff, SLIDE_DROP, geometry.slide, geometry.slide_entry)
        self.state = State.WAIT
        self.reason = ''
        self.records: dict[str, ObjectRecord] = {}
        self.transitions: list = []   # (sim time, from, to, why)
        self.score = 0
        self._started = False
        self._obs: Observation | None = None
        self._last_t: float | None = None
        self._t_progress_wall: float | None = None
        self.motion = Motion(self.cfg)   # the H target along its path, and the synergy
        self._attempt: Attempt | None = None
        self.exchange = PlannerExchange(self.cfg)   # select: the requests, replies and retries
        self._wait_wall: float | None = None
        self._last_palm: Pose | None = None

    # ---- inputs -----------------------------------------------------------------------------------
    def start(self) -> tuple[bool, str]:
        """Leave WAIT (the start service). Returns (accepted, message)."""
        if self.state != State.WAIT:
            return False, f'task already {self.state.value}'
        if self._started:
            return False, 'task already started: it waits for the first scene'
        self._started = True
        return True, 'task started'

    def on_plan(self, reply: PlanReply) -> None:
        """The planner's reply to a PlanRequest (handled at the next update)."""
        if not isinstance(reply, PlanReply):
            raise TaskError(f'on_plan() needs a PlanReply, got {reply!r}')
        self.exchange.on_reply(reply)

    def plan_progress(self, request_id: int, wall: float) -> None:
        """A sign of progress on request_id at wall time ``wall`` (the planner at work, a rehearsal worker
        stepping): planner_timeout counts from the newest one, so only a silent peer times out, however
        long the work takes."""
        self.exchange.progress(request_id, wall)

    def abort(self, obs: Observation, reason: str) -> None:
        """End the task as failed for a reason the node saw (a peer gone silent)."""
        if self.state not in FINAL_STATES:
            self._fail(obs, reason)

    # ---- the step ---------------------------------------------------------------------------------
    def update(self, obs: Observation) -> Command:
        if not isinstance(obs, Observation) or not math.isfinite(obs.t) or not math.isfinite(obs.wall):
            raise TaskError(f'update() needs an Observation with finite t and wall, got {obs!r}')
        if self.state in FINAL_STATES:
            return Command(request=None)
        prev_t = self._last_t
        if obs.sim_reset or (prev_t is not None and obs.t < prev_t - 1e-6):
            self._fail(obs, f'simulator reset at sim time {obs.t:.2f} s (clock went back from '
                            f'{prev_t if prev_t is not None else 0.0:.2f} s): stopping')
            return Command()
        dt = 0.0 if prev_t is None else obs.t - prev_t
        if (self.state != State.WAIT and obs.palm is not None and self._last_palm is not None
                and dt < 0.5):
            jump = float(np.linalg.norm(obs.palm.position - self._last_palm.position))
            if jump > self.cfg.reset_jump + 1.0 * dt:
                self._fail(obs, f'simulator reset at sim time {obs.t:.2f} s (the hand jumped '
                                f'{jump:.2f} m): stopping')
                return Command()
        if obs.palm is not None:
            self._last_palm = obs.palm
        if self._t_progress_wall is None or dt > 0.0:
            self._t_progress_wall = obs.wall
        self._last_t = obs.t
        self._obs = obs
        self.motion.tick(dt)

        if not self.records and obs.objects:
            self.records = {k: ObjectRecord(k) for k in sorted(obs.objects)}
        self.score = self._score(obs)
        if self.motion.target is None and obs.palm is not None:
            self.motion.target = obs.palm

        if self.state == State.WAIT:
            self._do_wait(obs)
            return Command()
        # sim time must advance while the machine works (the planner's wait is on wall time)
        if self.state != State.SELECT and obs.wall - self._t_progress_wall > self.cfg.sim_timeout:
            self._fail(obs, f'simulator time did not advance for {self.cfg.sim_timeout:.0f} s: stopping')
            return Command()

        request = None
        if self.state == State.SELECT:
            request = self._do_select(obs)
        else:
            self._attempt.step(self.state, obs)
        m = self.motion
        if self.state in FINAL_STATES:
            return Command(synergy=m.sigma if self.state == State.DONE else None)
        m.follow()
        return Command(palm_target=m.target, synergy=m.sigma, request=request)

    def _do_wait(self, obs):
        if self._started:
            # leave only with a scene and a palm pose; the simulator gets sim_timeout to give both
            if obs.objects and obs.palm is not None:
                self.goto(State.SELECT, obs, 'started')
            elif self._wait_wall is None:
                self._wait_wall = obs.wall
            elif obs.wall - self._wait_wall > self.cfg.sim_timeout:
                missing = 'objects in the scene' if not obs.objects else 'a wrist pose'
                self._fail(obs, f'no {missing} from the simulator in {self.cfg.sim_timeout:.0f} s')

    # ---- reports ----------------------------------------------------------------------------------
    @property
    def started(self) -> bool:
        return self._started

    @property
    def finished(self) -> bool:
        return self.state in FINAL_STATES

    @property
    def awaiting_plan(self) -> int | None:
        """The id of the planner request the machine waits for (None: it waits for none)."""
        return self.exchange.awaiting

    @property
    def waits_for_planner(self) -> bool:
        """In SELECT with a planner request out or a retry due: nothing to do until the planner answers
        (a lock-step node holds the world meanwhile)."""
        return self.state == State.SELECT and self.exchange.waiting

    @property
    def current_object(self) -> str:
        return self._attempt.object_id if self._attempt is not None else ''

    def placed(self) -> list:
        """Objects the simulator's last scene shows inside the box."""
        if self._obs is None:
            return []
        return sorted(k for k, p in self._obs.objects.items() if k in self.records
                      and self.geometry.in_box(p.position))

    def summary(self) -> list:
        return [r.as_dict() for r in self.records.values()]

    # ---- transitions ------------------------------------------------------------------------------
    def goto(self, state: State, obs: Observation, why: str = '', waypoints=None) -> None:
        """The transition to ``state`` (recorded with ``why``) and its motion through ``waypoints`` (the
        attempt's phases move the machine on with it too). Back in SELECT the attempt is over."""
        self.transitions.append((obs.t, self.state.value, state.value, why))
        self.state = state
        if state == State.SELECT:
            self.exchange.end_round()
            self._attempt = None
        self.motion.restart(obs.palm, waypoints)

    def _finish(self, obs, reason: str) -> None:
        self.reason = reason
        for r in self.records.values():
            if r.result in OPEN_RESULTS:
                r.result = Result.NO_GRASP if r.result == Result.NOT_TRIED else Result.GAVE_UP
        self.goto(State.DONE, obs, reason)

    def _fail(self, obs, reason: str) -> None:
        self.reason = reason
        for r in self.records.values():
            if r.result == Result.IN_PROGRESS:
                r.result = Result.INTERRUPTED
                r.t_end = obs.t
        self.goto(State.FAILED, obs, reason)

    def _score(self, obs) -> float:
        """The rules' score of the scene now: objects in the box, and objects lost (outside the pick
        space and the box, the one in the hand aside)."""
        geo, placed, lost = self.geometry, 0, 0
        counts_lost = geo.rules.points_lost != 0.0   # the shelf's rules count only what is placed
        held = self.current_object if self.state not in (State.SELECT, *FINAL_STATES) else ''
        for k in self.records:
            p = obs.objects.get(k)
            if p is not None and geo.in_box(p.position):
                placed += 1
            elif counts_lost and k != held and (p is None or not geo.in_pick(p.position)):
                lost += 1
        return geo.rules.score(placed, lost)

    def _remaining(self, obs) -> list:
        """Objects still in the pick space and not given up, first along the rules' first_along (the
        shelf: front-most, smallest x); those buried under another one (the rules' bury_distance) after
        the others (a ball under one the hand cannot hold still gets its turn)."""
        out = []
        for k, r in self.records.items():
            p = obs.objects.get(k)
            if p is None:
                if r.result in OPEN_RESULTS:
                    r.result, r.t_end = Result.LOST, obs.t
                continue
            if self.geometry.in_box(p.position):
                if r.result != Result.PLACED:
                    r.result, r.t_end = Result.PLACED, obs.t
                continue
            if not self.geometry.in_pick(p.position):
                if r.result in OPEN_RESULTS:
                    r.result, r.t_end = Result.LOST, obs.t
                continue
            if r.attempts >= self.cfg.max_attempts:
                if r.result in OPEN_RESULTS:
                    r.result, r.t_end = Result.GAVE_UP, obs.t
                continue
            out.append((float(np.dot(p.position, self.geometry.rules.first_along)), k))
        order = [k for _, k in sorted(out)]
        buried = [k for k in order if self._buried(k, obs, order)]
        return [k for k in order if k not in buried] + buried

    def _buried(self, k, obs, others) -> bool:
        d = self.geometry.rules.bury_distance
        if d <= 0.0:
            return False
        p = obs.objects[k].position
        return any(obs.objects[j].position[2] > p[2] and float(np.linalg.norm(obs.objects[j].position[:2]
                                                                               - p[:2])) < d
                   for j in others if j != k)

    # ---- select -----------------------------------------------------------------------------------
    def _do_select(self, obs):
        ex = self.exchange
        if ex.queue is None:   # a new round: every remaining object, front-most first
            ex.new_round(self._remaining(obs))
            if not ex.queue:
                self._finish(obs, f'no object left to try: {self._tally()}')
                return None
        out = ex.step(obs, lambda req, grasps, labels: self._choose(req, grasps, labels, obs) is not None)
        if isinstance(out, GiveUp):
            self._fail(obs, out.reason)
        elif isinstance(out, NoGraspLeft):
            why = ', '.join(f'{k} ({self._why_no_grasp(k)})' for k in out.object_ids)
            self._finish(obs, f'no feasible grasp for any remaining object: {why}')
        else:
            return out   # a PlanRequest to send, or None
        return None

    def _tally(self) -> str:
        by = {}
        for k, r in self.records.items():
            by.setdefault(r.result, []).append(k)
        return '; '.join(f'{res}: {", ".join(ks)}' for res, ks in sorted(by.items()))

    def _why_no_grasp(self, object_id) -> str:
        r = self.records[object_id]
        if r.tried:
            return f'{len(r.tried)} grasp(s) tried, no other feasible'
        return 'the planner found no collision-free grasp'

    def _choose(self, req: PlanRequest, grasps, labels, obs) -> Attempt | None:
        """The first grasp not tried before (compared in the object frame); start the attempt."""
        rec = self.records[req.object_id]
        obj_now = obs.objects.get(req.object_id, req.object_pose)
        inv = req.object_pose.inverse()
        for rank, g in enumerate(grasps):
            local = inv * g
            if any(float(np.linalg.norm(local.position - t.position)) < self.cfg.same_grasp_distance
                   and rotation_angle(local.quaternion, t.quaternion) < self.cfg.same_grasp_angle
                   for t in rec.tried):
                continue
            # the object may have moved a little since the request: follow it
            g_now = obj_now * local
            rec.tried.append(local)
            rec.attempts += 1
            rec.result = Result.IN_PROGRESS
            if rec.t_first is None:
                rec.t_first = obs.t
            label = labels[rank] if rank < len(labels) and labels[rank] else f'#{rank + 1}'
            p = local.position
            rec.grasp = f'{label} @({p[0]:+.3f},{p[1]:+.3f},{p[2]:+.3f})'
            self._attempt = Attempt(self, rec, g_now, obs)
            self._attempt.begin(obs)
            return self._attempt
        return None
