"""sim_node: the simulated hand and its world over ROS 2 (interface in interfaces_doc/sim_node.yaml).

The physics runs in its own thread (``SimNode._run``); subscription callbacks only store the latest
command, so a flood of commands costs the loop one check per control step, not one per message. Every
control step the loop applies the latest commands, steps the emulator (10 x 1 ms), and publishes
/clock, joint_states and the palm pose; the other topics follow at their rates. Services hand their
request to the loop and wait for it (bounded), so they never race the physics.
"""

from __future__ import annotations

import collections
import os
import queue
import sys
import threading
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PoseArray, PoseStamped, TwistStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker, MarkerArray

from softhand_sim.emulator.sim_world import (
    WORLD_FRAME,
    CommandError,
    SimulationExploded,
    SimWorld,
    Workspace,
    check_pose,
    check_synergy,
    check_twist,
)
from softhand_sim.ros.common import (
    PolledGroup,
    descriptor,
    parse_step_command,
    pose_to_msg,
    qos_latched,
    run_node,
    stamp_msg,
    take_latest,
)

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = qos_latched()
BEST_EFFORT = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)  # as rclpy's TimeSource
SERVICE_TIMEOUT = 30.0   # s a service waits for the simulation loop
COMMAND_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)   # only the latest counts
COMMAND_POLL = 0.001     # s between command polls while the paced loop waits
LOCKSTEP_REPUBLISH = 0.5  # s of wall time between repeats of the state a lock-step loop waits on
LOCKSTEP_FAST_POLL = 0.0002   # s between polls for the answer in the first LOCKSTEP_FAST_POLL_FOR s
LOCKSTEP_FAST_POLL_FOR = 0.05




def gui_wanted(value) -> bool:
    """The gui parameter: true/false, or 'auto' = the GUI when a display exists."""
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ('true', 'on', '1', 'yes'):
        return True
    if text in ('false', 'off', '0', 'no'):
        return False
    if text == 'auto':
        return bool(os.environ.get('DISPLAY') or os.environ.get('WAYLAND_DISPLAY'))
    raise ValueError(f"gui must be true, false or 'auto', got {value!r}")


class SimNode(Node):
    """The hand simulator node.

    Parameters: hand, scene ('table' | 'shelf' | 'basket'), objects (comma-separated ids, '' = the
    scene's default set), seed (object placement; reset uses its current value), real_time_factor
    (1.0 paces to the wall clock, 0 runs free; changeable at run time), lockstep (step only on a
    step_command answering the last state), gui (true | false | 'auto'),
    workspace ([xmin, ymin, zmin, xmax, ymax, zmax] of wrist targets), max_linear_speed,
    max_angular_speed, twist_timeout, contacts_rate, object_pose_rate, scene_rate (Hz of sim time),
    diagnostics_rate, camera_rate (Hz of wall time), camera_width, camera_height, contact_force_scale.
    Publishers: /clock, joint_states, wrist_pose, grasp_frame_pose, object_poses, contacts, scene,
    robot_description (latched), /diagnostics, camera/image_raw (headless only).
    Subscriptions: synergy_command, wrist_pose_command, wrist_twist_command, step_command.
    Services: reset, pause, step.

    Lock-step (``lockstep``): one controller drives the clock. After each control step the node
    publishes the state (object_poses every step, the wrist pose last) stamped t, then waits for a
    step_command
    (sensor_msgs/JointState, header.stamp = t; optional entries: synergy, wrist_x .. wrist_qw) and
    applies it before the next step; the state is published again every LOCKSTEP_REPUBLISH s of wall
    time while it waits, for a late controller. The same seed and the same answers give the same run,
    however slow the controller or the machine.
    """

    def __init__(self, **overrides):
        super().__init__('sim_node', **overrides)
        self._declare_parameters()
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        objects = [o.strip() for o in gp('objects').split(',') if o.strip()]
        self.gui = gui_wanted(gp('gui'))
        self.world = SimWorld(hand=gp('hand'), scene=gp('scene'), objects=objects or None, seed=gp('seed'),
                              gui=self.gui, workspace=Workspace.from_list(gp('workspace')),
                              max_linear_speed=gp('max_linear_speed'),
                              max_angular_speed=gp('max_angular_speed'))
        self.rtf = float(gp('real_time_factor'))
        self.lockstep = bool(gp('lockstep'))
        self.seed = int(gp('seed'))
        self.twist_timeout = float(gp('twist_timeout'))
        self.force_scale = float(gp('contact_force_scale'))
        dt = self.world.control_dt
        self._every = {k: max(1, round(1.0 / (gp(k) * dt))) if gp(k) > 0 else 0
                       for k in ('contacts_rate', 'object_pose_rate', 'scene_rate')}
        self._camera_period = 1.0 / gp('camera_rate') if gp('camera_rate') > 0 else 0.0
        self._camera_size = (int(gp('camera_width')), int(gp('camera_height')))
        self._diag_period = 1.0 / gp('diagnostics_rate')
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.clock_pub = self.create_publisher(Clock, '/clock', CLOCK_QOS)
        self.joint_pub = self.create_publisher(JointState, 'joint_states', RELIABLE)
        self.wrist_pub = self.create_publisher(PoseStamped, 'wrist_pose', RELIABLE)
        self.grasp_pub = self.create_publisher(PoseStamped, 'grasp_frame_pose', RELIABLE)
        self.objects_pub = self.create_publisher(PoseArray, 'object_poses', RELIABLE)
        self.contacts_pub = self.create_publisher(MarkerArray, 'contacts', RELIABLE)
        self.scene_pub = self.create_publisher(MarkerArray, 'scene', RELIABLE)
        self.description_pub = self.create_publisher(String, 'robot_description', LATCHED)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', RELIABLE)
        self.camera_pub = None if self.gui else self.create_publisher(Image, 'camera/image_raw', BEST_EFFORT)

        # latest commands: written by callbacks, taken by the loop (one reference assignment each)
        self._synergy_msg = None
        self._pose_msg = None
        self._twist_msg = None
        self._twist_wall = 0.0
        # The physics loop takes the commands itself, once per control step (depth 1: the latest
        # only), from subscriptions no executor runs (PolledGroup); the callbacks fill the same slots.
        polled = PolledGroup()
        self._command_subs = [
            (self.create_subscription(Float64, 'synergy_command', self._on_synergy, COMMAND_QOS,
                                      callback_group=polled), self._on_synergy),
            (self.create_subscription(PoseStamped, 'wrist_pose_command', self._on_pose, COMMAND_QOS,
                                      callback_group=polled), self._on_pose),
            (self.create_subscription(TwistStamped, 'wrist_twist_command', self._on_twist, COMMAND_QOS,
                                      callback_group=polled), self._on_twist)]
        self._step_msg = None
        self._step_sub = self.create_subscription(JointState, 'step_command', self._on_step_command, RELIABLE,
                                                  callback_group=polled)
        self.create_service(Trigger, 'reset', self._on_reset)
        self.create_service(SetBool, 'pause', self._on_pause)
        self.create_service(Trigger, 'step', self._on_step)

        self.description_pub.publish(String(data=self.world.model.urdf_path.read_text()))
        self._last_warn = {}
        self._requests: queue.Queue = queue.Queue()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self.paused = False
        self.explosions = 0
        self.last_explosion = ''
        self.rejected = collections.Counter()
        self.clamped = collections.Counter()
        self._step_times = collections.deque(maxlen=200)
        self._diag_mark = (time.monotonic(), self.world.steps)
        self._next_diag = time.monotonic()
        self._next_camera = time.monotonic()
        self._rtf_achieved = 0.0
        self._error_until = 0.0
        self._anchor = None
        self._publish_scene()
        self._lockstep_published = 0.0   # wall time the lock-step loop last published the state (0: now)
        self._thread = threading.Thread(target=self._run_lockstep if self.lockstep else self._run,
                                        name='sim_loop', daemon=True)
        self._thread.start()
        self.get_logger().info(f'{self.world.scene_name} scene, hand {self.world.hand_name}, '
                               f'seed {self.seed}, '
                               f'real_time_factor {self.rtf:g}, {"GUI" if self.gui else "headless"}')

    # ---- parameters -----------------------------------------------------------------------------
    def _declare_parameters(self) -> None:
        d = self.declare_parameter
        d('hand', 'softhand', descriptor("hand name ('softhand', 'threefinger')", read_only=True))
        d('scene', 'basket', descriptor("'table', 'shelf' or 'basket'", read_only=True))
        d('objects', '', descriptor("comma-separated object ids, '' = scene default", read_only=True))
        d('seed', 0, descriptor('object placement seed; reset uses the current value', 0, 2**31 - 1,
                                integer=True))
        d('real_time_factor', 1.0, descriptor('1.0 paces to the wall clock, 0 runs as fast as possible',
                                              0.0, 100.0))
        d('lockstep', False, descriptor('step only on a step_command answering the last published state '
                                        '(one controller drives the clock; real_time_factor is ignored)',
                                        read_only=True))
        d('gui', 'auto', descriptor("true, false or 'auto' (GUI when a display exists)", read_only=True,
                                    dynamic_typing=True))
        d('workspace', [-1.0, -1.5, 0.02, 2.0, 1.5, 1.5], descriptor(
            'wrist target box [xmin, ymin, zmin, xmax, ymax, zmax] (m, world)', read_only=True))
        d('max_linear_speed', 0.5, descriptor('wrist speed limit (m/s)', 0.01, 5.0, read_only=True))
        d('max_angular_speed', 2.0, descriptor('wrist angular speed limit (rad/s)', 0.05, 20.0,
                                               read_only=True))
        d('twist_timeout', 0.5, descriptor('a twist stops after this long without a new one (s, wall)',
                                           0.01, 10.0, read_only=True))
        for name, default, text in (('contacts_rate', 20.0, 'contacts markers (Hz of sim time, 0 = off)'),
                                    ('object_pose_rate', 50.0, 'object_poses (Hz of sim time, 0 = off)'),
                                    ('scene_rate', 10.0, 'scene markers (Hz of sim time, 0 = off)'),
                                    ('camera_rate', 5.0, 'camera images when headless (Hz of wall time)')):
            d(name, default, descriptor(text, 0.0, 100.0, read_only=True))
        d('diagnostics_rate', 1.0, descriptor('diagnostics (Hz of wall time)', 0.1, 50.0, read_only=True))
        for name, default in (('camera_width', 320), ('camera_height', 240)):
            d(name, default, descriptor('camera image size (pixels)', 16, 1920, integer=True, read_only=True))
        d('contact_force_scale', 0.01, descriptor('contact arrow length per newton (m/N)', 0.0001, 1.0,
                                                  read_only=True))

    def _on_set_parameters(self, params) -> SetParametersResult:
        for p in params:
            if p.name == 'real_time_factor':
                self.rtf = float(p.value)
                self._anchor = None
            elif p.name == 'seed':
                self.seed = int(p.value)
        return SetParametersResult(successful=True)

    # ---- callbacks: store only ------------------------------------------------------------------
    def _on_synergy(self, msg: Float64) -> None:
        self._synergy_msg = msg

    def _on_pose(self, msg: PoseStamped) -> None:
        self._pose_msg = msg

    def _on_step_command(self, msg: JointState) -> None:
        self._step_msg = msg

    def _on_twist(self, msg: TwistStamped) -> None:
        self._twist_msg = msg
        self._twist_wall = time.monotonic()

    def _request(self, kind: str):
        done = threading.Event()
        box = {}
        self._requests.put((kind, done, box))
        self._wake.set()
        if not done.wait(SERVICE_TIMEOUT):
            return False, f'{kind}: the simulation loop did not answer within {SERVICE_TIMEOUT:g} s'
        return box['ok'], box['message']

    def _on_reset(self, request, response):
        response.success, response.message = self._request('reset')
        return response

    def _on_step(self, request, response):
        if not self.paused:
            response.success, response.message = False, 'step works only while paused (call pause first)'
            return response
        response.success, response.message = self._request('step')
        return response

    def _on_pause(self, request, response):
        was = self.paused
        self.paused = bool(request.data)
        self._anchor = None
        self._wake.set()
        response.success = True
        state = 'paused' if self.paused else 'running'
        response.message = f'{"already " if was == self.paused else ""}{state} at t = {self.sim_time():.3f} s'
        return response

    # ---- the loop -------------------------------------------------------------------------------
    def sim_time(self) -> float:
        return self.world.sim_time_ns * 1e-9

    def _throttled(self, key: str, text: str) -> None:
        """A warning at most every 2 s per kind of problem, so every problem is named."""
        now = time.monotonic()
        last = self._last_warn.get(key, -1e9)
        if now - last >= 2.0:
            self._last_warn[key] = now
            self.get_logger().warning(text)

    def _take_commands(self) -> bool:
        """Move waiting command messages into the latest-command slots; True if any arrived."""
        got = False
        for sub, callback in self._command_subs:
            msg = take_latest(sub)
            if msg is not None:
                callback(msg)
                got = True
        return got

    def _pace(self, due: float, lead: float) -> None:
        """Sleep until the next step is due, polling the commands every millisecond: a command that
        arrives starts the step at once if that is at most one step ahead of the schedule (so the
        command-to-state latency is about one step's compute, not up to two steps, and the pace over
        time is unchanged)."""
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= due:
                return
            pending = self._synergy_msg is not None or self._pose_msg is not None or \
                self._twist_msg is not None or self._take_commands()
            if pending and now >= due - lead:
                return
            self._stop.wait(min(COMMAND_POLL, due - now))

    def _command_synergy(self, value, source: str) -> None:
        """A synergy command from ``source`` (a topic): clamped or rejected, warned and counted."""
        try:
            sigma, warns = check_synergy(value)
            self.world.command_synergy(sigma)
            for t in warns:
                self.clamped['synergy'] += 1
                self._throttled('synergy range', t)
        except CommandError as e:
            self.rejected[source] += 1
            self._throttled('synergy', str(e))

    def _command_wrist(self, position, quaternion, frame: str, source: str) -> None:
        """A wrist pose command from ``source``: checked as check_pose does; it cancels a twist."""
        try:
            pose, warns = check_pose(position, quaternion, frame, self.world.workspace)
            self.world.command_wrist_pose(pose)
            self._twist_msg = None
            for t in warns:
                self.clamped['wrist_pose'] += 1
                self._throttled(t[:40], t)
        except CommandError as e:
            self.rejected[source] += 1
            self._throttled(str(e)[:40], str(e))

    def _apply_commands(self) -> None:
        w = self.world
        self._take_commands()
        msg, self._synergy_msg = self._synergy_msg, None
        if msg is not None:
            self._command_synergy(msg.data, 'synergy')
        msg, self._pose_msg = self._pose_msg, None
        if msg is not None:
            p, q = msg.pose.position, msg.pose.orientation
            self._command_wrist((p.x, p.y, p.z), (q.x, q.y, q.z, q.w), msg.header.frame_id, 'wrist_pose')
        msg, self._twist_msg = self._twist_msg, None
        if msg is not None:
            t, a = msg.twist.linear, msg.twist.angular
            try:
                v, om, warns = check_twist((t.x, t.y, t.z), (a.x, a.y, a.z), msg.header.frame_id,
                                           w.hand_frame, w.emulator.base_pose(), w.max_linear_speed,
                                           w.max_angular_speed)
                w.command_twist(v, om)
                for text in warns:
                    self.clamped['wrist_twist'] += 1
                    self._throttled(text[:40], text)
            except CommandError as e:
                self.rejected['wrist_twist'] += 1
                self._throttled(str(e)[:40], str(e))
        elif w.twist_active and time.monotonic() - self._twist_wall > self.twist_timeout:
            w.stop_twist()   # the teleop went quiet: hold the hand where it is

    def _serve(self) -> None:
        while True:
            try:
                kind, done, box = self._requests.get_nowait()
            except queue.Empty:
                return
            try:
                if kind == 'reset':
                    self.world.reset(self.seed)
                    self._synergy_msg = self._pose_msg = self._twist_msg = self._step_msg = None
                    self._publish_scene()
                    self._lockstep_published = 0.0   # a lock-step loop publishes the new state at once
                    box['ok'] = True
                    box['message'] = (f'reset: {self.world.scene_name} scene, seed {self.seed}, '
                                      f't = {self.sim_time():.3f} s')
                elif kind == 'step':
                    self._one_step()
                    box['ok'], box['message'] = True, f'stepped to t = {self.sim_time():.3f} s'
            except Exception as e:  # noqa: BLE001 - a failed request must answer, not kill the loop
                box['ok'], box['message'] = False, f'{kind} failed: {e}'
            finally:
                self._anchor = None
                done.set()

    def _one_step(self) -> None:
        self._apply_commands()
        t0 = time.perf_counter()
        try:
            self.world.step()
        except SimulationExploded as e:
            self._exploded(e)
            return
        self._step_times.append(time.perf_counter() - t0)
        self._publish_step()

    def _exploded(self, e: Exception) -> None:
        self.explosions += 1
        self.last_explosion = f't = {self.sim_time():.3f} s: {e}'
        self.get_logger().error(f'simulation exploded ({self.last_explosion}); resetting the world '
                                f'with seed {self.world.seed}')
        self._error_until = time.monotonic() + 5.0
        try:
            self.world.reset(self.world.seed)
        except Exception as e2:  # noqa: BLE001
            self.get_logger().error(f'reset after the explosion failed: {e2}')
        self._publish_scene()
        self._publish_diagnostics()
        self._lockstep_published = 0.0

    def _loop(self, iteration) -> None:
        """Run iteration() until stopped; an error is warned (throttled) and the loop goes on, so no
        bad input or failed publish stops the simulation."""
        while not self._stop.is_set():
            try:
                self._serve()
                if self.paused:   # diagnostics go on (they say it is paused)
                    if time.monotonic() >= self._next_diag:
                        self._publish_diagnostics()
                    self._wake.wait(0.05)
                    self._wake.clear()
                    continue
                iteration()
            except Exception as e:  # noqa: BLE001 - keep simulating; the message names the problem
                if not rclpy.ok(context=self.context) or self._stop.is_set():
                    return
                self._throttled('loop', f'simulation loop error: {type(e).__name__}: {e}')
                self._stop.wait(0.01)

    def _housekeeping(self, now: float) -> None:
        """Diagnostics and camera images when due (wall-time rates)."""
        if now >= self._next_diag:
            self._publish_diagnostics()
        if self._camera_period and now >= self._next_camera:
            self._next_camera = now + self._camera_period
            self._publish_camera()

    def _run(self) -> None:
        """The free-running loop: a step, then pacing to real_time_factor x the wall clock."""
        self._loop(self._paced_step)

    def _paced_step(self) -> None:
        dt = self.world.control_dt
        self._one_step()
        now = time.monotonic()
        self._housekeeping(now)
        if self.rtf > 0.0:
            if self._anchor is None:
                self._anchor = (now, self.world.steps)
            due = self._anchor[0] + (self.world.steps - self._anchor[1]) * dt / self.rtf
            if due > now:
                self._pace(due, dt / self.rtf)
            elif now - due > 0.2:   # too far behind to catch up: keep the pace from here
                self._anchor = (now, self.world.steps)

    def _take_step_command(self):
        """The waiting step_command that answers the current state: (synergy, wrist pose) or None.
        Older answers (to a state published again) are dropped; bad ones are counted and warned."""
        msg = take_latest(self._step_sub)
        if msg is not None:
            self._step_msg = msg
        msg, self._step_msg = self._step_msg, None
        if msg is None:
            return None
        try:
            stamp, sigma, wrist = parse_step_command(msg)
        except ValueError as e:
            self.rejected['step_command'] += 1
            self._throttled('step_command', str(e))
            return None
        now = self.world.sim_time_ns
        if stamp != now:
            if stamp > now:
                self.rejected['step_command'] += 1
                self._throttled('step_command stamp', f'step_command stamped {stamp * 1e-9:.3f} s answers '
                                                      f'no state (sim time {now * 1e-9:.3f} s): ignored')
            return None
        return sigma, wrist, msg.header.frame_id

    def _apply_step_command(self, sigma, wrist, frame) -> None:
        if sigma is not None:
            self._command_synergy(sigma, 'step_command')
        if wrist is not None:
            self._command_wrist(wrist[0], wrist[1], frame, 'step_command')

    def _run_lockstep(self) -> None:
        """The loop of a lock-step simulator: a step per step_command that answers the last state."""
        self._loop(self._lockstep_iteration)

    def _lockstep_iteration(self) -> None:
        now = time.monotonic()
        answer = self._take_step_command()
        if answer is None:
            if now >= self._next_diag:
                self._publish_diagnostics()
            if now - self._lockstep_published >= LOCKSTEP_REPUBLISH:
                self._publish_step(full=True)
                self._lockstep_published = now
            # an answer is due within milliseconds of the state: poll fast then, slowly after
            fresh = now - self._lockstep_published < LOCKSTEP_FAST_POLL_FOR
            self._stop.wait(LOCKSTEP_FAST_POLL if fresh else COMMAND_POLL)
            return
        self._apply_step_command(*answer)
        self._one_step()
        self._lockstep_published = time.monotonic()
        self._housekeeping(now)

    # ---- publishing -----------------------------------------------------------------------------
    def _publish_step(self, full: bool = False) -> None:
        """The state after a control step. Lock-step: object_poses every step (the controller's and the
        planner's view, cheap to receive), the scene markers at scene_rate and with every repeat
        (``full``: they name the poses), the wrist pose last, so a controller that has it has the rest."""
        w = self.world
        ns = w.sim_time_ns
        clock = Clock()
        stamp_msg(ns, clock.clock)
        self.clock_pub.publish(clock)
        names, q, dq, eff = w.emulator.joint_state()
        js = JointState(name=names, position=[float(x) for x in q], velocity=[float(x) for x in dq],
                        effort=[float(x) for x in eff])
        stamp_msg(ns, js.header.stamp)
        self.joint_pub.publish(js)
        em = w.emulator
        k = w.steps
        ev = self._every
        if self.lockstep or ev['object_pose_rate'] and k % ev['object_pose_rate'] == 0:
            pa = PoseArray()
            stamp_msg(ns, pa.header.stamp)
            pa.header.frame_id = WORLD_FRAME
            pa.poses = [pose_to_msg(p) for p in w.object_poses()]
            self.objects_pub.publish(pa)
        if full or ev['scene_rate'] and k % ev['scene_rate'] == 0:
            self._publish_scene()
        if ev['contacts_rate'] and k % ev['contacts_rate'] == 0:
            self._publish_contacts()
        for pub, pose in ((self.grasp_pub, em.grasp_frame_pose()), (self.wrist_pub, em.base_pose())):
            m = PoseStamped()
            stamp_msg(ns, m.header.stamp)
            m.header.frame_id = WORLD_FRAME
            pose_to_msg(pose, m.pose)
            pub.publish(m)

    def _scene_markers(self) -> MarkerArray:
        """The scene's markers, built once per world build; publishing only refreshes stamps and poses."""
        w = self.world
        if getattr(self, '_scene_cache', (None,))[0] is w.scene:
            return self._scene_cache[1]
        arr = MarkerArray()
        clear = Marker(action=Marker.DELETEALL)
        clear.header.frame_id = WORLD_FRAME
        arr.markers.append(clear)
        for k, fx in enumerate(w.scene.fixtures):
            m = Marker(ns='fixtures', id=k, type=Marker.CUBE, action=Marker.ADD, text=fx.name)
            m.header.frame_id = WORLD_FRAME
            pose_to_msg(fx.pose, m.pose)
            m.scale.x, m.scale.y, m.scale.z = (float(s) for s in fx.size)
            m.color.r, m.color.g, m.color.b, m.color.a = (float(c) for c in fx.color)
            arr.markers.append(m)
        for k, obj in enumerate(w.scene.objects):
            m = Marker(ns='objects', id=k, type=Marker.MESH_RESOURCE, action=Marker.ADD, text=obj.id)
            m.header.frame_id = WORLD_FRAME
            m.scale.x = m.scale.y = m.scale.z = 1.0
            visual = getattr(obj, 'visual_file', None)
            m.mesh_resource = f'file://{visual()}' if visual else ''
            rgba = getattr(obj, 'rgba', (0.8, 0.6, 0.3, 1.0))
            m.color.r, m.color.g, m.color.b, m.color.a = (float(c) for c in rgba)
            arr.markers.append(m)
        self._scene_cache = (w.scene, arr, arr.markers[-len(w.scene.objects):] if w.scene.objects else [])
        return arr

    def _publish_scene(self) -> None:
        arr = self._scene_markers()
        ns = self.world.sim_time_ns
        for m in arr.markers[1:]:
            stamp_msg(ns, m.header.stamp)
        for m, pose in zip(self._scene_cache[2], self.world.object_poses()):
            pose_to_msg(pose, m.pose)
        self.scene_pub.publish(arr)

    def _publish_contacts(self) -> None:
        w = self.world
        arr = MarkerArray()
        clear = Marker(action=Marker.DELETEALL)
        clear.header.frame_id = WORLD_FRAME
        arr.markers.append(clear)
        per_link = collections.Counter()
        ns = w.sim_time_ns
        for c in w.emulator.contacts():
            m = Marker(ns=c.link, id=per_link[c.link], type=Marker.ARROW, action=Marker.ADD)
            per_link[c.link] += 1
            m.header.frame_id = WORLD_FRAME
            stamp_msg(ns, m.header.stamp)
            m.text = w.body_names.get(c.other_body, f'body {c.other_body}')
            p = np.asarray(c.position, float)
            tip = p + np.asarray(c.normal, float) * c.normal_force * self.force_scale
            m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                        Point(x=float(tip[0]), y=float(tip[1]), z=float(tip[2]))]
            m.pose.orientation.w = 1.0
            m.scale.x, m.scale.y, m.scale.z = 0.003, 0.006, 0.006
            m.color.r, m.color.g, m.color.b, m.color.a = 1.0, 0.2, 0.1, 1.0
            arr.markers.append(m)
        self.contacts_pub.publish(arr)

    def _publish_camera(self) -> None:
        width, height = self._camera_size
        rgb = self.world.render(width, height)
        img = Image(height=height, width=width, encoding='rgb8', is_bigendian=0, step=3 * width)
        img.header.frame_id = 'camera'
        stamp_msg(self.world.sim_time_ns, img.header.stamp)
        img.data = rgb.tobytes()
        self.camera_pub.publish(img)

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        self._next_diag = now + self._diag_period
        t0, s0 = self._diag_mark
        steps = self.world.steps - s0
        if now > t0 and steps >= 0:
            self._rtf_achieved = steps * self.world.control_dt / (now - t0)
        self._diag_mark = (now, self.world.steps)
        times = list(self._step_times)
        mean_ms = 1e3 * sum(times) / len(times) if times else 0.0
        max_ms = 1e3 * max(times) if times else 0.0
        st = DiagnosticStatus(name='sim_node: simulation', hardware_id=f'softhand_sim/{self.world.hand_name}')
        if now < self._error_until:
            st.level, st.message = DiagnosticStatus.ERROR, f'exploded and reset: {self.last_explosion}'
        elif self.paused:
            st.level, st.message = DiagnosticStatus.OK, 'paused'
        elif self.lockstep:
            st.level, st.message = DiagnosticStatus.OK, 'lock-step'
        elif self.rtf > 0 and self._rtf_achieved < 0.9 * self.rtf:
            st.level, st.message = DiagnosticStatus.WARN, (f'real-time factor {self._rtf_achieved:.2f} below '
                                                           f'the target {self.rtf:g}')
        else:
            st.level, st.message = DiagnosticStatus.OK, 'running'
        values = {'real_time_factor_target': f'{self.rtf:g}', 'real_time_factor': f'{self._rtf_achieved:.4f}',
                  'step_time_ms': f'{mean_ms:.3f}', 'step_time_max_ms': f'{max_ms:.3f}',
                  'sim_time': f'{self.sim_time():.3f}', 'steps': str(self.world.steps),
                  'paused': str(self.paused).lower(), 'lockstep': str(self.lockstep).lower(),
                  'explosions': str(self.explosions),
                  'last_explosion': self.last_explosion, 'scene': self.world.scene_name,
                  'seed': str(self.world.seed),
                  'rejected_commands': str(sum(self.rejected.values())),
                  'clamped_commands': str(sum(self.clamped.values())),
                  'wrist_held': str(self.world.held).lower(),
                  'joint_limit_excess_max_rad': f'{self.world.limit_excess_max:.4f}',
                  'contact_solver_steps': str(self.world.boosted_steps)}
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        arr = DiagnosticArray(status=[st])
        stamp_msg(self.world.sim_time_ns, arr.header.stamp)
        self.diag_pub.publish(arr)

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(5.0)
        self.world.close()


def main(args=None):
    sys.setswitchinterval(0.001)   # the executor thread gets the GIL within 1 ms of a message
    return run_node(SimNode, args, close=SimNode.close)


if __name__ == '__main__':
    main()
