"""Scenes: the table, the 2016 competition shelf with its box, and the hand-in-hand basket.

A scene is plain data: fixture boxes (static, world frame), the objects with their initial poses, the
regions where objects may be placed or dropped, and the start pose of the hand's grasp frame H. The
geometry and the seeded placement are pure numpy (planners read ``Scene.fixture_boxes()`` for their
collision checks); only ``Scene.spawn`` touches pybullet.

World frame: z up, the floor at z = 0, the hand starts near the origin looking along +x (shelf) or down
(table, basket). Competition numbers (reference competition.md): the shelf's inner size is 0.3 (depth x)
x 0.5 (width y) x 0.3 (height z) m, its bottom 0.5 m above the floor, its front 0.8 m in front of the
start, with a 4 cm lip at the front; the box to fill is 0.5 x 0.5 x 0.3 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from softhand_sim.poses import Pose, matrix_to_quat

SCENE_NAMES = ('table', 'shelf', 'basket', 'balls')

WALL = 0.02            # fixture wall thickness (m)
DROP_GAP = 0.002       # objects start this far above their support, so they never start in contact
FIXTURE_FRICTION = 0.5  # the 2016 ground-plane friction

# The shelf (competition.md): inner box [x0, x0 + depth] x [-w/2, w/2] x [z0, z0 + h].
SHELF_FRONT_X = 0.8
SHELF_INNER = (0.3, 0.5, 0.3)
SHELF_BOTTOM_Z = 0.5
SHELF_LIP_HEIGHT = 0.04
SLIDE_ENTRY_GAP = 0.16   # m, a slid approach starts with H this far in front of the shelf
LIP_CLEAR = SHELF_LIP_HEIGHT + 0.01    # m a held object rises to leave the shelf over its lip
BOX_OUTER = (0.5, 0.5, 0.3)

# Preferred objects per scene (used when present in the object library; the rest is filled from it).
_SHELF_OBJECTS = ('large_clamp', 'soap_bar', 'power_drill', 'cracker_box', 'book')
# Shelf yaws (rad) per object, about the rest pose: the hand comes from the front (-x) or from above
# within the 0.3 m height, so each object shows the face its feasible grasps need. Long axis along the
# depth x: the cracker box's 60 mm face toward the hand (a front grasp with the fingers up), the soap
# bar and the clamp under a top grasp with the fingers along their length; the drill's grip side to
# world +y, where the database's side grasps of the grip come from (SHELF_FACE_MIDDLE below).
# Objects not listed take any multiple of 90 deg.
SHELF_YAWS = {'cracker_box': (0.0, math.pi), 'soap_bar': (0.0, math.pi), 'large_clamp': (0.0, math.pi),
              'power_drill': (-0.5 * math.pi,), 'book': (0.0, math.pi)}
# Objects whose grasps need the side the yaw above turns to world +y (the drill's side grasps of its
# grip: from its chuck's side the body overhangs the grip and the hand has no way in): one that stands
# in the left half (y > 0) is turned a half turn, so that side faces the shelf's middle and not the
# wall 3 cm away, where no hand reaches it. The same footprint, so the other objects' placement does
# not change.
SHELF_FACE_MIDDLE = ('power_drill',)
SHELF_OBJECT_GAP = 0.004   # m between objects (and to the walls) at placement
# Room (m) kept around an object from every other one: the front grasps of the tall thin objects wrap
# the fingers round their sides (finger 14 mm thick)
SHELF_CLEARANCES = {'book': 0.02, 'cracker_box': 0.02}
# Wall gaps (m) per object, (side walls, back wall): a top grasp of the small soap bar, and a front
# grasp of the cracker box with the fingers up, need the hand's width (16 cm across the palm) beside
# them, which an object pushed against a side wall does not leave; the drill's grasps wrap its grip with
# the fingers behind it (deeper than 0.98 m the back wall stops every one). (The drill's side grasps
# want 5 cm from a side wall too, but then the five objects rarely fit.) A seed whose objects do not
# fit with the gaps is placed without them.
SHELF_WALL_GAPS = {'soap_bar': (0.06, 0.0), 'cracker_box': (0.03, 0.0), 'book': (0.05, 0.0),
                   'power_drill': (0.0, 0.10)}
_BASKET_OBJECTS = ('water_bottle', 'hammer', 'mug', 'banana', 'tomato_soup_can', 'tennis_ball',
                   'foam_brick', 'large_marker', 'rubiks_cube', 'tuna_can')


class SceneError(ValueError):
    """A scene that cannot be built: an unknown name, objects that do not fit, bad poses."""


class PlacementError(SceneError):
    """No collision-free placement was found for an object in its region. ``final``: retrying with
    other random draws cannot help (an object taller than the region)."""

    def __init__(self, message: str, final: bool = False):
        super().__init__(message)
        self.final = final


def _yaw_quaternion(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)])


def _frame_quaternion(x_axis, z_axis) -> np.ndarray:
    """Quaternion of the frame with the given x and z axes (y = z x x, right-handed)."""
    x = np.asarray(x_axis, dtype=float)
    z = np.asarray(z_axis, dtype=float)
    m = np.column_stack([x, np.cross(z, x), z])
    return matrix_to_quat(m)


# Grasp frame H orientations: palm facing +x with fingers up (shelf), palm facing down with fingers
# along +x (table, basket). See the H convention in the API contract (z out of the palm, y along fingers).
H_FORWARD = _frame_quaternion((0.0, 1.0, 0.0), (1.0, 0.0, 0.0))
H_DOWN = _frame_quaternion((0.0, 1.0, 0.0), (0.0, 0.0, -1.0))


@dataclass(frozen=True)
class FixtureBox:
    """A static box of the environment: full extents ``size`` (x, y, z) about its centre ``pose``."""

    name: str
    size: tuple
    pose: Pose
    color: tuple = (0.6, 0.45, 0.3, 1.0)

    @classmethod
    def from_bounds(cls, name: str, lo, hi, color=(0.6, 0.45, 0.3, 1.0)) -> FixtureBox:
        """An axis-aligned box spanning the world-frame corners lo..hi."""
        lo = np.asarray(lo, dtype=float)
        hi = np.asarray(hi, dtype=float)
        if np.any(hi <= lo):
            raise SceneError(f'fixture {name!r}: empty bounds {lo.tolist()}..{hi.tolist()}')
        return cls(name, tuple(map(float, hi - lo)), Pose(0.5 * (lo + hi)), tuple(color))

    def matrix(self) -> np.ndarray:
        return self.pose.matrix()

    def half_extents(self) -> np.ndarray:
        return 0.5 * np.asarray(self.size, dtype=float)

    def contains(self, points, margin: float = 0.0) -> np.ndarray:
        """Boolean mask of world points inside the box grown by margin."""
        local = self.pose.inverse().transform_points(np.atleast_2d(points))
        return np.all(np.abs(local) <= self.half_extents() + margin, axis=1)


@dataclass(frozen=True)
class Region:
    """An axis-aligned placement region: a support surface at ``z`` and the free height above it."""

    name: str
    x: tuple
    y: tuple
    z: float
    height: float
    stacking: bool = False   # objects may go in layers (a basket); otherwise one layer only
    margin: float = 0.01     # clearance between objects and to the region's edges (m)
    # None: uniform random yaw; else yaw = k * 90 deg + uniform(-jitter, jitter), objects roughly
    # square to the region (a packed shelf; fully random yaw cannot fit the five competition objects)
    yaw_jitter: float | None = None

    def contains_xy(self, xy, margin: float = 0.0) -> np.ndarray:
        xy = np.atleast_2d(xy)
        return ((xy[:, 0] >= self.x[0] + margin) & (xy[:, 0] <= self.x[1] - margin)
                & (xy[:, 1] >= self.y[0] + margin) & (xy[:, 1] <= self.y[1] - margin))

    def centre(self) -> np.ndarray:
        return np.array([0.5 * (self.x[0] + self.x[1]), 0.5 * (self.y[0] + self.y[1]), self.z])


@dataclass(frozen=True)
class Footprint:
    """An object's placement footprint in its rest placement (rest_pose applied, base on z = 0):
    the xy bounding rectangle (centre, half sizes) and the height."""

    centre: tuple
    half: tuple
    height: float

    @classmethod
    def of(cls, obj) -> Footprint:
        verts = obj.rest_pose().transform_points(np.asarray(obj.mesh.vertices, dtype=float))
        lo, hi = verts.min(axis=0), verts.max(axis=0)
        return cls(tuple(0.5 * (lo[:2] + hi[:2])), tuple(0.5 * (hi[:2] - lo[:2])), float(hi[2] - lo[2]))


def _rect_corners(x: float, y: float, yaw: float, half) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float) * np.asarray(half)
    return local @ np.array([[c, s], [-s, c]]) + (x, y)


def rectangles_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test of two convex quadrilaterals given by their 4 corners (2D)."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.column_stack([-edges[:, 1], edges[:, 0]])
        pa, pb = a @ normals.T, b @ normals.T
        if np.any((pa.max(axis=0) < pb.min(axis=0)) | (pb.max(axis=0) < pa.min(axis=0))):
            return False
    return True


def _gap_pair(g) -> tuple:
    if g is None:
        return 0.0, 0.0
    if isinstance(g, (int, float)):
        return float(g), 0.0
    try:
        side, back = (float(v) for v in g)
    except (TypeError, ValueError):
        raise SceneError(f'a wall gap is a number or a pair (side, back) in m, got {g!r}') from None
    return side, back


def place_footprints(footprints, region: Region, rng: np.random.Generator, *, margin: float | None = None,
                     max_tries: int = 300, restarts: int = 150, names=None, yaws=None,
                     wall_gaps=None, clearances=None) -> list:
    """Seeded random collision-free placement (see _place_once); a dead end (an object that finds no
    room after the others took theirs) starts over, continuing the same random stream, up to
    ``restarts`` times, so the result stays a function of the seed. yaws: per footprint None (the
    region's rule) or a tuple of base yaws to draw from (plus the region's jitter). wall_gaps: per
    footprint the extra distances (m) kept from the region's y edges (the side walls) and from its far
    x edge (the back wall), a pair (side, back), a number (side only) or None;
    clearances: per footprint the extra distance (m) kept from every other footprint."""
    margin = region.margin if margin is None else margin
    yaws = list(yaws) if yaws is not None else [None] * len(footprints)
    gaps = [_gap_pair(g) for g in wall_gaps] if wall_gaps is not None else [(0.0, 0.0)] * len(footprints)
    clear = [float(c or 0.0) for c in clearances] if clearances is not None else [0.0] * len(footprints)
    if len(yaws) != len(footprints) or len(gaps) != len(footprints) or len(clear) != len(footprints):
        raise SceneError(f'{len(yaws)} yaw choices, {len(gaps)} wall gaps and {len(clear)} clearances '
                         f'given for {len(footprints)} footprints')
    for attempt in range(restarts + 1):
        try:
            return _place_once(footprints, region, rng, margin, max_tries, names, yaws, gaps, clear)
        except PlacementError as e:
            if attempt == restarts or e.final:
                raise


def _place_once(footprints, region: Region, rng: np.random.Generator, margin: float, max_tries: int,
                names, yaws, gaps, clear) -> list:
    """Seeded random collision-free placement of footprints in a region (competition.md: random x, y
    and yaw inside the region until collision-free). Returns one (x, y, z, yaw) per footprint: the
    rectangle centre and the support height of its layer. With region.stacking, an object that finds
    no room goes into a new layer above the tallest object of the current one; otherwise
    PlacementError."""
    # one loop of seeded draws whose order fixes the placement of a seed: kept whole so that no
    # refactor changes which draw an object gets
    names = list(names) if names is not None else [f'object {k}' for k in range(len(footprints))]
    placed = []                       # (corners grown by the object's clearance, layer index)
    layer_z = [region.z]              # support height of every layer
    layer_top = [region.z]
    out = [None] * len(footprints)
    # largest footprints first (better packing); results stay in the input order
    order = sorted(range(len(footprints)), key=lambda k: -footprints[k].half[0] * footprints[k].half[1])
    for k in order:
        fp, name = footprints[k], names[k]
        if fp.height > region.height:
            raise PlacementError(f'{name} is {fp.height:.3f} m tall; region {region.name!r} leaves '
                                 f'{region.height:.3f} m', final=True)
        layer = len(layer_z) - 1
        done = False
        while not done:
            z = layer_z[layer]
            if z - region.z + fp.height > region.height + 1e-9:
                raise PlacementError(f'no room for {name} in region {region.name!r}: the layers are full')
            for _ in range(max_tries):
                x = rng.uniform(region.x[0], region.x[1])
                y = rng.uniform(region.y[0], region.y[1])
                if yaws[k]:
                    j = region.yaw_jitter or 0.0
                    yaw = float(yaws[k][int(rng.integers(len(yaws[k])))]) + rng.uniform(-j, j)
                elif region.yaw_jitter is None:
                    yaw = rng.uniform(-math.pi, math.pi)
                else:
                    j = region.yaw_jitter
                    yaw = 0.5 * math.pi * int(rng.integers(4)) + rng.uniform(-j, j)
                corners = _rect_corners(x, y, yaw, fp.half)
                if not np.all(region.contains_xy(corners, margin)):
                    continue
                side, back = gaps[k]
                if side and not np.all((corners[:, 1] >= region.y[0] + side)
                                       & (corners[:, 1] <= region.y[1] - side)):
                    continue
                if back and not np.all(corners[:, 0] <= region.x[1] - back):
                    continue
                grown = _rect_corners(x, y, yaw, np.asarray(fp.half) + margin + clear[k])
                if any(lay == layer and rectangles_overlap(grown, c) for c, lay in placed):
                    continue
                own = _rect_corners(x, y, yaw, np.asarray(fp.half) + clear[k]) if clear[k] else corners
                placed.append((own, layer))
                out[k] = (x, y, z, yaw)
                layer_top[layer] = max(layer_top[layer], z + fp.height)
                done = True
                break
            if not done:
                if not region.stacking:
                    raise PlacementError(f'no collision-free placement for {name} in region '
                                         f'{region.name!r} after {max_tries} tries')
                if layer_top[layer] <= layer_z[layer]:
                    raise PlacementError(f'{name} does not fit in region {region.name!r}')
                layer_z.append(layer_top[layer] + margin)
                layer_top.append(layer_z[-1])
                layer += 1
    return out


def object_pose_from_placement(obj_or_footprint_pose: Pose, footprint: Footprint, x: float, y: float,
                               z: float, yaw: float) -> Pose:
    """World pose of an object: its rest pose, footprint centred, turned by yaw, set on (x, y, z)."""
    shift = Pose((-footprint.centre[0], -footprint.centre[1], 0.0))
    return Pose((x, y, z + DROP_GAP), _yaw_quaternion(yaw)) * shift * obj_or_footprint_pose


@dataclass
class SceneBodies:
    """The pybullet bodies of a spawned scene (in the order of Scene.fixtures and Scene.objects)."""

    client: int
    fixture_bodies: list = field(default_factory=list)
    object_bodies: list = field(default_factory=list)


@dataclass
class Scene:
    """A world to put the hand in: static fixture boxes, objects with initial poses, named regions
    (placement and drop targets) and the start pose of the grasp frame H, all in the world frame."""

    name: str
    fixtures: list
    objects: list
    object_poses: list
    regions: dict
    hand_start: Pose
    seed: int = 0
    floor: bool = True   # a floor plane at z = 0 (a fixture box 'floor' just below it)
    # the slid approach of top grasps under a ceiling (softhand_planner.scene.approach): world direction
    # into the fixture and the plane (position . slide = slide_entry) the slide starts from; None: open above
    slide: tuple | None = None
    slide_entry: float | None = None
    # m a held object must rise before it can leave (the shelf's lip): planners check the closed hand
    # raised by it against the fixtures (under the shelf's top a grasp that cannot rise is no grasp)
    lift: float = 0.0

    def fixture_boxes(self) -> list:
        """Every fixture box in the world frame (planners' environment for collision checks)."""
        return list(self.fixtures)

    def object_ids(self) -> list:
        return [o.id for o in self.objects]

    def spawn(self, client, friction: float = FIXTURE_FRICTION) -> SceneBodies:
        """Create the fixtures (static boxes) and spawn the objects at their poses in a World or pybullet
        client."""
        from softhand_sim.engine import as_world

        bodies = SceneBodies(client)
        world = as_world(client)
        for fx in self.fixtures:
            bodies.fixture_bodies.append(world.static_box(fx.half_extents(), fx.pose, friction, fx.color))
        for obj, pose in zip(self.objects, self.object_poses):
            bodies.object_bodies.append(obj.spawn(client, pose))
        return bodies


def _resolve_objects(objects, preferred, count):
    """Objects given as ids or specs; None picks the preferred library objects, filled up to count."""
    if objects is None or any(isinstance(o, str) for o in objects):
        from softhand_sim.world import objects as library  # the object library, only when ids are given
        from softhand_sim.world.user_objects import scene_object  # a file's id in a scene: its path
    if objects is None:
        available = list(library.list_objects())
        ids = [o for o in preferred if o in available]
        ids += [o for o in available if o not in ids][:max(0, count - len(ids))]
        objects = ids[:count]
    out = []
    for o in objects:
        if isinstance(o, str):
            try:
                out.append(scene_object(o))
            except (KeyError, ValueError) as exc:
                raise SceneError(f'unknown object {o!r}: {exc}') from exc
        else:
            out.append(o)
    return out


def _open_box(prefix: str, centre_xy, z0: float, outer, color) -> list:
    """Five fixture boxes of an open-top box standing on z0: bottom and four walls, outer size."""
    cx, cy = centre_xy
    ox, oy, oz = 0.5 * outer[0], 0.5 * outer[1], outer[2]
    t = 0.5 * WALL
    x0, x1, y0, y1, z1 = cx - ox, cx + ox, cy - oy, cy + oy, z0 + oz
    bounds = {
        'bottom': ((x0, y0, z0), (x1, y1, z0 + t)),
        'wall_front': ((x0, y0, z0 + t), (x0 + t, y1, z1)),
        'wall_back': ((x1 - t, y0, z0 + t), (x1, y1, z1)),
        'wall_right': ((x0 + t, y0, z0 + t), (x1 - t, y0 + t, z1)),
        'wall_left': ((x0 + t, y1 - t, z0 + t), (x1 - t, y1, z1)),
    }
    return [FixtureBox.from_bounds(f'{prefix}_{part}', lo, hi, color) for part, (lo, hi) in bounds.items()]


def _open_box_region(name: str, centre_xy, z0: float, outer, stacking: bool) -> Region:
    t = 0.5 * WALL
    cx, cy = centre_xy
    return Region(name, (cx - 0.5 * outer[0] + t, cx + 0.5 * outer[0] - t),
                  (cy - 0.5 * outer[1] + t, cy + 0.5 * outer[1] - t), z0 + t, 2.0 * outer[2], stacking)


def _floor() -> FixtureBox:
    return FixtureBox.from_bounds('floor', (-3.0, -3.0, -0.05), (3.0, 3.0, 0.0), (0.8, 0.8, 0.8, 1.0))


def _place(objects, region: Region, seed: int, object_poses, yaws=None, wall_gaps=None, clearances=None,
           face_middle=()):
    if object_poses is not None:
        if len(object_poses) != len(objects):
            raise SceneError(f'{len(object_poses)} object poses given for {len(objects)} objects')
        return [p if isinstance(p, Pose) else Pose.from_list(p) for p in object_poses]
    footprints = [Footprint.of(o) for o in objects]
    rng = np.random.default_rng(seed)
    slots = place_footprints(footprints, region, rng, names=[o.id for o in objects],
                             yaws=[(yaws or {}).get(o.id) for o in objects],
                             wall_gaps=[(wall_gaps or {}).get(o.id, 0.0) for o in objects],
                             clearances=[(clearances or {}).get(o.id, 0.0) for o in objects])
    mid = region.centre()
    slots = [(x, y, z, yaw + math.pi if o.id in face_middle and y > mid[1] else yaw)
             for o, (x, y, z, yaw) in zip(objects, slots)]
    return [object_pose_from_placement(o.rest_pose(), fp, *slot)
            for o, fp, slot in zip(objects, footprints, slots)]


TABLE_TOP_Z = 0.4
_WOOD = (0.55, 0.4, 0.25, 1.0)
_SHELF_COLOR = (0.75, 0.75, 0.7, 1.0)
_BOX_COLOR = (0.35, 0.5, 0.7, 1.0)


def _table(x=(0.2, 1.0), y=(-0.6, 0.6)) -> FixtureBox:
    return FixtureBox.from_bounds('table', (x[0], y[0], 0.0), (x[1], y[1], TABLE_TOP_Z), _WOOD)


def table_scene(objects=None, seed: int = 0, object_poses=None) -> Scene:
    """A 0.8 x 1.2 m table, top 0.4 m up, with the given objects (seeded placement or given poses)."""
    objs = _resolve_objects(objects, (), 3)
    region = Region('table', (0.35, 0.85), (-0.45, 0.45), TABLE_TOP_Z, 1.0)
    return Scene('table', [_floor(), _table()], objs, _place(objs, region, seed, object_poses),
                 {'table': region}, Pose((0.6, 0.0, TABLE_TOP_Z + 0.35), H_DOWN), seed)


def shelf_scene(objects=None, seed: int = 0, object_poses=None) -> Scene:
    """The competition shelf with its front lip, objects at seeded random collision-free poses on the
    shelf bottom, and the 0.5 x 0.5 x 0.3 m box on the floor to the left of the start."""
    d, w, h = SHELF_INNER
    x0, x1, hw, t = SHELF_FRONT_X, SHELF_FRONT_X + d, 0.5 * w, WALL
    z0, z1 = SHELF_BOTTOM_Z, SHELF_BOTTOM_Z + h
    c = _SHELF_COLOR
    fixtures = [
        _floor(),
        FixtureBox.from_bounds('shelf_base', (x0, -hw - t, 0.0), (x1 + t, hw + t, z0), c),
        FixtureBox.from_bounds('shelf_back', (x1, -hw - t, z0), (x1 + t, hw + t, z1 + t), c),
        FixtureBox.from_bounds('shelf_side_right', (x0, -hw - t, z0), (x1, -hw, z1), c),
        FixtureBox.from_bounds('shelf_side_left', (x0, hw, z0), (x1, hw + t, z1), c),
        FixtureBox.from_bounds('shelf_top', (x0, -hw - t, z1), (x1, hw + t, z1 + t), c),
        FixtureBox.from_bounds('shelf_lip', (x0, -hw, z0), (x0 + t, hw, z0 + SHELF_LIP_HEIGHT), c),
    ]
    box_xy = (0.3, 0.65)
    fixtures += _open_box('box', box_xy, 0.0, BOX_OUTER, _BOX_COLOR)
    shelf = Region('shelf', (x0 + t, x1), (-hw, hw), z0, h - DROP_GAP, margin=SHELF_OBJECT_GAP,
                   yaw_jitter=0.1)
    regions = {'shelf': shelf, 'box': _open_box_region('box', box_xy, 0.0, BOX_OUTER, True)}
    objs = _resolve_objects(objects, _SHELF_OBJECTS, 5)
    try:
        poses = _place(objs, shelf, seed, object_poses, SHELF_YAWS, SHELF_WALL_GAPS, SHELF_CLEARANCES,
                       SHELF_FACE_MIDDLE)
    except PlacementError:   # the gaps leave too little room for this seed: the same seed, no gaps
        poses = _place(objs, shelf, seed, object_poses, SHELF_YAWS, face_middle=SHELF_FACE_MIDDLE)
    # top grasps slide in under the shelf's top from a pre-grasp whose whole hand (H to fingertip
    # 0.15 m) is in front of the shelf
    return Scene('shelf', fixtures, objs, poses, regions, Pose((0.0, 0.0, z0 + 0.5 * h), H_FORWARD), seed,
                 slide=(1.0, 0.0, 0.0), slide_entry=x0 - SLIDE_ENTRY_GAP, lift=LIP_CLEAR)


BASKET_OUTER = (0.5, 0.4, 0.15)
TARGET_OUTER = (0.2, 0.2, 0.08)
TARGET_Y = (-0.45, -0.15, 0.15, 0.45)


def basket_scene(objects=None, seed: int = 0, object_poses=None) -> Scene:
    """Hand-in-hand pick and place: a basket of ten objects on a table and four target boxes."""
    table = _table((0.2, 1.2), (-0.65, 0.65))
    basket_xy = (0.5, 0.0)
    fixtures = [_floor(), table] + _open_box('basket', basket_xy, TABLE_TOP_Z, BASKET_OUTER, _WOOD)
    regions = {'basket': _open_box_region('basket', basket_xy, TABLE_TOP_Z, BASKET_OUTER, True)}
    for k, y in enumerate(TARGET_Y):
        fixtures += _open_box(f'target_{k}', (0.95, y), TABLE_TOP_Z, TARGET_OUTER, _BOX_COLOR)
        regions[f'target_{k}'] = _open_box_region(f'target_{k}', (0.95, y), TABLE_TOP_Z, TARGET_OUTER, True)
    objs = _resolve_objects(objects, _BASKET_OBJECTS, 10)
    return Scene('basket', fixtures, objs, _place(objs, regions['basket'], seed, object_poses), regions,
                 Pose((0.5, 0.0, TABLE_TOP_Z + 0.4), H_DOWN), seed)


# The ball task (competition.md, task 1): 20 balls in a 0.45 x 0.45 x 0.25 m box with a divider of half
# its height, to be moved into a second box. The reference gives neither the boxes' places nor the
# divider's direction: both boxes stand on the floor side by side, 0.15 m apart, in front of the hand's
# start, the second box as large as the first, and the divider runs along x (halves left and right).
BALLS = 20
BALLS_BOX_OUTER = (0.45, 0.45, 0.25)
BALLS_START_XY = (0.6, 0.3)
BALLS_TARGET_XY = (0.6, -0.3)
BALLS_SETTLE_TIME = 2.0   # s of pybullet time the dropped balls get to come to rest (the scene's poses)
BALL_GAP = 0.003          # m between a ball and the walls or the balls it is dropped beside


def balls_scene(objects=None, seed: int = 0, object_poses=None) -> Scene:
    """The ball task: ``BALLS`` balls of seeded sizes (library ``ball_070`` .. ``ball_120``, copies
    ``ball_085#3``) dropped into the two halves of the start box and left to come to rest; the target
    box beside it. objects: ball ids (library or copies), default the seeded draw."""
    from softhand_sim.world import objects as library

    rng = np.random.default_rng(seed)
    if objects is None:
        kinds = rng.choice(np.array(library.BALL_IDS), BALLS)
        objects = [f'{k}{library.COPY_MARK}{n}' for n, k in enumerate(kinds)]
    objs = _resolve_objects(list(objects), (), len(objects))
    fixtures = [_floor()] + _open_box('start', BALLS_START_XY, 0.0, BALLS_BOX_OUTER, _WOOD)
    cx, cy = BALLS_START_XY
    inner = 0.5 * BALLS_BOX_OUTER[0] - WALL
    fixtures.append(FixtureBox.from_bounds('start_divider', (cx - inner, cy - 0.5 * WALL, 0.0),
                                           (cx + inner, cy + 0.5 * WALL, 0.5 * BALLS_BOX_OUTER[2]), _WOOD))
    fixtures += _open_box('box', BALLS_TARGET_XY, 0.0, BALLS_BOX_OUTER, _BOX_COLOR)
    regions = {'start': _open_box_region('start', BALLS_START_XY, 0.0, BALLS_BOX_OUTER, True),
               'box': _open_box_region('box', BALLS_TARGET_XY, 0.0, BALLS_BOX_OUTER, True)}
    if object_poses is None:
        object_poses = _settled(fixtures, objs, _drop_balls(objs, regions['start'], rng)) if objs else []
    poses = _place(objs, regions['start'], seed, object_poses)
    hand_start = Pose((0.6, 0.0, BALLS_BOX_OUTER[2] + 0.35), H_DOWN)
    return Scene('balls', fixtures, objs, poses, regions, hand_start, seed)


def _drop_balls(objs, region: Region, rng: np.random.Generator) -> list:
    """Seeded drop points: each ball over a random point of its half of the region (alternate halves,
    split at the region's middle in y), lowered until it rests on the bottom or on a ball dropped
    before it."""
    placed = []   # (centre, radius)
    mid = 0.5 * (region.y[0] + region.y[1])
    for k, obj in enumerate(objs):
        r = 0.5 * float(max(obj.extents))
        lo_y, hi_y = (region.y[0], mid - 0.5 * WALL) if k % 2 == 0 else (mid + 0.5 * WALL, region.y[1])
        x = rng.uniform(region.x[0] + r + BALL_GAP, region.x[1] - r - BALL_GAP)
        y = rng.uniform(lo_y + r + BALL_GAP, hi_y - r - BALL_GAP)
        z = region.z + r
        for c, rc in placed:
            d = math.hypot(x - c[0], y - c[1])
            reach = r + rc + BALL_GAP
            if d < reach:
                z = max(z, c[2] + math.sqrt(reach * reach - d * d))
        placed.append(((x, y, z), r))
    return [Pose(c) for c, _ in placed]


_SETTLED: dict = {}


def _settled(fixtures, objs, drops) -> list:
    """Where the balls dropped at ``drops`` come to rest among the fixtures (pybullet, through the
    engine boundary), so that a run starts from still balls: the same drops give the same poses."""
    key = (tuple(o.id for o in objs), tuple(tuple(np.round(p.position, 9)) for p in drops))
    if key not in _SETTLED:
        from softhand_sim.engine import make_world

        world = make_world('pybullet')
        try:
            for fx in fixtures:
                world.static_box(fx.half_extents(), fx.pose, FIXTURE_FRICTION, fx.color)
            bodies = [o.spawn(world, p, visual=False) for o, p in zip(objs, drops)]
            for _ in range(int(round(BALLS_SETTLE_TIME / world.physics_dt))):
                world.step()
            _SETTLED[key] = [world.body_frame_pose(b) for b in bodies]
        finally:
            world.close()
    return list(_SETTLED[key])


_BUILDERS = {'table': table_scene, 'shelf': shelf_scene, 'basket': basket_scene, 'balls': balls_scene}


def build_scene(name: str, objects=None, seed: int = 0, object_poses=None) -> Scene:
    """The scene called name (SCENE_NAMES); objects None = that scene's default set."""
    if name not in _BUILDERS:
        raise SceneError(f'unknown scene {name!r}; known: {", ".join(SCENE_NAMES)}')
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise SceneError(f'seed must be a non-negative integer, got {seed!r}')
    return _BUILDERS[name](objects, int(seed), object_poses)
