"""The whole pick task (the shelf's or the balls') in one process, lock-step, without ROS (no rclpy):
sweeps and the shelf benchmark.

The same parts as `./softhand demo`: SimWorld for the real world, the demo grasp database filtered as
planner_node's filter_grasps does it with the launch profile's settings, ShelfTask, and the rehearsals on
a RehearsalPool, stepped together, so a run is a function of its seed (the world waits for the
planner and the rehearsals as the lock-step simulator does). The demo over ROS is the reference; this
is for trying settings and for `./softhand bench shelf`.
"""

from __future__ import annotations

import math
import time

import numpy as np

from softhand_planner.database.grasp_db import GraspDB
from softhand_planner.scene.approach import ApproachRule
from softhand_planner.scene.scene_filter import OBJECT_CLEARANCE, rank_for_scene
from softhand_sim.emulator.sim_world import SimWorld
from softhand_sim.poses import rotation_angle
from softhand_sim.world.scenes import build_scene
from softhand_task.launch.launcher import profile_parameters
from softhand_task.machine.shelf_task import ShelfTask, TaskConfig, TaskGeometry
from softhand_task.rehearsal.pool import RankedRehearsals, RehearsalPool
from softhand_task.rehearsal.rehearse import REHEARSALS, drive

ROTATION_WEIGHT = 0.1      # planner_node's default
MAX_SIM = 400.0            # s of sim time one run may take


def run_seed(seed: int, db_path, pool: RehearsalPool, *, rehearse: int = REHEARSALS, confirm: bool = True,
             object_clearance: float = OBJECT_CLEARANCE, max_sim: float = MAX_SIM, engine: str = 'pybullet',
             log=None, scene: str = 'shelf', objects=None) -> dict:
    """One run of ``seed`` of ``scene`` ('shelf' or 'balls') on ``engine`` (the real world's and the
    rehearsals'); objects: the scene's object ids (None: its default set). log(text), if given, gets a
    line per rehearsal and per object left. Returns the score, what was placed, each
    object's record, the rehearsals the choices looked at, the chosen ranks (1 = the planner's best),
    and the sim and wall seconds spent."""
    # long because plan() is the planner and the rehearsals of task_node in one closure over this
    # run's world, database rows and tallies
    wall0 = time.perf_counter()
    world = SimWorld('softhand', scene, objects=objects, seed=seed, engine=engine)
    ids = [o.id for o in world.scene.objects]
    with GraspDB(db_path, readonly=True, engine=engine) as db:
        stored = {o.id: db.grasps(o.library_id, 'softhand', mesh_hash=o.mesh_hash,
                                  hand_hash=world.model.params_hash) for o in world.scene.objects}
    empty = build_scene(scene, objects=[])
    # planner_node's settings in the scene's launch profile (config/<scene>.yaml)
    planner = profile_parameters(f'{scene}.yaml', 'planner_node')
    avoid = bool(planner.get('avoid_objects', True))
    clearance = float(planner.get('clearance', 0.0))
    fixtures = empty.fixture_boxes()
    approach = ApproachRule.for_scene(empty)
    cfg = TaskConfig()
    task = ShelfTask(TaskGeometry.from_scene(empty), cfg, hand_points=world.model.extent_points())
    task.start()
    rehearsals, choices = [], []
    # sim seconds of the rehearsals the rule looked at (a function of the seed) and of all played,
    # the ones played ahead on a second worker and cancelled part way included (those depend on timing)
    spent = {'rehearsal_sim_s': 0.0, 'rehearsal_sim_played_s': 0.0, 'rehearsing_wall_s': 0.0,
             'rehearsals_run': 0}

    specs = {o.id: o for o in world.scene.objects}

    def plan(request, poses):
        others = {k: p for k, p in poses.items() if k != request.object_id} if avoid else {}
        kept, _ = rank_for_scene(
            world.model, fixtures, specs[request.object_id], stored[request.object_id], request.object_pose,
            request.palm, neighbours=others, object_clearance=object_clearance, clearance=clearance,
            rotation_weight=ROTATION_WEIGHT, approach=approach, lift=empty.lift)
        grasps = [g.pose for g in kept]
        if not rehearse or not grasps:
            choices.append({'object': request.object_id, 'rank': 1 if grasps else None})
            return grasps, []
        t0 = time.perf_counter()
        work = RankedRehearsals(pool, scene, poses, request.palm, request.object_id, grasps, cfg,
                                limit=rehearse, confirm=confirm, engine=engine)
        k, last = work.run()
        spent['rehearsing_wall_s'] += time.perf_counter() - t0
        spent['rehearsal_sim_played_s'] += work.sim_time
        spent['rehearsals_run'] += work.played
        trial = {g.candidate_index: g for g in stored[request.object_id]}
        for job, r in work.used():
            outcome = r.outcome if r is not None else 'failed to run'
            g = trial[kept[job.rank].candidate_index]   # what the grasp's trial measured
            spent['rehearsal_sim_s'] += r.sim_time if r is not None else 0.0
            rehearsals.append({'object': request.object_id, 'rank': job.rank + 1, 'nudged': job.confirming,
                               'outcome': outcome, 'ok': bool(r is not None and r.ok),
                               'sim_s': round(r.sim_time, 2) if r else 0.0,
                               'candidate': g.candidate_index, 'quality': g.quality,
                               'lift_margin': g.lift_margin, 'slip': g.slip, 'shake': g.shake_survived})
            if log is not None:
                log(f'rehearsal {request.object_id} #{job.rank + 1}{" nudged" if job.confirming else ""} of '
                    f'{len(grasps)}: {outcome}')
        choices.append({'object': request.object_id, 'rank': None if k is None else k + 1,
                        'last_resort': last})
        return ([grasps[k]], [f'#{k + 1} rehearsed'], last) if k is not None else ([], [])

    start = dict(zip(ids, world.object_poses()))
    sim = drive(world, task, plan, max_sim_time=max_sim)
    final = dict(zip(ids, world.object_poses()))
    world.close()
    if log is not None:   # where the objects left behind are, and how far they were moved or tipped
        for k in ids:
            if k not in task.placed():
                p = final[k].position
                turn = math.degrees(rotation_angle(start[k].quaternion, final[k].quaternion))
                moved = float(np.linalg.norm(p - start[k].position))
                log(f'left: {k} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}), moved {moved * 100:.1f} cm, '
                    f'turned {turn:.0f} deg')
    return {'seed': seed, 'score': task.score, 'placed': len(task.placed()), 'objects': task.summary(),
            'state': task.state.value, 'reason': task.reason,
            'transitions': [list(t) for t in task.transitions],
            'final_poses': {k: p.as_list() for k, p in sorted(final.items())},
            'rehearsals': rehearsals, 'choices': choices, 'sim_s': round(sim, 2),
            'rehearsal_sim_s': round(spent['rehearsal_sim_s'], 2),
            'rehearsal_sim_played_s': round(spent['rehearsal_sim_played_s'], 2),
            'rehearsing_wall_s': round(spent['rehearsing_wall_s'], 1),
            'rehearsals_run': spent['rehearsals_run'],
            'wall_s': round(time.perf_counter() - wall0, 1)}
