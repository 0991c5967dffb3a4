"""sim_node: the simulated hand and its world over ROS 2 (interface in interfaces_doc/sim_node.yaml).

A thin ROS face over the simulation loop (softhand_sim.emulator.sim_loop), which runs the physics in
its own thread, paced to the wall clock or lock-step. The loop takes the command messages itself, once
per control step, from subscriptions no executor runs (``PolledGroup``), so a flood of commands costs
it no executor wake-up per message; this node converts them to the loop's plain values. Every control
step the loop checks and counts every command that arrived (the newest of each kind stands), steps the
emulator (10 x 1 ms), and has this node publish /clock, joint_states and the palm pose; the other
topics follow at their rates. Services hand their request to the loop and wait for it (bounded), so
they never race the physics.
"""

from __future__ import annotations

import collections
import os
import sys

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PoseArray, PoseStamped, Twist, TwistStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker, MarkerArray

from softhand_sim.emulator.sim_loop import (
    LockStep,
    LoopStatus,
    PoseCommand,
    RealTime,
    SimLoop,
    StepCommand,
    TwistCommand,
)
from softhand_sim.emulator.sim_world import WORLD_FRAME, SimWorld, Workspace
from softhand_sim.engine import DEFAULT_ENGINE, ENGINES, check_engine
from softhand_sim.ros.common import (
    PolledGroup,
    descriptor,
    parse_step_command,
    pose_to_msg,
    qos_latched,
    run_node,
    stamp_msg,
    take_all,
    take_latest,
)
from softhand_sim.world.mesh_assets import mesh_uri

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = qos_latched()
BEST_EFFORT = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)  # as rclpy's TimeSource
# every command that arrives is taken (up to this many per kind and control step), checked and counted;
# the newest stands
COMMAND_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
CAMERA_FRAME = 'camera_optical_frame'   # z forward, x right, y down (REP 103's optical frame)
LEVELS = {'ok': DiagnosticStatus.OK, 'warn': DiagnosticStatus.WARN, 'error': DiagnosticStatus.ERROR}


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


def scene_markers(scene) -> MarkerArray:
    """A scene's markers: DELETEALL, the fixtures (namespace 'fixtures', CUBE), the objects (namespace
    'objects', their visual meshes as mesh_uri URIs the live view serves; marker id k = object k), all in
    the world frame."""
    arr = MarkerArray()
    clear = Marker(action=Marker.DELETEALL)
    clear.header.frame_id = WORLD_FRAME
    arr.markers.append(clear)
    for k, fx in enumerate(scene.fixtures):
        m = Marker(ns='fixtures', id=k, type=Marker.CUBE, action=Marker.ADD, text=fx.name)
        m.header.frame_id = WORLD_FRAME
        pose_to_msg(fx.pose, m.pose)
        m.scale.x, m.scale.y, m.scale.z = (float(s) for s in fx.size)
        m.color.r, m.color.g, m.color.b, m.color.a = (float(c) for c in fx.color)
        arr.markers.append(m)
    for k, obj in enumerate(scene.objects):
        m = Marker(ns='objects', id=k, type=Marker.MESH_RESOURCE, action=Marker.ADD, text=obj.id)
        m.header.frame_id = WORLD_FRAME
        m.scale.x = m.scale.y = m.scale.z = 1.0
        visual = getattr(obj, 'visual_file', None)
        m.mesh_resource = mesh_uri(visual()) if visual else ''
        rgba = getattr(obj, 'rgba', (0.8, 0.6, 0.3, 1.0))
        m.color.r, m.color.g, m.color.b, m.color.a = (float(c) for c in rgba)
        arr.markers.append(m)
    return arr


class SimNode(Node):
    """The hand simulator node.

    Parameters: hand, scene ('table' | 'shelf' | 'basket' | 'balls'), objects (comma-separated ids, '' = the
    scene's default set), engine ('pybullet' | 'mujoco': the physics engine of the world; MuJoCo has no
    GUI and no camera), seed (object placement; reset uses its current value), real_time_factor
    (1.0 paces to the wall clock, 0 runs free; changeable at run time), lockstep (step only on a
    step_command answering the last state), gui (true | false | 'auto'),
    workspace ([xmin, ymin, zmin, xmax, ymax, zmax] of wrist targets), max_linear_speed,
    max_angular_speed, twist_timeout, contacts_rate, object_pose_rate, scene_rate (Hz of sim time),
    diagnostics_rate, camera_rate (Hz of wall time), camera_width, camera_height, contact_force_scale.
    Publishers: /clock, joint_states, wrist_pose, grasp_frame_pose, object_poses, contacts, scene,
    robot_description (latched), /diagnostics, camera/image_raw and camera/camera_info (headless
    pybullet only).
    Subscriptions: synergy_command, wrist_pose_command, wrist_twist_command, cmd_vel (Twist in the hand's
    base frame, as teleop_twist_keyboard sends it), step_command.
    Services: reset, pause, step.

    The node is the loop's face (sim_loop.LoopFace): it fills the loop's command inbox with the
    messages' values and publishes what the loop asks for.

    Lock-step (``lockstep``): one controller drives the clock. After each control step the node
    publishes the state (object_poses every step, the wrist pose last) stamped t, then waits for a
    step_command (sensor_msgs/JointState, header.stamp = t; optional entries: synergy, wrist_x ..
    wrist_qw) and applies it before the next step; the state is published again every
    sim_loop.LOCKSTEP_REPUBLISH s of wall time while it waits, for a late controller. The same seed
    and the same answers give the same run, however slow the controller or the machine.
    """

    def __init__(self, **overrides):
        super().__init__('sim_node', **overrides)
        self._declare_parameters()
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        self.engine = check_engine(gp('engine'))
        self.gui = gui_wanted(gp('gui'))
        if self.engine != 'pybullet':      # the GUI and the camera pictures are pybullet's
            if self.gui and str(gp('gui')).strip().lower() != 'auto':
                raise ValueError(f'gui is pybullet\'s; engine {self.engine!r} has none')
            self.gui = False
        self.camera = not self.gui and self.engine == 'pybullet'
        self.world = self._make_world(gp)
        self.lockstep = bool(gp('lockstep'))
        self.force_scale = float(gp('contact_force_scale'))
        dt = self.world.control_dt
        self._every = {k: max(1, round(1.0 / (gp(k) * dt))) if gp(k) > 0 else 0
                       for k in ('contacts_rate', 'object_pose_rate', 'scene_rate')}
        self._camera_size = (int(gp('camera_width')), int(gp('camera_height')))
        self.camera_frames = 0   # frames rendered (only while subscribed)
        self._scene_cache = (None, None)   # (the scene, its markers)
        self.loop = SimLoop(self.world, self, LockStep() if self.lockstep else RealTime(),
                            real_time_factor=gp('real_time_factor'), seed=gp('seed'),
                            twist_timeout=gp('twist_timeout'),
                            diagnostics_period=1.0 / gp('diagnostics_rate'),
                            # the camera topic exists only headless (the GUI shows the world itself)
                            camera_period=1.0 / gp('camera_rate') if gp('camera_rate') > 0 and self.camera
                            else 0.0)
        self.inbox = self.loop.inbox
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._make_publishers()
        self._make_subscriptions()
        self.create_service(Trigger, 'reset', self._on_reset)
        self.create_service(SetBool, 'pause', self._on_pause)
        self.create_service(Trigger, 'step', self._on_step)
        self.description_pub.publish(String(data=self.world.model.urdf_path.read_text()))
        self.publish_scene()
        self.get_logger().info(f'{self.world.scene_name} scene, hand {self.world.hand_name}, {self.engine}, '
                               f'seed {self.loop.seed}, real_time_factor {self.loop.real_time_factor:g}, '
                               f'{"GUI" if self.gui else "headless"}')
        # last: a free-running loop thread holds the GIL most of the time, and the rest of __init__
        # (rclpy's logger inspects the caller's frames) then took more than 10 s
        self.loop.start()

    def _make_world(self, gp) -> SimWorld:
        objects = [o.strip() for o in gp('objects').split(',') if o.strip()]
        return SimWorld(hand=gp('hand'), scene=gp('scene'), objects=objects or None, seed=gp('seed'),
                        gui=self.gui, workspace=Workspace.from_list(gp('workspace')),
                        max_linear_speed=gp('max_linear_speed'), max_angular_speed=gp('max_angular_speed'),
                        engine=self.engine)

    def _make_publishers(self) -> None:
        self.clock_pub = self.create_publisher(Clock, '/clock', CLOCK_QOS)
        self.joint_pub = self.create_publisher(JointState, 'joint_states', RELIABLE)
        self.wrist_pub = self.create_publisher(PoseStamped, 'wrist_pose', RELIABLE)
        self.grasp_pub = self.create_publisher(PoseStamped, 'grasp_frame_pose', RELIABLE)
        self.objects_pub = self.create_publisher(PoseArray, 'object_poses', RELIABLE)
        self.contacts_pub = self.create_publisher(MarkerArray, 'contacts', RELIABLE)
        self.scene_pub = self.create_publisher(MarkerArray, 'scene', RELIABLE)
        self.description_pub = self.create_publisher(String, 'robot_description', LATCHED)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', RELIABLE)
        self.camera_pub = self.create_publisher(Image, 'camera/image_raw', BEST_EFFORT) if self.camera \
            else None
        self.camera_info_pub = self.create_publisher(CameraInfo, 'camera/camera_info', BEST_EFFORT) \
            if self.camera else None

    def _make_subscriptions(self) -> None:
        """The commands, in a PolledGroup: the loop thread takes them (take_commands), no executor."""
        polled = PolledGroup()
        self._command_subs = [
            (self.create_subscription(Float64, 'synergy_command', self._on_synergy, COMMAND_QOS,
                                      callback_group=polled), self._on_synergy),
            (self.create_subscription(PoseStamped, 'wrist_pose_command', self._on_pose, COMMAND_QOS,
                                      callback_group=polled), self._on_pose),
            (self.create_subscription(TwistStamped, 'wrist_twist_command', self._on_twist, COMMAND_QOS,
                                      callback_group=polled), self._on_twist),
            # what teleop_twist_keyboard, teleop_twist_joy and Foxglove's teleop panel send: a Twist in
            # the robot's base frame (here the hand's base link)
            (self.create_subscription(Twist, 'cmd_vel', self._on_cmd_vel, COMMAND_QOS,
                                      callback_group=polled), self._on_cmd_vel)]
        self._step_sub = self.create_subscription(JointState, 'step_command', self._on_step_command, RELIABLE,
                                                  callback_group=polled)

    # ---- parameters -----------------------------------------------------------------------------
    def _declare_parameters(self) -> None:
        d = self.declare_parameter
        d('hand', 'softhand', descriptor("hand name ('softhand', 'threefinger')", read_only=True))
        d('scene', 'basket', descriptor("'table', 'shelf', 'basket' or 'balls'", read_only=True))
        d('objects', '', descriptor("comma-separated object ids, '' = scene default", read_only=True))
        d('engine', DEFAULT_ENGINE, descriptor(f"physics engine ({', '.join(repr(e) for e in ENGINES)})",
                                               read_only=True))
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
                self.loop.real_time_factor = float(p.value)
            elif p.name == 'seed':
                self.loop.seed = int(p.value)
        return SetParametersResult(successful=True)

    @property
    def explosions(self) -> int:
        return self.loop.explosions

    @property
    def last_explosion(self) -> str:
        return self.loop.last_explosion

    # ---- services: the loop answers -------------------------------------------------------------
    def _on_reset(self, request, response):
        response.success, response.message = self.loop.reset()
        return response

    def _on_step(self, request, response):
        response.success, response.message = self.loop.step()
        return response

    def _on_pause(self, request, response):
        response.message = self.loop.set_paused(request.data)
        response.success = True
        return response

    # ---- commands: messages -> the loop's inbox (called in the loop thread) ----------------------
    def _on_synergy(self, msg: Float64) -> None:
        self.inbox.put_synergy(msg.data)

    def _on_pose(self, msg: PoseStamped) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        self.inbox.put_wrist_pose(PoseCommand((p.x, p.y, p.z), (q.x, q.y, q.z, q.w), msg.header.frame_id))

    def _on_cmd_vel(self, msg: Twist) -> None:
        t, a = msg.linear, msg.angular
        self.inbox.put_twist(TwistCommand((t.x, t.y, t.z), (a.x, a.y, a.z), self.world.hand_frame))

    def _on_twist(self, msg: TwistStamped) -> None:
        t, a = msg.twist.linear, msg.twist.angular
        self.inbox.put_twist(TwistCommand((t.x, t.y, t.z), (a.x, a.y, a.z), msg.header.frame_id))

    def _on_step_command(self, msg: JointState) -> None:
        try:
            stamp, sigma, wrist = parse_step_command(msg)
        except ValueError as e:
            self.inbox.step = StepCommand(error=str(e))
            return
        self.inbox.step = StepCommand(stamp, sigma, wrist, msg.header.frame_id)

    def take_commands(self) -> bool:
        """Move waiting command messages into the inbox; True if any arrived."""
        got = False
        for sub, callback in self._command_subs:
            for msg in take_all(sub):
                callback(msg)
                got = True
        return got

    def take_step_command(self) -> None:
        msg = take_latest(self._step_sub)
        if msg is not None:
            self._on_step_command(msg)

    # ---- log lines ------------------------------------------------------------------------------
    def warn(self, text: str) -> None:
        self.get_logger().warning(text)

    def error(self, text: str) -> None:
        self.get_logger().error(text)

    def ok(self) -> bool:
        return rclpy.ok(context=self.context)

    # ---- publishing -----------------------------------------------------------------------------
    def publish_step(self, full: bool = False) -> None:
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
            self.publish_scene()
        if ev['contacts_rate'] and k % ev['contacts_rate'] == 0:
            self._publish_contacts()
        for pub, pose in ((self.grasp_pub, em.grasp_frame_pose()), (self.wrist_pub, em.base_pose())):
            m = PoseStamped()
            stamp_msg(ns, m.header.stamp)
            m.header.frame_id = WORLD_FRAME
            pose_to_msg(pose, m.pose)
            pub.publish(m)

    def publish_scene(self) -> None:
        """The scene's markers, built once per world build (a reset builds a new scene); publishing
        refreshes their stamps and the objects' poses."""
        w = self.world
        if self._scene_cache[0] is not w.scene:
            self._scene_cache = (w.scene, scene_markers(w.scene))
        arr = self._scene_cache[1]
        ns = w.sim_time_ns
        for m in arr.markers[1:]:
            stamp_msg(ns, m.header.stamp)
        for m, pose in zip((m for m in arr.markers if m.ns == 'objects'), w.object_poses()):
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

    def publish_camera(self) -> None:
        """A frame only when someone subscribes (image_transport's lazy rule): a frame costs the physics
        thread more than a control step."""
        if not (self.camera_pub.get_subscription_count() or self.camera_info_pub.get_subscription_count()):
            return
        self.camera_frames += 1
        width, height = self._camera_size
        rgb = self.world.render(width, height)
        img = Image(height=height, width=width, encoding='rgb8', is_bigendian=0, step=3 * width)
        img.header.frame_id = CAMERA_FRAME
        stamp_msg(self.world.sim_time_ns, img.header.stamp)
        img.data = rgb.tobytes()
        self.camera_pub.publish(img)
        fx, fy, cx, cy = self.world.camera_intrinsics(width, height)
        info = CameraInfo(height=height, width=width, distortion_model='plumb_bob', d=[0.0] * 5,
                          k=[fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
                          r=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                          p=[fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0])
        info.header = img.header
        self.camera_info_pub.publish(info)

    def publish_diagnostics(self, status: LoopStatus) -> None:
        st = DiagnosticStatus(name='sim_node: simulation', hardware_id=f'softhand_sim/{self.world.hand_name}',
                              level=LEVELS[status.level], message=status.message,
                              values=[KeyValue(key=k, value=v) for k, v in status.values.items()]
                              + [KeyValue(key='camera frames', value=str(self.camera_frames))])
        arr = DiagnosticArray(status=[st])
        stamp_msg(self.world.sim_time_ns, arr.header.stamp)
        self.diag_pub.publish(arr)

    def close(self) -> None:
        """Stop the loop (it closes the world)."""
        self.loop.close()


def main(args=None):
    sys.setswitchinterval(0.001)   # the executor thread gets the GIL within 1 ms of a message
    return run_node(SimNode, args, close=SimNode.close)


if __name__ == '__main__':
    main()
