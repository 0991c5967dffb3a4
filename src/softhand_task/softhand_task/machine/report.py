"""The report of one run of the shelf task (the summary file the demo and the system tests read):
snapshots at every state change, the summary, the values the node's diagnostics show, and the file
written once. Plain Python, no rclpy."""

from __future__ import annotations

import json
import pathlib

from softhand_sim.poses import Pose


class RunReport:
    """What a run of ``task`` (a ShelfTask) reports. ``snapshot`` at every state change; ``summary``
    and ``diagnostics`` take the node's clocks (sim and wall seconds of the task) and the rehearsals'
    records and time budget (softhand_task.rehearsal.replies.PlannerReplies); ``write`` puts a summary
    into ``path`` ("" = nowhere) once."""

    def __init__(self, task, seed: int, path: str = ''):
        self.task = task
        self.seed = int(seed)
        self.path = str(path)
        self.snapshots = []   # at every state change: sim time, state, wrist pose, synergy, object poses
        self.written = False

    def snapshot(self, t: float, wrist: Pose | None, synergy: float, objects: dict) -> None:
        self.snapshots.append({'t': round(t, 3), 'state': self.task.state.value,
                               'object': self.task.current_object,
                               'wrist': wrist.as_list() if wrist is not None else None,
                               'synergy': round(synergy, 3),
                               'objects': {k: p.as_list() for k, p in sorted(objects.items())}})

    def diagnostics(self, sim_s: float, wall_s: float, time_budget: dict) -> dict:
        task = self.task
        attempts = sum(r.attempts for r in task.records.values())
        return {'state': task.state.value, 'score': task.score, 'placed': len(task.placed()),
                'objects': len(task.records), 'current_object': task.current_object,
                'attempts': attempts, 'sim_time': round(sim_s, 2), 'wall_time': round(wall_s, 2),
                **time_budget}

    def summary(self, sim_s: float, wall_s: float, rehearsals: list, choices: list,
                time_budget: dict) -> dict:
        task = self.task
        return {'state': task.state.value, 'reason': task.reason, 'score': task.score,
                'placed': len(task.placed()), 'placed_objects': task.placed(), 'objects': task.summary(),
                'seed': self.seed, 'sim_time': round(sim_s, 3), 'task_wall_s': round(wall_s, 3),
                'transitions': [list(x) for x in task.transitions], 'rehearsals': list(rehearsals),
                'choices': list(choices), 'time': time_budget, 'snapshots': self.snapshots}

    def write(self, summary: dict) -> str | None:
        """Write ``summary`` to the path (atomically), the first time only. Returns why it could not
        (None: written, or nothing to do)."""
        if self.written:
            return None
        self.written = True
        if not self.path:
            return None
        path = pathlib.Path(self.path)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(path.suffix + '.tmp')
            tmp.write_text(json.dumps(summary, indent=1))
            tmp.replace(path)
        except OSError as e:
            return f'could not write the summary to {path}: {e}'
        return None
