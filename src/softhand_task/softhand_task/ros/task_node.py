"""task_node: the pick-from-shelf task over ROS 2, a thin adapter around softhand_task.machine.shelf_task."""

from __future__ import annotations

import dataclasses
import json
import pathlib
import queue
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray, PoseStamped
from nav_msgs.srv import GetPlan
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Header, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from softhand_sim.poses import Pose, PoseError
from softhand_sim.ros.common import (
    SceneObjects,
    descriptor,
    pose_from_msg,
    pose_to_msg,
    qos_latched,
    run_node,
    stamp_msg,
    stamp_ns,
    step_command,
)
from softhand_sim.world.scenes import build_scene
from softhand_task.machine.shelf_task import (
    FINAL_STATES,
    Observation,
    PlanReply,
    ShelfTask,
    State,
    TaskConfig,
    TaskError,
    TaskGeometry,
)
from softhand_task.rehearsal.pool import (
    STALL_TIMEOUT,
    RankedRehearsals,
    RehearsalPool,
    available_cores,
    default_workers,
)
from softhand_task.rehearsal.rehearse import REHEARSALS

WORLD = 'world'


LOCKSTEP_RESEND = 0.25   # s of wall time after which a state shown again is answered again

LATCHED = qos_latched()
SCENE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)   # as sim_node publishes it


class TaskNode(Node):
    """The shelf task (competition task 2): picks every object of the shelf into the box.

    Observes the simulator (sim time, the wrist pose, the objects in its scene), asks the planner for
    ranked grasps, steers the wrist along the state machine's targets and commands the synergy.

    With ``rehearse`` > 0 the planner's best grasps are first played in private copies of the world
    (softhand_task.rehearsal.rehearse) on ``rehearsal_workers`` worker processes
    (softhand_task.rehearsal.pool)
    and only the one the serial rule picks (the best-ranked that placed the object, and again nudged)
    is offered to the state machine. Rehearsals nobody will use (the request timed out, the task ended)
    are cancelled.

    Timeouts detect dead peers only: ``planner_timeout`` runs from the planner's or a rehearsal
    worker's last sign of progress (planner_progress, the workers' reports), ``sim_timeout`` from the
    simulator's last state; the work itself is bounded in sim time and steps.

    With ``lockstep`` the node drives a lock-step sim_node: one update per state the simulator
    publishes (the wrist pose and the object poses of one stamp), answered by one step_command; while the
    planner and the rehearsals work the node does not answer, so the world waits for them. An update is
    then a function of the simulator's state alone, as in softhand_task.rehearsal.rehearse.drive: the same
    seed gives the same run. Without it the machine ticks tick_rate times a second of wall time against a
    free-running simulator.

    Parameters: seed (the scene seed, recorded in the summary), scene,
    autostart, max_attempts, hand, tick_rate, lockstep, planner_service, planner_timeout,
    planner_retries, sim_timeout, rehearse, rehearse_confirm, rehearsal_workers, summary_path,
    exit_on_finish.
    Publishers: state (std_msgs/String, latched), /diagnostics (diagnostic_msgs/DiagnosticArray),
    wrist_pose_command (geometry_msgs/PoseStamped), synergy_command (std_msgs/Float64),
    step_command (sensor_msgs/JointState, lock-step only).
    Subscriptions: wrist_pose (geometry_msgs/PoseStamped), object_poses (geometry_msgs/PoseArray),
    scene (visualization_msgs/MarkerArray: the objects' ids), planner_progress (std_msgs/Header: the
    planner at work on a request).
    Services: start (std_srvs/Trigger). Client: filter_grasps (nav_msgs/GetPlan; the planner's database
    grasps of the object, filtered against the scene's fixtures, world frame, ranked).
    """

    def __init__(self):
        super().__init__('task_node')
        self.declare_parameter('seed', 0, descriptor(
            'the scene seed, recorded in the summary (the simulator places the objects)',
            read_only=True, lo=0, hi=2 ** 31 - 1, integer=True))
        self.declare_parameter('autostart', False, descriptor(
            'start as soon as the simulator reports a scene and a wrist pose', read_only=True))
        self.declare_parameter('max_attempts', 3, descriptor(
            'grasps tried per object before giving it up', read_only=True, lo=1, hi=20, integer=True))
        self.declare_parameter('hand', 'softhand', descriptor(
            'hand model (softhand_sim.hand) whose grasp frame H the planner\'s grasps are of',
            read_only=True))
        self.declare_parameter('tick_rate', 50.0, descriptor(
            'state machine updates per second of wall time', read_only=True, lo=5.0, hi=200.0))
        self.declare_parameter('lockstep', False, descriptor(
            'drive a lock-step simulator (sim_node lockstep): one update per state it publishes, answered '
            'by one step_command; the world waits while the planner and the rehearsals work, so the same '
            'seed gives the same run (tick_rate then only paces the timeout checks)', read_only=True))
        self.declare_parameter('planner_service', 'filter_grasps', descriptor(
            'name of the planner\'s nav_msgs/GetPlan service (filter_grasps: database grasps free in the '
            'scene; plan_grasps: raw MVBB candidates)', read_only=True))
        self.declare_parameter('planner_timeout', 20.0, descriptor(
            'wall seconds without a sign of progress (a reply, a planner_progress message, a rehearsal '
            'worker\'s report) after which a planner request counts as lost', read_only=True, lo=0.5,
            hi=600.0))
        self.declare_parameter('planner_retries', 3, descriptor(
            'further planner tries after a timeout or an error before the task fails', read_only=True,
            lo=0, hi=100, integer=True))
        self.declare_parameter('sim_timeout', 15.0, descriptor(
            'wall seconds without sim time advancing (or without a first scene) before the task fails',
            read_only=True, lo=1.0, hi=600.0))
        self.declare_parameter('scene', 'shelf', descriptor(
            'the simulator\'s scene (its fixtures and object set), which a rehearsal copies', read_only=True))
        self.declare_parameter('rehearse', REHEARSALS, descriptor(
            'planner grasps played in a copy of the world before an attempt, best first, until one '
            'places the object (0 = off: the planner\'s ranking as it is)', read_only=True, lo=0, hi=20,
            integer=True))
        self.declare_parameter('rehearse_confirm', True, descriptor(
            'play a grasp that placed its object once more with the object nudged 3 mm and 1.5 deg '
            '(softhand_task.rehearsal.rehearse.nudged) and prefer the grasps that survive it',
            read_only=True))
        self.declare_parameter('rehearsal_workers', 0, descriptor(
            'worker processes that play rehearsals side by side (0 = the cores less one, at least one; '
            '-1 = every core, for a lock-step graph that waits while they run)',
            read_only=True, lo=-1, hi=64, integer=True))
        self.declare_parameter('summary_path', '', descriptor(
            'write the JSON summary of the run here when the task ends ("" = do not)', read_only=True))
        self.declare_parameter('exit_on_finish', True, descriptor(
            'exit when the task ends (status 0 done, 1 failed), which ends the launch profile',
            read_only=True))
        gp = self.get_parameter
        self.seed = int(gp('seed').value)
        self.autostart = bool(gp('autostart').value)
        self.summary_path = str(gp('summary_path').value)
        self.exit_on_finish = bool(gp('exit_on_finish').value)
        self.scene_name = str(gp('scene').value)
        self.rehearse = int(gp('rehearse').value)
        self.rehearse_confirm = bool(gp('rehearse_confirm').value)
        self.hand = str(gp('hand').value)
        self.lockstep = bool(gp('lockstep').value)
        self.workers = _worker_count(int(gp('rehearsal_workers').value))
        cfg = TaskConfig(max_attempts=int(gp('max_attempts').value),
                         planner_timeout=float(gp('planner_timeout').value),
                         planner_retries=int(gp('planner_retries').value),
                         sim_timeout=float(gp('sim_timeout').value))
        model = self._hand_model(str(gp('hand').value))
        self.T_base_grasp = Pose.from_matrix(model.T_base_grasp)
        # the shelf's fixed geometry (no objects): the same for every seed
        self.task = ShelfTask(TaskGeometry.from_scene(build_scene('shelf', objects=[])), cfg,
                              hand_points=model.extent_points())

        self.state_pub = self.create_publisher(String, 'state', LATCHED)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.wrist_pub = self.create_publisher(PoseStamped, 'wrist_pose_command', 10)
        self.synergy_pub = self.create_publisher(Float64, 'synergy_command', 10)
        self.step_pub = self.create_publisher(JointState, 'step_command', 10)
        self.create_subscription(PoseStamped, 'wrist_pose', self._on_wrist, 10)
        self.create_subscription(MarkerArray, 'scene', self._on_scene, SCENE_QOS)
        self.create_subscription(PoseArray, 'object_poses', self._on_object_poses, SCENE_QOS)
        self.create_subscription(Header, 'planner_progress', self._on_planner_progress, 10)
        self.create_service(Trigger, 'start', self._on_start)
        self.planner = self.create_client(GetPlan, str(gp('planner_service').value))

        self.palm: Pose | None = None
        self.objects: dict = {}
        self._scene = SceneObjects()
        self.wall0 = time.monotonic()
        self.sim0: float | None = None
        self.exit_status: int | None = None
        self._last_state = None
        self._logged = 0      # transitions logged
        self._finished_at = None
        self._sigma = 0.0
        self.snapshots = []   # at every state change: sim time, state, wrist pose, synergy, object poses
        self._summary_written = False
        self.rehearsals = []  # every rehearsal the choice looked at: object, rank, outcome, sim and wall s
        self.choices = []     # per planner reply: object, the rank chosen (1 = the planner's best) or None
        self._replies = queue.Queue()   # PlanReply, rehearsed
        self.pool = RehearsalPool(self.workers, stall_timeout=max(STALL_TIMEOUT, cfg.planner_timeout)) \
            if self.rehearse else None
        self._rehearsing = None         # (request, labels, grasps, RankedRehearsals, wall start) in work
        self._asked: dict = {}          # request id -> (object, wall time asked): the planner's part
        # where the time goes: wall and sim seconds planning, rehearsing and in the real attempts
        self.times = {'planning_wall_s': 0.0, 'rehearsing_wall_s': 0.0, 'rehearsal_sim_s': 0.0,
                      'rehearsals_run': 0}
        # lock-step: stamps (ns) of the newest wrist pose and scene, the state answered last, the
        # request the world waits for, the observation of the last update
        self._wrist_ns: int | None = None
        self._poses_ns: int | None = None
        self._answered_ns = -1
        self._last_answer = None      # the step_command sent for _answered_ns, and when
        self._answered_wall = 0.0
        self._last_obs: Observation | None = None
        self._publish_state()
        self.create_timer(1.0 / float(gp('tick_rate').value),
                          self._lockstep_idle if self.lockstep else self._tick, clock=self._wall_clock())
        self.create_timer(1.0, self._publish_diagnostics, clock=self._wall_clock())

    def _wall_clock(self):
        from rclpy.clock import Clock, ClockType
        return Clock(clock_type=ClockType.STEADY_TIME)

    @staticmethod
    def _hand_model(hand: str):
        from softhand_sim.hand import hand_urdf_path
        from softhand_sim.hand.model import load_hand_model
        return load_hand_model(hand_urdf_path(hand))

    # ---- inputs -----------------------------------------------------------------------------------
    def _on_wrist(self, msg: PoseStamped):
        try:
            self.palm = pose_from_msg(msg.pose) * self.T_base_grasp   # H = base * T_base_grasp
        except PoseError as e:
            self.get_logger().warning(f'ignoring a bad wrist_pose: {e}', throttle_duration_sec=5.0)
            return
        self._wrist_ns = stamp_ns(msg.header.stamp)
        if self.lockstep:
            self._lockstep_tick()

    def _on_scene(self, msg: MarkerArray):
        self._scene.on_scene(msg)      # the objects' ids; their poses come on object_poses

    def _on_object_poses(self, msg: PoseArray):
        got = self._scene.on_poses(msg)
        if got is not None and got[1]:
            self._poses_ns, self.objects = got
            if self.lockstep:
                self._lockstep_tick()

    def _on_start(self, request, response):
        response.success, response.message = self.task.start()
        if response.success:
            self.wall0 = time.monotonic()
            if self.lockstep:
                self._lockstep_tick()
        return response

    def _on_planner_progress(self, msg: Header):
        """The planner reports work on a request (goal stamp and object): a sign of life."""
        rid = self.task.awaiting_plan
        if rid is not None and self._asked.get(rid, (None,))[0] == msg.frame_id:
            self.task.plan_progress(rid, time.monotonic())

    def _sim_time(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # ---- the tick ---------------------------------------------------------------------------------
    def _deliver_replies(self):
        while not self._replies.empty():
            self.task.on_plan(self._replies.get())

    def _world_waits(self) -> bool:
        """Lock-step: the world waits while the machine waits for the planner (a request out, its
        rehearsals, or a retry due after an error): no sim time passes on the wall clock's account."""
        return self.task.waits_for_planner and self._replies.empty()

    def _maybe_autostart(self):
        if self.autostart and self.task.state == State.WAIT and not self.task.started:
            if (not self.planner.service_is_ready()
                    and time.monotonic() - self.wall0 < self.task.cfg.planner_timeout):
                return   # the planner is still starting: a first request would fail and wait a retry
            self.task.start()
            self.wall0 = time.monotonic()

    def _advance(self, obs: Observation):
        """One update of the state machine: its command (None on a task error), the planner asked, the
        state published when it changed."""
        try:
            cmd = self.task.update(obs)
        except TaskError as e:
            self.get_logger().error(f'task error: {e}')
            return None
        if self.task.state != State.WAIT and self.sim0 is None:
            self.sim0 = obs.t
        if cmd.request is not None:
            self._ask_planner(cmd.request, obs)
        if cmd.synergy is not None:
            self._sigma = float(cmd.synergy)
        for t, a, b, why in self.task.transitions[self._logged:]:   # a line per step of the machine
            self.get_logger().info(f'{t:7.2f} s  {a} -> {b}: {why}')
        self._logged = len(self.task.transitions)
        if self.task.state != self._last_state:
            self._snapshot(obs.t)
            self._publish_state()
            self._publish_diagnostics()
        if self.task.state in FINAL_STATES and self._finished_at is None:
            self._on_finished()
        return cmd

    def _tick(self):
        """Free-running: an update on the wall clock, its command on the command topics."""
        if self.exit_status is not None:
            return
        self._step_rehearsal()
        self._deliver_replies()
        self._maybe_autostart()
        cmd = self._advance(Observation(self._sim_time(), time.monotonic(), self.palm, dict(self.objects)))
        if cmd is None:
            return
        stamp = self.get_clock().now().to_msg()
        if cmd.palm_target is not None:
            out = PoseStamped()
            out.header.stamp, out.header.frame_id = stamp, WORLD
            pose_to_msg(cmd.palm_target * self.T_base_grasp.inverse(), out.pose)
            self.wrist_pub.publish(out)
        if cmd.synergy is not None:
            self.synergy_pub.publish(Float64(data=float(cmd.synergy)))

    def _lockstep_tick(self):
        """Lock-step: answer the newest complete state (wrist and object poses of one stamp) once, unless
        the world waits for the planner or for the start."""
        t = self._wrist_ns
        if (t is not None and t == self._answered_ns and self._last_answer is not None
                and time.monotonic() - self._answered_wall > LOCKSTEP_RESEND):
            # the simulator shows the answered state again: it never got the answer (it drops a
            # duplicate of one it got as stale)
            self.step_pub.publish(self._last_answer)
            self._answered_wall = time.monotonic()
            return
        if (self.exit_status is not None or self._world_waits() or t is None or t != self._poses_ns
                or t <= self._answered_ns or self.palm is None):
            return
        self._deliver_replies()
        self._maybe_autostart()
        if not self.task.started:
            return
        self._answered_ns = t
        obs = Observation(t * 1e-9, time.monotonic(), self.palm, dict(self.objects))
        self._last_obs = obs
        cmd = self._advance(obs)   # None on a task error: the answer holds the last commands
        wrist = None
        if cmd is not None and cmd.palm_target is not None:
            wrist = cmd.palm_target * self.T_base_grasp.inverse()
        self._last_answer = step_command(t, cmd.synergy if cmd is not None else None, wrist)
        self._answered_wall = time.monotonic()
        self.step_pub.publish(self._last_answer)

    def _lockstep_idle(self):
        """Lock-step, on the wall clock: move the rehearsals along; while the world waits for the
        planner let the machine check its planner timeout and retries on the last observation; else
        answer the newest state."""
        if self.exit_status is not None:
            return
        self._step_rehearsal()
        now = time.monotonic()
        if self._world_waits() and self._last_obs is not None:
            self._advance(dataclasses.replace(self._last_obs, wall=now))
        if not self._world_waits():
            self._lockstep_tick()
            # no new state since the last answer: the simulator is gone (the world does not wait on us)
            timeout = self.task.cfg.sim_timeout
            if (self._last_obs is not None and not self._world_waits() and not self.task.finished
                    and now - self._answered_wall > timeout):
                self.task.abort(self._last_obs, f'no state from the simulator for {timeout:.0f} s: stopping')
                self._advance(dataclasses.replace(self._last_obs, wall=now))

    def _ask_planner(self, req, obs: Observation):
        if not self.planner.service_is_ready():
            self._replies.put(PlanReply(req.request_id,
                                        error=f'service {self.planner.srv_name} not available'))
            return
        msg = GetPlan.Request()
        msg.goal.header.frame_id = req.object_id
        # the scene this request is about (a lock-step planner filters against that one)
        stamp_msg(round(obs.t * 1e9), msg.goal.header.stamp)
        pose_to_msg(req.object_pose, msg.goal.pose)
        msg.start.header.frame_id = WORLD
        if req.palm is not None:
            pose_to_msg(req.palm, msg.start.pose)
        else:
            msg.start.pose.orientation.w = 1.0
        future = self.planner.call_async(msg)
        rid = req.request_id
        objects = dict(obs.objects)   # every object where the request saw it: what a rehearsal copies
        self._asked[rid] = (req.object_id, time.monotonic())

        def done(f):
            self.times['planning_wall_s'] += time.monotonic() - self._asked[rid][1]
            try:
                res = f.result()
            except Exception as e:  # a failed call is an answer too: the machine retries or fails
                self._replies.put(PlanReply(rid, error=f'planner call failed: {e}'))
                return
            grasps, labels = [], []
            for ps in res.plan.poses:
                try:
                    grasps.append(pose_from_msg(ps.pose))
                except PoseError:
                    continue
                fid = ps.header.frame_id
                labels.append(fid if fid and fid != WORLD else '')
            if self.pool is not None and grasps and self.task.awaiting_plan == rid:
                self._start_rehearsal(req, objects, grasps, labels)
            else:
                if not grasps:
                    self.choices.append({'object': req.object_id, 'rank': None})
                self._replies.put(PlanReply(rid, tuple(grasps), tuple(labels)))

        future.add_done_callback(done)

    # ---- rehearsals ---------------------------------------------------------------------------------
    def _start_rehearsal(self, req, objects, grasps, labels):
        """Play the reply's best grasps on the pool (softhand_task.rehearsal.pool.RankedRehearsals)."""
        self._cancel_rehearsal()

        def report(rank, r, confirming):
            label = (labels[rank] or f'#{rank + 1}') + (' nudged' if confirming else '')
            if isinstance(r, Exception):
                self.get_logger().error(f'rehearsal of {req.object_id} {label} failed: {r}')
                return
            self.get_logger().info(f'rehearsal {req.object_id} {label}: {r.outcome} '
                                   f'({r.sim_time:.1f} s sim in {r.wall_time:.1f} s)')

        work = RankedRehearsals(self.pool, self.scene_name, objects, req.palm, req.object_id, grasps,
                                self.task.cfg, limit=self.rehearse, hand=self.hand,
                                confirm=self.rehearse_confirm, report=report)
        self._rehearsing = (req, labels, grasps, work, time.monotonic())

    def _step_rehearsal(self):
        """Move the rehearsals along; their progress keeps the request alive; hand the choice over."""
        if self._rehearsing is None:
            return
        req, labels, grasps, work, wall0 = self._rehearsing
        if self.task.awaiting_plan != req.request_id or self.task.finished:
            self._cancel_rehearsal()        # timed out, superseded or ended: nobody needs it
            return
        done = work.step()
        for _, text in self.pool.events:
            self.get_logger().warning(text)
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
                                    'grasp': (labels[job.rank] or f'#{job.rank + 1}')
                                    + (' nudged' if job.confirming else ''),
                                    'nudged': job.confirming, 'outcome': r.outcome,
                                    'sim_s': round(r.sim_time, 2), 'wall_s': round(r.wall_time, 2)})
        k, last_resort = work.choice()
        self.choices.append({'object': req.object_id, 'rank': None if k is None else k + 1,
                             'last_resort': last_resort})
        chosen, chosen_labels = ([grasps[k]], [f'{labels[k] or f"#{k + 1}"} rehearsed']) if k is not None \
            else ([], [])
        self._replies.put(PlanReply(req.request_id, tuple(chosen), tuple(chosen_labels),
                                    last_resort=last_resort))

    def _account(self, work, wall0):
        self.times['rehearsing_wall_s'] += time.monotonic() - wall0
        self.times['rehearsal_sim_s'] += work.sim_time
        self.times['rehearsals_run'] += work.played

    def _cancel_rehearsal(self):
        if self._rehearsing is not None:
            *_, work, wall0 = self._rehearsing
            work.cancel()
            self._account(work, wall0)
            self._rehearsing = None

    def close(self):
        """Stop the rehearsal workers (at shutdown)."""
        self._cancel_rehearsal()
        if self.pool is not None:
            self.pool.close()
            self.pool = None

    # ---- outputs ----------------------------------------------------------------------------------
    def _snapshot(self, t: float):
        wrist = self.palm * self.T_base_grasp.inverse() if self.palm is not None else None
        self.snapshots.append({'t': round(t, 3), 'state': self.task.state.value,
                               'object': self.task.current_object,
                               'wrist': wrist.as_list() if wrist is not None else None,
                               'synergy': round(self._sigma, 3),
                               'objects': {k: p.as_list() for k, p in sorted(self.objects.items())}})

    def _publish_state(self):
        s = self.task.state
        self._last_state = s
        text = s.value if not self.task.reason else f'{s.value}: {self.task.reason}'
        self.state_pub.publish(String(data=text))
        if s in FINAL_STATES:
            self.get_logger().info(f'task {text}')

    def _publish_diagnostics(self):
        task = self.task
        st = DiagnosticStatus(name='task_node: shelf task', hardware_id='softhand')
        st.level = (DiagnosticStatus.ERROR if task.state == State.FAILED else DiagnosticStatus.OK)
        st.message = task.state.value + (f': {task.reason}' if task.reason else '')
        attempts = sum(r.attempts for r in task.records.values())
        values = {'state': task.state.value, 'score': task.score, 'placed': len(task.placed()),
                  'objects': len(task.records), 'current_object': task.current_object,
                  'attempts': attempts, 'sim_time': round(self._elapsed_sim(), 2),
                  'wall_time': round(time.monotonic() - self.wall0, 2), **self.time_budget()}
        st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)

    def time_budget(self) -> dict:
        """Wall and sim seconds spent planning (the planner's replies), rehearsing (the pool) and in the
        real attempts (the rest of the task's time), and the rehearsal workers."""
        t = self.times
        wall = time.monotonic() - self.wall0 if self.task.started else 0.0
        return {'planning_wall_s': round(t['planning_wall_s'], 2),
                'rehearsing_wall_s': round(t['rehearsing_wall_s'], 2),
                'rehearsal_sim_s': round(t['rehearsal_sim_s'], 2), 'rehearsals_run': t['rehearsals_run'],
                'attempts_wall_s': round(max(0.0, wall - t['planning_wall_s'] - t['rehearsing_wall_s']), 2),
                'attempts_sim_s': round(self._elapsed_sim(), 2),
                'rehearsal_workers': self.workers if self.pool is not None else 0}

    def _elapsed_sim(self) -> float:
        return 0.0 if self.sim0 is None else max(0.0, self._sim_time() - self.sim0)

    def summary(self) -> dict:
        task = self.task
        return {'state': task.state.value, 'reason': task.reason, 'score': task.score,
                'placed': len(task.placed()), 'placed_objects': task.placed(), 'objects': task.summary(),
                'seed': self.seed, 'sim_time': round(self._elapsed_sim(), 3),
                'task_wall_s': round(time.monotonic() - self.wall0, 3),
                'transitions': [list(x) for x in task.transitions], 'rehearsals': list(self.rehearsals),
                'choices': list(self.choices), 'time': self.time_budget(), 'snapshots': self.snapshots}

    def _on_finished(self):
        self._finished_at = time.monotonic()
        self._cancel_rehearsal()
        s = self.summary()
        self.get_logger().info(f'score {s["score"]}: {s["placed"]} of {len(s["objects"])} objects in the box')
        self.write_summary(s)
        if self.exit_on_finish:
            self.exit_status = 0 if self.task.state == State.DONE else 1

    def write_summary(self, s: dict | None = None):
        """Write the summary file once (at the end of the task, or on shutdown while it ran)."""
        if self._summary_written:
            return
        self._summary_written = True
        s = s or self.summary()
        if self.summary_path:
            path = pathlib.Path(self.summary_path)
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_suffix(path.suffix + '.tmp')
                tmp.write_text(json.dumps(s, indent=1))
                tmp.replace(path)
            except OSError as e:
                self.get_logger().error(f'could not write the summary to {path}: {e}')


def _worker_count(value: int) -> int:
    """rehearsal_workers: 0 = the cores less one (at least one), -1 = every core, else as given."""
    return default_workers() if value == 0 else available_cores() if value < 0 else value


def _executor():
    """rclpy's EventsExecutor where it exists (Jazzy ships it as experimental): in lock-step every
    control step brings two messages, and the SingleThreadedExecutor's rebuilt wait set per message
    cost more than the step's physics (seed 0 of the shelf: 90 s of wall time against 74 s)."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:
        return SingleThreadedExecutor()
    return EventsExecutor()


def _close(node: TaskNode) -> None:
    if node.task.state != State.WAIT:
        node.write_summary()   # interrupted (Ctrl-C, the profile stopping): what happened so far
    node.close()


def main(args=None):
    return run_node(TaskNode, args, close=_close, executor_factory=_executor)


if __name__ == '__main__':
    sys.exit(main())
