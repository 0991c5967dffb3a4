"""task_node: the pick-from-shelf task over ROS 2, a thin adapter around softhand_task.machine.shelf_task."""

from __future__ import annotations

import dataclasses
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray, PoseStamped
from nav_msgs.srv import GetPlan
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Header, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from softhand_sim.engine import check_engine
from softhand_sim.poses import Pose, PoseError
from softhand_sim.ros.common import (
    SceneObjects,
    descriptor,
    events_executor,
    pose_from_msg,
    pose_to_msg,
    qos_latched,
    run_node,
    stamp_msg,
    stamp_ns,
    step_command,
)
from softhand_sim.world.scenes import build_scene
from softhand_task.machine.planner_exchange import PlanReply
from softhand_task.machine.report import RunReport
from softhand_task.machine.shelf_task import ShelfTask
from softhand_task.machine.task_types import (
    FINAL_STATES,
    Observation,
    State,
    TaskConfig,
    TaskError,
    TaskGeometry,
)
from softhand_task.rehearsal.pool import STALL_TIMEOUT, RehearsalPool, available_cores, default_workers
from softhand_task.rehearsal.rehearse import REHEARSALS
from softhand_task.rehearsal.replies import PlannerReplies

WORLD = 'world'


LOCKSTEP_RESEND = 0.25   # s of wall time after which a state shown again is answered again

# the node's parameters, all read-only: name -> (default, description, range keywords of descriptor())
PARAMETERS = {
    'seed': (
        0, 'the scene seed, recorded in the summary (the simulator places the objects)',
        dict(lo=0, hi=2 ** 31 - 1, integer=True)),
    'autostart': (False, 'start as soon as the simulator reports a scene and a wrist pose', {}),
    'max_attempts': (3, 'grasps tried per object before giving it up', dict(lo=1, hi=20, integer=True)),
    'hand': (
        'softhand', "hand model (softhand_sim.hand) whose grasp frame H the planner's grasps are of", {}),
    'tick_rate': (50.0, 'state machine updates per second of wall time', dict(lo=5.0, hi=200.0)),
    'lockstep': (
        False, 'drive a lock-step simulator (sim_node lockstep): one update per state it publishes, '
        'answered by one step_command; the world waits while the planner and the rehearsals work, '
        'so the same seed gives the same run (tick_rate then only paces the timeout checks)', {}),
    'planner_service': (
        'filter_grasps', "name of the planner's nav_msgs/GetPlan service (filter_grasps: database grasps "
        'free in the scene; plan_grasps: raw MVBB candidates)', {}),
    'planner_timeout': (
        20.0, 'wall seconds without a sign of progress (a reply, a planner_progress message, a rehearsal '
        "worker's report) after which a planner request counts as lost", dict(lo=0.5, hi=600.0)),
    'planner_retries': (
        3, 'further planner tries after a timeout or an error before the task fails',
        dict(lo=0, hi=100, integer=True)),
    'sim_timeout': (
        15.0, 'wall seconds without sim time advancing (or without a first scene) before the task fails',
        dict(lo=1.0, hi=600.0)),
    'scene': ('shelf', "the simulator's scene (its fixtures and object set): the task's geometry and rules "
              "(shelf or balls), and the world a rehearsal copies", {}),
    'engine': ('pybullet', "the simulator's physics engine (pybullet | mujoco), the rehearsals' too", {}),
    'rehearse': (
        REHEARSALS, 'planner grasps played in a copy of the world before an attempt, best first, until one '
        "places the object (0 = off: the planner's ranking as it is)", dict(lo=0, hi=20, integer=True)),
    'rehearse_confirm': (
        True, 'play a grasp that placed its object once more with the object nudged 3 mm and 1.5 deg '
        '(softhand_task.rehearsal.rehearse.nudged) and prefer the grasps that survive it', {}),
    'rehearsal_workers': (
        0, 'worker processes that play rehearsals side by side (0 = the cores less one, at least one; '
        '-1 = every core, for a lock-step graph that waits while they run)',
        dict(lo=-1, hi=64, integer=True)),
    'summary_path': ('', 'write the JSON summary of the run here when the task ends ("" = do not)', {}),
    'exit_on_finish': (
        True, 'exit when the task ends (status 0 done, 1 failed), which ends the launch profile', {}),
}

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

    Parameters: seed (the scene seed, recorded in the summary), scene, engine,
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

    The ROS-free parts: the replies and their rehearsals with the time budget
    (softhand_task.rehearsal.replies.PlannerReplies) and the run's summary
    (softhand_task.machine.report.RunReport).
    """

    def __init__(self):
        super().__init__('task_node')
        self._declare_parameters()
        gp = self.get_parameter
        self.seed = int(gp('seed').value)
        self.autostart = bool(gp('autostart').value)
        self.exit_on_finish = bool(gp('exit_on_finish').value)
        self.scene_name = str(gp('scene').value)
        self.rehearse = int(gp('rehearse').value)
        self.hand = str(gp('hand').value)
        self.engine = check_engine(str(gp('engine').value))
        self.lockstep = bool(gp('lockstep').value)
        self.workers = _worker_count(int(gp('rehearsal_workers').value))
        cfg = TaskConfig(max_attempts=int(gp('max_attempts').value),
                         planner_timeout=float(gp('planner_timeout').value),
                         planner_retries=int(gp('planner_retries').value),
                         sim_timeout=float(gp('sim_timeout').value))
        model = _hand_model(self.hand)
        self.T_base_grasp = Pose.from_matrix(model.T_base_grasp)
        # the scene's fixed geometry and rules (no objects): the same for every seed
        self.task = ShelfTask(TaskGeometry.from_scene(build_scene(self.scene_name, objects=[])), cfg,
                              hand_points=model.extent_points())
        pool = RehearsalPool(self.workers, stall_timeout=max(STALL_TIMEOUT, cfg.planner_timeout)) \
            if self.rehearse else None
        self.replies = PlannerReplies(self.task, pool, scene=self.scene_name, hand=self.hand,
                                      engine=self.engine, limit=self.rehearse,
                                      confirm=bool(gp('rehearse_confirm').value), log=self._log)
        self.report = RunReport(self.task, self.seed, str(gp('summary_path').value))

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
        # lock-step: stamps (ns) of the newest wrist pose and scene, the state answered last, the
        # request the world waits for, the observation of the last update
        self._wrist_ns: int | None = None
        self._poses_ns: int | None = None
        self._answered_ns = -1
        self._last_answer = None      # the step_command sent for _answered_ns, and when
        self._answered_wall = 0.0     # (a new state answered: the simulator's last sign of progress)
        self._resent_wall = 0.0       # when the last answer was sent again
        self._last_obs: Observation | None = None
        self._create_endpoints(str(gp('planner_service').value), float(gp('tick_rate').value))
        self._publish_state()

    def _declare_parameters(self):
        for name, (default, text, limits) in PARAMETERS.items():
            self.declare_parameter(name, default, descriptor(text, read_only=True, **limits))

    def _create_endpoints(self, planner_service: str, tick_rate: float):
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
        self.planner = self.create_client(GetPlan, planner_service)
        self.create_timer(1.0 / tick_rate, self._lockstep_idle if self.lockstep else self._tick,
                          clock=self._wall_clock())
        self.create_timer(1.0, self._publish_diagnostics, clock=self._wall_clock())

    def _wall_clock(self):
        from rclpy.clock import Clock, ClockType
        return Clock(clock_type=ClockType.STEADY_TIME)

    def _log(self, level: str, text: str) -> None:
        getattr(self.get_logger(), level)(text)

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
        if rid is not None and self.replies.asked_about(rid) == msg.frame_id:
            self.task.plan_progress(rid, time.monotonic())

    def _sim_time(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # ---- the tick ---------------------------------------------------------------------------------
    def _world_waits(self) -> bool:
        """Lock-step: the world waits while the machine waits for the planner (a request out, its
        rehearsals, or a retry due after an error): no sim time passes on the wall clock's account."""
        return self.task.waits_for_planner and not self.replies.ready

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
        self.replies.step()
        self.replies.deliver()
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
        now = time.monotonic()
        if (t is not None and t == self._answered_ns and self._last_answer is not None
                and now - max(self._answered_wall, self._resent_wall) > LOCKSTEP_RESEND):
            # the simulator shows the answered state again: it never got the answer (it drops a
            # duplicate of one it got as stale). A resend is no progress: sim_timeout runs on.
            self.step_pub.publish(self._last_answer)
            self._resent_wall = now
            return
        if (self.exit_status is not None or self._world_waits() or t is None or t != self._poses_ns
                or self.palm is None):
            return
        if t < self._answered_ns and self.task.started:
            # a state older than the one answered: a new simulator (its clock went back); the
            # machine fails the run as for any reset instead of waiting for a state it will never see
            self._answered_ns = t
            self._advance(Observation(t * 1e-9, now, self.palm, dict(self.objects), sim_reset=True))
            return
        if t <= self._answered_ns:
            return
        self.replies.deliver()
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
        self.replies.step()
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
            self.replies.put(PlanReply(req.request_id,
                                       error=f'service {self.planner.srv_name} not available'))
            return
        future = self.planner.call_async(_plan_request(req, obs.t))
        objects = dict(obs.objects)   # every object where the request saw it: what a rehearsal copies
        self.replies.asked(req)

        def done(f):
            try:
                res = f.result()
            except Exception as e:  # a failed call is an answer too: the machine retries or fails
                self.replies.answered(req, objects, [], [], error=f'planner call failed: {e}')
                return
            self.replies.answered(req, objects, *_ranked_grasps(res))

        future.add_done_callback(done)

    def close(self):
        """Stop the rehearsal workers (at shutdown)."""
        self.replies.close()

    # ---- outputs ----------------------------------------------------------------------------------
    def _snapshot(self, t: float):
        wrist = self.palm * self.T_base_grasp.inverse() if self.palm is not None else None
        self.report.snapshot(t, wrist, self._sigma, self.objects)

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
        values = self.report.diagnostics(self._elapsed_sim(), time.monotonic() - self.wall0,
                                         self.time_budget())
        st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)

    def time_budget(self) -> dict:
        """Wall and sim seconds spent planning, rehearsing and in the real attempts (PlannerReplies)."""
        wall = time.monotonic() - self.wall0 if self.task.started else 0.0
        return self.replies.time_budget(wall, self._elapsed_sim())

    def _elapsed_sim(self) -> float:
        return 0.0 if self.sim0 is None else max(0.0, self._sim_time() - self.sim0)

    def summary(self) -> dict:
        r = self.replies
        return self.report.summary(self._elapsed_sim(), time.monotonic() - self.wall0, r.rehearsals,
                                   r.choices, self.time_budget())

    def _on_finished(self):
        self._finished_at = time.monotonic()
        self.replies.cancel()
        s = self.summary()
        self.get_logger().info(f'score {s["score"]}: {s["placed"]} of {len(s["objects"])} objects in the box')
        self.write_summary(s)
        if self.exit_on_finish:
            self.exit_status = 0 if self.task.state == State.DONE else 1

    def write_summary(self, s: dict | None = None):
        """Write the summary file once (at the end of the task, or on shutdown while it ran)."""
        if self.report.written:
            return
        error = self.report.write(s or self.summary())
        if error:
            self.get_logger().error(error)


def _plan_request(req, t: float):
    """The GetPlan request of a PlanRequest seen at sim time t: goal the object (frame_id its id, stamp
    the scene the request is about, which a lock-step planner filters against), start the palm."""
    msg = GetPlan.Request()
    msg.goal.header.frame_id = req.object_id
    stamp_msg(round(t * 1e9), msg.goal.header.stamp)
    pose_to_msg(req.object_pose, msg.goal.pose)
    msg.start.header.frame_id = WORLD
    if req.palm is not None:
        pose_to_msg(req.palm, msg.start.pose)
    else:
        msg.start.pose.orientation.w = 1.0
    return msg


def _ranked_grasps(res) -> tuple[list, list]:
    """The planner's ranked grasps (poses of H in the world) and their labels from a GetPlan response
    (a pose's frame_id is its label; bad poses are skipped)."""
    grasps, labels = [], []
    for ps in res.plan.poses:
        try:
            grasps.append(pose_from_msg(ps.pose))
        except PoseError:
            continue
        fid = ps.header.frame_id
        labels.append(fid if fid and fid != WORLD else '')
    return grasps, labels


def _hand_model(hand: str):
    from softhand_sim.hand import hand_urdf_path
    from softhand_sim.hand.model import load_hand_model
    return load_hand_model(hand_urdf_path(hand))


def _worker_count(value: int) -> int:
    """rehearsal_workers: 0 = the cores less one (at least one), -1 = every core, else as given."""
    return default_workers() if value == 0 else available_cores() if value < 0 else value


def _close(node: TaskNode) -> None:
    if node.task.state != State.WAIT:
        node.write_summary()   # interrupted (Ctrl-C, the profile stopping): what happened so far
    node.close()


def main(args=None):
    return run_node(TaskNode, args, close=_close, executor_factory=events_executor)


if __name__ == '__main__':
    sys.exit(main())
