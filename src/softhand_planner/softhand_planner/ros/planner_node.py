"""planner_node: MVBB grasp candidates for an object, over a standard service (thin rclpy adapter).

The algorithms live in softhand_planner.candidates.mvbb / grasp_poses (no rclpy); this node converts messages,
caches one decomposition + candidate set per (object, settings), and publishes markers. One method per
service, so a second service (database grasps filtered for a scene) is one more method.
"""

from __future__ import annotations

import math
import pathlib
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PoseArray, PoseStamped
from nav_msgs.srv import GetPlan
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from softhand_planner.candidates import grasp_poses, mvbb
from softhand_planner.scene.approach import ApproachRule
from softhand_planner.scene.scene_filter import OBJECT_CLEARANCE, rank_for_scene
from softhand_sim.poses import Pose, rotation_angle
from softhand_sim.ros.common import (
    SceneObjects,
    descriptor,
    events_executor,
    pose_from_msg,
    pose_to_msg,
    qos_latched,
    run_node,
    stamp_ns,
)

SCENE_HISTORY = 200   # object_poses kept (2 s of a lock-step simulator's, 4 s of a free one's)
MAX_POSE_DISTANCE = 100.0   # m from the world origin: a goal or start farther away is a malformed pose


def _goal(request: GetPlan.Request, object_id: str, what: str):
    """(object pose, palm pose or None) of a GetPlan request; an unset start (zero quaternion) is None:
    the ranking then has no rotation term. Raises ValueError for a missing object id or a bad goal
    (non-finite, or farther than MAX_POSE_DISTANCE from the origin: it would come back as poses there)."""
    if not object_id:
        raise ValueError(f'goal.header.frame_id must name the object ({what})')
    T_wo = pose_from_msg(request.goal.pose)
    try:
        start = pose_from_msg(request.start.pose)
    except ValueError:
        start = None
    for name, pose in (('goal', T_wo), ('start', start)):
        if pose is not None and not float(np.max(np.abs(pose.position))) <= MAX_POSE_DISTANCE:
            raise ValueError(f'{name}.pose position {pose.position.tolist()} is more than '
                             f'{MAX_POSE_DISTANCE:g} m from the origin: not a pose in this world')
    return T_wo, start


def allowed_object_dirs(object_dirs: str) -> list:
    """The folders object paths may be read from: object_dirs (':'-separated), or for '' the user's
    softhand data folder ($XDG_DATA_HOME/softhand or ~/.local/share/softhand)."""
    from softhand_planner.database.grasp_db import user_data_dir

    dirs = [d for d in object_dirs.split(':') if d.strip()] or [str(user_data_dir())]
    return [pathlib.Path(d).expanduser().resolve() for d in dirs]


def object_spec(object_id: str, object_dirs: str):
    """The ObjectSpec of a request's object: a library id, or a mesh/URDF path inside one of the
    allowed_object_dirs. Any ROS peer may send a request, so a path outside those folders is refused
    before anything reads it (ValueError)."""
    from softhand_sim.world.user_objects import is_object_path, user_object

    if is_object_path(object_id):
        real = pathlib.Path(object_id).expanduser().resolve()
        allowed = allowed_object_dirs(object_dirs)
        if not any(real.is_relative_to(d) for d in allowed):
            raise ValueError(f'object path {object_id!r} is not inside object_dirs '
                             f'({", ".join(map(str, allowed))}): only library ids and files there are read')
        return user_object(str(real))
    return user_object(object_id)


def parameter_problem(name: str, value) -> str | None:
    """Why a planner parameter value cannot be used (None: it can). The rules the descriptors cannot
    state: box_order and scene are names from a list, grasp_db an existing grasp database ('' = the
    default location), engine one of the physics engines."""
    if name == 'engine':
        from softhand_sim.engine import ENGINES

        if value not in ENGINES:
            return f'engine must be one of {", ".join(ENGINES)}, got {value!r}'
    if name == 'box_order' and value not in mvbb.BOX_ORDERS:
        return f'box_order must be one of {", ".join(mvbb.BOX_ORDERS)}, got {value!r}'
    if name == 'scene':
        from softhand_sim.world.scenes import SCENE_NAMES

        if value not in SCENE_NAMES:
            return f'scene must be one of {", ".join(SCENE_NAMES)}, got {value!r}'
    if name == 'grasp_db' and value:
        from softhand_planner.database.grasp_db import GraspDB

        try:
            with GraspDB(value, readonly=True):
                pass
        except Exception as exc:  # noqa: BLE001 -- any failure to open is the reason to refuse it
            return f'grasp_db {value!r} cannot be used: {exc}'
    return None


def _fill_plan(response: GetPlan.Response, poses) -> None:
    for pose in poses:
        response.plan.poses.append(PoseStamped(header=response.plan.header, pose=pose_to_msg(pose)))


class PlannerNode(Node):
    """Ranked MVBB grasp candidates for library objects.

    Services: ``filter_grasps`` (nav_msgs/srv/GetPlan): the same request; returns the object's
    successful database grasps (``grasp_db``) whose hand is collision-free in ``scene`` (open and closed at
    ``closed_sigma``, closed and raised by the scene's lift, along the approach the task flies:
    softhand_planner.scene.approach with ``approach_distance``), world frame, best first (quality,
    rotation distance);
    with ``avoid_objects`` those also clear of the other objects first, as the ``object_poses`` message
    of the goal's stamp shows them (the newest at or before it: what the task saw when it asked).
    ``plan_grasps`` (nav_msgs/srv/GetPlan): goal.header.frame_id = object id (library id or
    a mesh/URDF path inside object_dirs), goal.pose = object pose in ``world_frame``, start.pose =
    current palm (H) pose (used to break near-ties: rotation distance). Returns plan.poses = candidate
    H poses in the world frame, best first; an empty plan on any error, whose reason goes to
    /diagnostics and the log.
    Publishers: ``planner_markers`` (visualization_msgs/MarkerArray, transient local): boxes and
    candidate palm frames of the last request; ``/diagnostics`` (diagnostic_msgs/DiagnosticArray);
    ``planner_progress`` (std_msgs/Header: the goal's stamp and object id) as a request's work goes on,
    the sign of life a client's timeout counts from.
    Parameters: hand (read-only), object_dirs (read-only), t, area_gain (0 = off), min_volume (0 = off),
    min_points, lookahead, box_order, n_boxes, samples_per_box, seed, cloud_points, offset,
    rotation_weight, max_markers, world_frame (read-only), grasp_db, scene, engine (read-only),
    approach_distance,
    closed_sigma, clearance, avoid_objects, object_clearance.
    Subscriptions: ``scene`` (visualization_msgs/MarkerArray, sim_node's: the objects' ids) and
    ``object_poses`` (geometry_msgs/PoseArray: their poses), whose other objects filter_grasps treats as
    obstacles (their MVBB boxes) with ``avoid_objects``.
    """

    def __init__(self, **kwargs):
        super().__init__('planner_node', **kwargs)
        self._declare_parameters()
        for name in ('box_order', 'scene', 'grasp_db', 'engine'):
            problem = parameter_problem(name, self.get_parameter(name).value)
            if problem is not None:
                raise ValueError(f'planner_node: {problem}')
        self.add_on_set_parameters_callback(self._on_set_parameters)

        from softhand_sim.hand.model import load_hand_model
        self._hand = load_hand_model(self.get_parameter('hand').value)
        self._lock = threading.Lock()
        self._cache: dict = {}
        latched = qos_latched()
        self._markers = self.create_publisher(MarkerArray, 'planner_markers', latched)
        self._diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._progress = self.create_publisher(Header, 'planner_progress', 10)
        self._scene = SceneObjects(history=SCENE_HISTORY)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(MarkerArray, 'scene', self._on_scene, reliable)
        self.create_subscription(PoseArray, 'object_poses', self._on_object_poses, reliable)
        self.create_service(GetPlan, 'plan_grasps', self._on_plan_grasps)
        self.create_service(GetPlan, 'filter_grasps', self._on_filter_grasps)
        self.get_logger().info(f'planner_node ready (hand {self._hand.name})')

    def _declare_parameters(self) -> None:
        self.declare_parameter('hand', 'softhand',
            descriptor('hand name (softhand_sim.hand) for the collision checks', read_only=True))
        self.declare_parameter('world_frame', 'world',
            descriptor('frame of goal.pose and of the returned poses', read_only=True))
        self.declare_parameter('t', 0.8, descriptor('MVBB: split while (V1+V2)/V < t', 0.05, 1.0))
        self.declare_parameter('area_gain', 0.0,
            descriptor('MVBB guard: cut cost < gain (0 = off)', 0.0, 1.0))
        self.declare_parameter('min_volume', 5e-6, descriptor('MVBB guard: child m^3 (0 = off)', 0.0, 1e-2))
        self.declare_parameter('min_points', 3,
            descriptor('MVBB guard: points per split side', 1, 1000, integer=True))
        self.declare_parameter('lookahead', 1,
            descriptor('MVBB: levels to look past a split', 0, 3, integer=True))
        self.declare_parameter('box_order', 'outermost', descriptor('box order: outermost | largest | tree'))
        self.declare_parameter('n_boxes', 5,
            descriptor('boxes used for candidates (paper: 5)', 1, 32, integer=True))
        self.declare_parameter('samples_per_box', 40,
            descriptor('free samples per box (paper: 40)', 1, 500, integer=True))
        self.declare_parameter('seed', 0,
            descriptor('random seed of cloud and samples', 0, 2147483647, integer=True))
        self.declare_parameter('cloud_points', 3000,
            descriptor('surface points sampled per object', 100, 200000, integer=True))
        self.declare_parameter('offset', 0.005, descriptor('H distance outside the box face (m)', 0.0, 0.05))
        self.declare_parameter('rotation_weight', 0.1, descriptor(
            'ranking: score - weight * rotation distance to start (rad/pi)', 0.0, 10.0))
        self.declare_parameter('object_dirs', '', descriptor(
            "':'-separated folders whose mesh/URDF files a request may name by path ('' = the user's "
            'softhand data folder)', read_only=True))
        self.declare_parameter('max_markers', 200,
            descriptor('candidate frames drawn', 0, 1000, integer=True))
        # filter_grasps: the grasp database and the scene whose fixtures are the environment
        self.declare_parameter('grasp_db', '',
            descriptor('grasp database file ("" = the default location, grasp_db.default_db_path)'))
        self.declare_parameter('scene', 'shelf',
            descriptor('scene whose fixture boxes filter_grasps checks against: table, shelf or basket'))
        self.declare_parameter('engine', 'pybullet', descriptor(
            'filter_grasps: whose trial labels it serves (pybullet | mujoco); a grasp another engine '
            'dropped comes after the others', read_only=True))
        self.declare_parameter('approach_distance', 0.10,
            descriptor('straight approach checked (m)', 0.0, 0.5))
        self.declare_parameter('closed_sigma', 1.0,
            descriptor('synergy of the closed hand checked', 0.0, 1.0))
        # the grasp trial tolerates the open hand 2 mm into its support plane; a grasp of an object lying
        # on a shelf board touches that board just as much, so the shelf needs the same tolerance
        self.declare_parameter('clearance', 0.0, descriptor(
            'filter_grasps: fixture boxes grown by this (m; negative tolerates that much contact)',
            -0.01, 0.05))
        # the other objects of the scene are obstacles too (their MVBB boxes at the poses sim_node's
        # scene topic shows): a grasp whose hand lands on a neighbour is not offered
        self.declare_parameter('avoid_objects', True,
            descriptor('filter_grasps: also check the hand against the other objects of the scene topic'))
        self.declare_parameter('object_clearance', OBJECT_CLEARANCE, descriptor(
            'filter_grasps: neighbours\' boxes grown by this (m; negative lets the hand press into a light '
            'neighbour that much)', -0.05, 0.05))

    def _on_scene(self, msg: MarkerArray) -> None:
        with self._lock:
            self._scene.on_scene(msg)      # the objects' ids

    def _on_object_poses(self, msg: PoseArray) -> None:
        with self._lock:
            self._scene.on_poses(msg)

    def scene_objects(self, stamp_ns: int = 0) -> dict:
        """The objects as object_poses showed them for a request: the newest stamped at or before
        stamp_ns (what the task saw when it asked, for a world that has moved on since), the latest
        for an unstamped request (0) or an older stamp than any kept."""
        with self._lock:
            return self._scene.at(stamp_ns)

    # ---- parameters ----
    def _on_set_parameters(self, params) -> SetParametersResult:
        for p in params:
            problem = parameter_problem(p.name, p.value)
            if problem is not None:
                return SetParametersResult(successful=False, reason=problem)
        with self._lock:
            self._cache.clear()          # any planning parameter change invalidates cached candidates
        return SetParametersResult(successful=True)

    def _settings(self) -> dict:
        g = {n: self.get_parameter(n).value for n in (
            't', 'area_gain', 'min_volume', 'min_points', 'lookahead', 'box_order', 'n_boxes',
            'samples_per_box', 'seed', 'cloud_points', 'offset', 'rotation_weight', 'max_markers')}
        return g

    # ---- the core, rclpy-free apart from logging ----
    def plan(self, object_id: str, settings: dict):
        """(boxes, candidates) for an object in its frame, cached per object and settings."""
        key = (object_id, tuple(sorted(settings.items())))
        with self._lock:
            if key in self._cache:
                return self._cache[key]
        obj = object_spec(object_id, self.get_parameter('object_dirs').value)
        points = obj.surface_points(settings['cloud_points'], seed=settings['seed'])
        boxes = mvbb.decompose(points, t=settings['t'], area_gain=settings['area_gain'] or None,
                               min_volume=settings['min_volume'] or None, min_points=settings['min_points'],
                               lookahead=settings['lookahead'], order=settings['box_order'])
        cands = grasp_poses.candidates(obj, self._hand, n_boxes=settings['n_boxes'],
                                       samples_per_box=settings['samples_per_box'], seed=settings['seed'],
                                       offset=settings['offset'], boxes=boxes, points=points)
        with self._lock:
            self._cache[key] = (boxes, cands)
        return boxes, cands

    # ---- services ----
    def _on_plan_grasps(self, request: GetPlan.Request, response: GetPlan.Response) -> GetPlan.Response:
        world = self.get_parameter('world_frame').value
        response.plan.header.frame_id = world
        response.plan.header.stamp = self.get_clock().now().to_msg()
        object_id = request.goal.header.frame_id.strip()
        t0 = time.perf_counter()
        self._progress.publish(Header(stamp=request.goal.header.stamp, frame_id=object_id))
        try:
            T_wo, start = _goal(request, object_id, 'a library id or a mesh path')
            s = self._settings()
            boxes, cands = self.plan(object_id, s)
            self._progress.publish(Header(stamp=request.goal.header.stamp, frame_id=object_id))
            world_poses = [T_wo * c.pose for c in cands]
            keys = [c.score - (s['rotation_weight'] * rotation_angle(p.quaternion, start.quaternion) / math.pi
                               if start is not None else 0.0) for c, p in zip(cands, world_poses)]
            order = np.argsort(-np.asarray(keys), kind='stable')
            _fill_plan(response, [world_poses[i] for i in order])
            drawn = [world_poses[i] for i in order][:s['max_markers']]
            self._publish_markers(T_wo, boxes[:s['n_boxes']], drawn)
            self._report(DiagnosticStatus.OK, object_id, f'{len(cands)} candidates on {len(boxes)} boxes',
                         time.perf_counter() - t0, len(cands))
        except Exception as exc:  # noqa: BLE001 -- every bad request is an error reply, never a crash
            self.get_logger().error(f'plan_grasps({object_id!r}) failed: {exc}')
            response.plan.poses = []
            self._report(DiagnosticStatus.ERROR, object_id, f'{type(exc).__name__}: {exc}',
                         time.perf_counter() - t0, 0)
        return response

    def _on_filter_grasps(self, request: GetPlan.Request, response: GetPlan.Response) -> GetPlan.Response:
        """Database grasps of goal's object that are collision-free in the scene (scene_filter)."""
        from softhand_planner.database.grasp_db import GraspDB
        from softhand_sim.world.scenes import build_scene

        response.plan.header.frame_id = self.get_parameter('world_frame').value
        response.plan.header.stamp = self.get_clock().now().to_msg()
        object_id = request.goal.header.frame_id.strip()
        t0 = time.perf_counter()
        status = DiagnosticStatus(name='planner_node: filter_grasps', hardware_id=self._hand.name)

        def progress():
            self._progress.publish(Header(stamp=request.goal.header.stamp, frame_id=object_id))
        progress()
        try:
            T_wo, start = _goal(request, object_id, 'a library id')
            spec = object_spec(object_id, self.get_parameter('object_dirs').value)
            with GraspDB(self.get_parameter('grasp_db').value or None, readonly=True,
                         engine=self.get_parameter('engine').value) as db:
                stored = db.grasps(db.stored_id(spec, self._hand.name), self._hand.name,
                                   mesh_hash=spec.mesh_hash, hand_hash=self._hand.params_hash)
            progress()
            scene = build_scene(self.get_parameter('scene').value, objects=[])
            others = {}
            if self.get_parameter('avoid_objects').value:
                seen = self.scene_objects(stamp_ns(request.goal.header.stamp))
                others = {k: p for k, p in seen.items() if k != object_id}
            kept, clear = rank_for_scene(
                self._hand, scene.fixture_boxes(), spec, stored, T_wo, start, neighbours=others,
                object_clearance=self.get_parameter('object_clearance').value, object_id=object_id,
                approach=ApproachRule.for_scene(scene, self.get_parameter('approach_distance').value),
                lift=scene.lift, progress=progress,
                closed_sigma=self.get_parameter('closed_sigma').value,
                clearance=self.get_parameter('clearance').value,
                rotation_weight=self.get_parameter('rotation_weight').value)
            _fill_plan(response, [g.pose for g in kept])
            status.level = DiagnosticStatus.OK
            status.message = (f'{len(kept)} of {len(stored)} successful grasps are free of the scene\'s '
                              f'fixtures, {clear} of them also of {len(others)} other objects (first)')
        except Exception as exc:  # noqa: BLE001 -- every bad request is an error reply, never a crash
            self.get_logger().error(f'filter_grasps({object_id!r}) failed: {exc}')
            response.plan.poses = []
            status.level, status.message = DiagnosticStatus.ERROR, f'{type(exc).__name__}: {exc}'
        status.values = [KeyValue(key='object', value=object_id),
                         KeyValue(key='grasps', value=str(len(response.plan.poses))),
                         KeyValue(key='seconds', value=f'{time.perf_counter() - t0:.3f}')]
        self._diag.publish(DiagnosticArray(header=response.plan.header, status=[status]))
        return response

    # ---- outputs ----
    def _report(self, level, object_id, message, seconds, count) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus(level=level, name='planner_node: plan_grasps', message=message,
                              hardware_id=self._hand.name)
        st.values = [KeyValue(key='object', value=object_id), KeyValue(key='candidates', value=str(count)),
                     KeyValue(key='seconds', value=f'{seconds:.3f}')]
        arr.status = [st]
        self._diag.publish(arr)

    def _publish_markers(self, T_wo: Pose, boxes, poses) -> None:
        world = self.get_parameter('world_frame').value
        arr = MarkerArray()
        clear = Marker(action=Marker.DELETEALL)
        clear.header.frame_id = world
        arr.markers.append(clear)
        for k, b in enumerate(boxes):
            m = Marker(ns='mvbb', id=k, type=Marker.CUBE, action=Marker.ADD)
            m.header.frame_id = world
            m.pose = pose_to_msg(T_wo * b.pose())
            m.scale.x, m.scale.y, m.scale.z = (max(float(e), 1e-4) for e in b.extents)
            m.color.r, m.color.g, m.color.b, m.color.a = 0.2, 0.6, 1.0, 0.35
            arr.markers.append(m)
        axes = Marker(ns='candidates', id=0, type=Marker.LINE_LIST, action=Marker.ADD)
        axes.header.frame_id = world
        axes.pose.orientation.w = 1.0
        axes.scale.x = 0.002
        for p in poses:          # x red, y green, z (approach) blue, 3 cm each
            r = p.rotation()
            for j, rgb in enumerate(((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))):
                end = p.position + 0.03 * r[:, j]
                a, b = p.position, end
                axes.points += [Point(x=float(a[0]), y=float(a[1]), z=float(a[2])),
                                Point(x=float(b[0]), y=float(b[1]), z=float(b[2]))]
                c = ColorRGBA(r=rgb[0], g=rgb[1], b=rgb[2], a=1.0)
                axes.colors += [c, c]
        if poses:
            arr.markers.append(axes)
        self._markers.publish(arr)


def main(args=None):
    return run_node(PlannerNode, args, executor_factory=events_executor)


if __name__ == '__main__':
    main()
