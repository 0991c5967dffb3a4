"""Rehearsals played ahead, while the hand makes a real attempt (no rclpy).

In lock-step the world waits while the next object's grasps are rehearsed, and during a real attempt
the rehearsal workers sit idle. But the attempt's own rehearsal already played it: its end state (every
object and the hand, ``Rehearsal.final`` and ``palm``) is what the next SELECT will most likely see.
So as soon as an attempt starts, the next object's best grasps are rehearsed in that predicted world
on the idle workers. A real request later adopts such a rehearsal only when its own world is the same
to within MATCH_DISTANCE and MATCH_ANGLE for every object on the shelf (objects in the box may lie
anywhere in it), the hand's start within PALM_DISTANCE and PALM_ANGLE, and the grasp the same grasp
of the object; anything else is cancelled and played afresh. Whether a rehearsal is adopted is thus a
function of the simulated states alone, never of the wall clock, so the same seed gives the same run
on any machine; only the wall time it saves depends on the machine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from softhand_sim.poses import Pose, rotation_angle
from softhand_task.rehearsal.rehearse import RankedChoice, nudged

# a world this close to the one a rehearsal played is the same world to it: a third of the confirming
# nudge (3 mm, 1.5 deg), and a rehearsal's own end state differs from the real world's by 0.01-0.4 mm
# for the objects its attempt touched (the shelf's seeds 0, 2, 3)
MATCH_DISTANCE = 0.001          # m
MATCH_ANGLE = math.radians(1.0)
PALM_DISTANCE = 0.002           # m: the hand's start only sets where parking begins
PALM_ANGLE = math.radians(1.0)
GRASP_DISTANCE = 1e-4           # m, and
GRASP_ANGLE = math.radians(0.1)  # rad, in the object's frame: one database grasp


def close(a: Pose, b: Pose, distance: float, angle: float) -> bool:
    return (float(np.linalg.norm(a.position - b.position)) <= distance
            and rotation_angle(a.quaternion, b.quaternion) <= angle)


def same_world(a: dict, b: dict, geometry) -> bool:
    """Two scenes (object id -> Pose) a rehearsal cannot tell apart: the same objects, each on the shelf
    within MATCH_DISTANCE and MATCH_ANGLE, or in the box in both."""
    if a.keys() != b.keys():
        return False
    for k, p in a.items():
        q = b[k]
        if geometry.in_box(p.position) and geometry.in_box(q.position):
            continue
        if not close(p, q, MATCH_DISTANCE, MATCH_ANGLE):
            return False
    return True


@dataclass(frozen=True)
class _Ahead:
    """One rehearsal played ahead: its inputs and its pool job."""

    object_id: str
    objects: dict        # the predicted world, not nudged
    palm: Pose
    local: Pose          # the grasp in the object's frame
    confirming: bool
    job: int


class RehearsalsAhead:
    """``play`` the best grasps of the object expected next in a predicted world, ``adopt`` one for a
    real request whose inputs match, ``drop`` the rest. ``played`` and ``adopted`` count them; the sim
    seconds of dropped ones are in ``dropped_sim``."""

    def __init__(self, pool, geometry):
        self.pool = pool
        self.geometry = geometry
        self._ahead: list[_Ahead] = []
        self.played = 0
        self.adopted = 0
        self.dropped_sim = 0.0

    @staticmethod
    def expected(task, work, placing: str):
        """(object id, objects, H) of the request the next round is expected to make first, in the world
        the rehearsal ``work`` (a RankedRehearsals that chose ``placing``'s grasp) predicts; None when
        it predicts nothing or no object is left in line."""
        predicted = work.prediction()
        if predicted is None:
            return None
        objects, palm = predicted
        line = task.in_line(objects, placing=placing)
        return (line[0], objects, palm) if line else None

    def play(self, objects: dict, palm: Pose, object_id: str, grasps, *, confirm: bool = True,
             limit: int, **rehearse_kwargs) -> None:
        """Rehearse ``object_id``'s grasps (H in the world, best first) in ``objects`` with the hand at
        ``palm``, as many as the pool has workers, in the order the ranked rule plays them."""
        self.drop()
        if object_id not in objects or not grasps:
            return
        inv = objects[object_id].inverse()
        worlds = {False: dict(objects), True: nudged(objects, object_id) if confirm else None}
        for job in RankedChoice(len(grasps), limit, confirm).wanted()[:self.pool.size]:
            g = grasps[job.rank]
            pid = self.pool.submit(objects=worlds[job.confirming], palm=palm, object_id=object_id, grasp=g,
                                   **rehearse_kwargs)
            self._ahead.append(_Ahead(object_id, dict(objects), palm, inv * g, job.confirming, pid))
            self.played += 1

    def adopt(self, object_id: str, objects: dict, palm: Pose, grasp: Pose, confirming: bool) -> int | None:
        """The pool job of a rehearsal played ahead with these inputs (not nudged: ``confirming`` says
        whether the job plays them nudged), or None."""
        local = objects[object_id].inverse() * grasp
        for a in self._ahead:
            if (a.object_id == object_id and a.confirming == confirming
                    and self.pool.status(a.job).state not in ('cancelled', 'failed')
                    and close(a.local, local, GRASP_DISTANCE, GRASP_ANGLE)
                    and close(a.palm, palm, PALM_DISTANCE, PALM_ANGLE)
                    and same_world(a.objects, objects, self.geometry)):
                self._ahead.remove(a)
                self.adopted += 1
                return a.job
        return None

    def drop(self) -> None:
        """Cancel every rehearsal played ahead that nobody adopted."""
        for a in self._ahead:
            self.dropped_sim += self.pool.status(a.job).sim_time
            self.pool.cancel(a.job)
        self._ahead = []

    @property
    def pending(self) -> int:
        return len(self._ahead)
