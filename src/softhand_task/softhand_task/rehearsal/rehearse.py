"""Rehearsal: an attempt of the shelf task played first in a private copy of the world (no rclpy).

The competition allowed full knowledge of the objects' states (reference competition.md), so before the
hand tries a grasp the task can play that attempt in its own model of the world: the simulator's
SimWorld (the same emulator, scene and settings as sim_node) built with every object where the scene
shows it now and the hand where it is, stepped in lock-step with a ShelfTask that knows only the target
object and is offered only that grasp. The outcome (placed in the box, or why not) ranks the planner's
grasps before the real attempt: a grasp whose hand lands on a neighbour, pushes the object away, or
lets it slip on the way out is dropped without costing a real attempt. Nothing here touches the real
world; the grasp still has to hold there by contact and friction alone.

``drive`` is the lock-step loop (one task update per control step, sim time for the task's clocks), so
a rehearsal is a function of its inputs: the same scene, poses and grasp give the same result.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

from softhand_sim.emulator.sim_world import SimulationExploded, SimWorld
from softhand_sim.engine import DEFAULT_ENGINE
from softhand_sim.poses import Pose
from softhand_task.machine.shelf_task import (
    Observation,
    PlanReply,
    ShelfTask,
    State,
    TaskConfig,
    TaskGeometry,
)

REHEARSAL_SIM_LIMIT = 45.0   # s of sim time one rehearsal may run (an attempt takes 10-25 s; a clinging
                             # object's palm-down release rounds up to 40)
REHEARSALS = 10              # grasps rehearsed per planner reply at most, best first (task_node's default)
CONFIRM_SHIFT = 0.003   # m, and
CONFIRM_TURN = math.radians(1.5)   # rad: the object nudged for a confirming rehearsal
TOPPLE_ANGLE = math.radians(30.0)   # a neighbour tilted this far by an attempt was knocked over (a
                                    # standing book lying down has no grasp left)


@dataclass(frozen=True)
class Rehearsal:
    """The outcome of one rehearsed attempt."""

    object_id: str
    placed: bool
    reason: str              # 'placed', or the attempt's failure ('not lifted (rose 1.3 cm)', ...)
    disturbed: tuple         # other objects the attempt knocked out of the shelf (not into the box)
    sim_time: float          # s simulated
    wall_time: float         # s
    toppled: tuple = ()      # other objects still in the shelf that it tilted by TOPPLE_ANGLE or more

    @property
    def ok(self) -> bool:
        """Placed, and no other object knocked off the shelf or over."""
        return self.placed and not self.disturbed and not self.toppled

    @property
    def outcome(self) -> str:
        """One line for logs and summaries."""
        text = 'placed' if self.placed else self.reason
        if self.disturbed:
            text += f'; knocked {", ".join(self.disturbed)} off the shelf'
        if self.toppled:
            text += f'; knocked {", ".join(self.toppled)} over'
        return text


def drive(world: SimWorld, task: ShelfTask, plan, *, max_sim_time: float, visible=None, until=None,
          on_step=None) -> float:
    """Step world and task in lock-step until the task ends, ``until(task)`` is true, or max_sim_time
    (s) has passed. plan(request, poses) -> (grasps, labels[, last_resort]) answers the task's planner
    requests (poses: every object's world pose); visible: the object ids the task observes (None = all);
    on_step(t) after every step. Returns the sim time driven."""
    T_bg = Pose.from_matrix(world.model.T_base_grasp)
    T_gb = T_bg.inverse()
    ids = [o.id for o in world.scene.objects]
    # the poses read every step: the visible objects' only (a rehearsal's task sees one of five)
    wanted = None if visible is None else set(visible)
    shown = None if wanted is None else [i for i, k in enumerate(ids) if k in wanted]
    shown_ids = ids if shown is None else [ids[i] for i in shown]
    t0 = world.sim_time_ns
    t = 0.0
    while not task.finished and t <= max_sim_time:
        t = (world.sim_time_ns - t0) * 1e-9
        seen = dict(zip(shown_ids, world.object_poses(shown)))
        cmd = task.update(Observation(t, t, world.emulator.base_pose() * T_bg, seen))
        if cmd.request is not None:
            poses = seen if shown is None else dict(zip(ids, world.object_poses()))
            grasps, labels, *last = plan(cmd.request, poses)
            task.on_plan(PlanReply(cmd.request.request_id, tuple(grasps or ()), tuple(labels or ()),
                                   last_resort=bool(last and last[0])))
        if cmd.palm_target is not None:
            world.command_wrist_pose(cmd.palm_target * T_gb)
        if cmd.synergy is not None:
            world.command_synergy(cmd.synergy)
        if until is not None and until(task):
            break
        world.step()
        if on_step is not None:
            on_step(t)
    return t


class Cancelled(Exception):
    """Raised by a progress callback to stop a rehearsal whose result nobody will use."""


class WorldCache:
    """One SimWorld kept between rehearsals and rebuilt only when the scene changes (its fixtures, the
    hand, the set of objects, the physics engine): each rehearsal restarts it (SimWorld.restart) with
    the objects where the scene shows them, so a rehearsal gives the same result whatever this world
    played before."""

    def __init__(self):
        self._key = None
        self._world: SimWorld | None = None
        self.builds = 0

    def world(self, scene: str, hand: str, object_ids, engine: str = DEFAULT_ENGINE) -> SimWorld:
        ids = sorted(object_ids)
        key = (scene, hand, tuple(ids), engine)
        if key != self._key or self._world is None:
            self.close()
            # built with the objects apart, far from everything: restart places them
            parked = [Pose((10.0 + 2.0 * k, 0.0, 1.0)) for k in range(len(ids))]
            self._world = SimWorld(hand, scene, objects=ids, object_poses=parked, engine=engine)
            self._key = key
            self.builds += 1
        return self._world

    def close(self) -> None:
        if self._world is not None:
            self._world.close()
        self._world, self._key = None, None


def rehearse(world: SimWorld | WorldCache, objects: dict, palm: Pose, object_id: str, grasp: Pose,
             config: TaskConfig | None = None, *, scene: str = 'shelf', hand: str = 'softhand',
             engine: str = DEFAULT_ENGINE, max_sim_time: float = REHEARSAL_SIM_LIMIT,
             on_progress=None) -> Rehearsal:
    """Play one attempt of ``grasp`` (H in the world) on ``object_id`` in a copy of the world.

    world: a WorldCache (its world of ``scene`` with these objects on ``engine``, which must be the real
    world's: a rehearsal on another engine predicts nothing) or a SimWorld holding exactly the
    objects' ids, sorted; objects: object id -> world pose of every object the scene shows now; palm:
    H's world pose now (the hand is open there at the start). The attempt runs from parking to the
    check in the box, or to its first failure, at most max_sim_time. on_progress(sim seconds) is
    called after every control step; raising Cancelled from it stops the rehearsal."""
    wall0 = time.perf_counter()
    if object_id not in objects:
        raise ValueError(f'rehearse: {object_id!r} is not among the scene\'s objects {sorted(objects)}')
    ids = sorted(objects)
    if isinstance(world, WorldCache):
        world = world.world(scene, hand, ids, engine)
    world.restart([objects[k] for k in ids], palm)
    cfg = dataclasses.replace(config or TaskConfig(), max_attempts=1)
    geometry = TaskGeometry.from_scene(world.scene)
    task = ShelfTask(geometry, cfg, hand_points=world.model.extent_points())
    task.start()

    def plan(request, _poses):
        return ([grasp], ['rehearsal']) if request.object_id == object_id else ([], [])

    def attempt_over(t):
        return t.state == State.RECOVERING or (t.state == State.SELECT and t.records[object_id].attempts)

    try:
        sim_time = drive(world, task, plan, max_sim_time=max_sim_time, visible=[object_id],
                         until=attempt_over, on_step=on_progress)
        rec = task.records[object_id]
        final = dict(zip(ids, world.object_poses()))
    except SimulationExploded as e:
        return Rehearsal(object_id, False, f'the rehearsal exploded: {e}', (), 0.0,
                         time.perf_counter() - wall0)
    placed = rec.result == 'placed' or geometry.in_box(final[object_id].position)
    disturbed = tuple(k for k in ids if k != object_id and not geometry.in_pick(final[k].position)
                      and not geometry.in_box(final[k].position) and geometry.in_pick(objects[k].position))
    toppled = tuple(k for k in ids if k != object_id and k not in disturbed and geometry.rules.upright_matters
                    and geometry.in_pick(objects[k].position) and tilt(objects[k], final[k]) >= TOPPLE_ANGLE)
    if placed:
        reason = 'placed'
    elif rec.failures:
        reason = rec.failures[-1]
    elif sim_time > max_sim_time:
        reason = f'not done in {max_sim_time:.0f} s of sim time'
    else:
        reason = task.reason or rec.result
    return Rehearsal(object_id, bool(placed), reason, disturbed, float(sim_time), time.perf_counter() - wall0,
                     toppled)


def tilt(before: Pose, after: Pose) -> float:
    """rad the object's up (world z in its own frame) turned between two poses: tipping, not a turn
    about the vertical."""
    up_before, up_after = before.rotation()[2], after.rotation()[2]
    return math.acos(max(-1.0, min(1.0, float(up_before @ up_after))))


def nudged(objects: dict, object_id: str, shift: float = CONFIRM_SHIFT, turn: float = CONFIRM_TURN) -> dict:
    """The objects with object_id moved ``shift`` (m) along world x and y and turned ``turn`` (rad)
    about world z: the world a confirming rehearsal plays (the grasp stays where it was)."""
    out = dict(objects)
    p = objects[object_id]
    q = Pose((0.0, 0.0, 0.0), (0.0, 0.0, math.sin(0.5 * turn), math.cos(0.5 * turn)))
    out[object_id] = Pose(p.position + (shift, shift, 0.0), (q * p).quaternion)
    return out


@dataclass(frozen=True)
class Job:
    """One rehearsal of a ranked list: the grasp of this rank, in the world as seen or nudged."""

    rank: int
    confirming: bool = False


_MISSING = object()


class RankedChoice:
    """The rule that picks a grasp from rehearsals of the ranked grasps, fed results in any order.

    Played one at a time, best first, the rule is: the first grasp whose rehearsal is ok and (with
    ``confirm``) ok again with the object nudged (``nudged``: a few mm and a degree off, about the
    difference between a copy and the world it copies, which a marginal grasp does not survive) wins;
    else, as a last resort for the task to try only when no other object has a clean grasp, the first
    that was ok but not nudged (marginal: the real attempt may well drop the object in the shelf, in
    front of the others), else the first that placed its object but knocked a neighbour over. At most
    ``limit`` grasps. A rehearsal that failed to run (None) is skipped.

    ``wanted()`` lists the rehearsals that rule may still need, in the order it would play them, so
    parallel workers can play ahead; ``decision()`` is the rule's answer once every rehearsal it needs is
    in, the same whatever order they came in."""

    def __init__(self, n_grasps: int, limit: int = REHEARSALS, confirm: bool = True):
        self.n = min(int(n_grasps), max(0, int(limit)))
        self.confirm = bool(confirm)
        self.results: dict = {}   # Job -> Rehearsal, or None for one that failed to run

    def record(self, job: Job, result) -> None:
        self.results[job] = result

    def _walk(self):
        """(decided, (rank or None, last resort), jobs still possibly needed in play order)."""
        wanted, marginal, tipping = [], None, None
        for rank in range(self.n):
            main = self.results.get(Job(rank), _MISSING)
            if main is _MISSING:
                wanted.append(Job(rank))
                if self.confirm:
                    wanted.append(Job(rank, True))
                continue
            if main is None:
                continue
            if main.ok:
                if not self.confirm:
                    return not wanted, (rank, False), wanted
                again = self.results.get(Job(rank, True), _MISSING)
                if again is _MISSING:
                    wanted.append(Job(rank, True))
                    continue
                if again is not None and again.ok:
                    return not wanted, (rank, False), wanted
                if marginal is None:
                    marginal = rank
            elif tipping is None and main.placed and not main.disturbed:
                tipping = rank
        if marginal is not None:
            return not wanted, (marginal, True), wanted
        return not wanted, (tipping, tipping is not None), wanted

    def wanted(self) -> list:
        return self._walk()[2]

    def decision(self):
        """(rank to try or None, whether it is a last resort), or None while undecided."""
        decided, choice, _ = self._walk()
        return choice if decided else None

    def used(self) -> list:
        """(job, rehearsal) of the rehearsals the rule looks at, in play order (logs and summaries):
        the ones played ahead for nothing are left out."""
        out = []
        for rank in range(self.n):
            main = self.results.get(Job(rank), _MISSING)
            if main is _MISSING:
                break
            out.append((Job(rank), main))
            if main is None or not main.ok:
                continue
            if not self.confirm:
                break
            again = self.results.get(Job(rank, True), _MISSING)
            if again is _MISSING:
                break
            out.append((Job(rank, True), again))
            if again is not None and again.ok:
                break
        return out
