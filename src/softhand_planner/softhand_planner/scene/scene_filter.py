"""The online scene filter (paper Sect. 7.2, Fig. 12): database grasps that the hand can reach in a scene.

Pure numpy, no rclpy, no pybullet. Given the environment (fixture boxes in the world frame, e.g.
``Scene.fixture_boxes()``), an object's world pose and its stored grasps (pose of the grasp frame H in
the object frame), keep the grasps whose hand does not collide with the environment

- at the grasp, open (q_rest) and closed: in the joint configuration the trial reached once the hand
  had closed on the object (``StoredGrasp.closed_q``; the object stopped the fingers), or, for a grasp
  without a stored configuration, the free closure at ``closed_sigma``; the closed hand also raised by
  ``lift`` (under a shelf's top a grasp whose hand cannot rise over the lip is no grasp), and
- along the approach path: the open hand translated back along H's z (the approach direction) by 1 cm
  steps up to ``approach_distance``, or along the shelf's entry leg and slid top approach
  (softhand_planner.scene.approach: the rule the task flies);

only hand vs environment, never hand vs object (the grasp touches the object by design). The survivors
are returned in the world frame, those whose closing fingers sweep clear of the fixtures first (checked
between open and closed: a finger that curls through the shelf's lip stops on it), each group ranked by
``rank_score = quality - rotation_weight * angle / pi``, with angle the rotation distance between the
grasp and the current palm pose (H in the world).

The collision tests are softhand_planner.scene.hand_boxes' (boxes against boxes, batched).
``backend='fcl'`` runs the open, closed and approach checks through the planner's python-fcl module
(softhand_planner.candidates.collision), one pose at a time: the reference the numpy path is tested
against, and the fallback for hands with non-box shapes.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from softhand_planner.scene.approach import ApproachRule
from softhand_planner.scene.disputed import disputed_last
from softhand_planner.scene.hand_boxes import BatchedHandBoxes, BoxCheckError, BoxSet, hand_boxes
from softhand_planner.scene.symmetry import candidates_first, symmetric_grasps
from softhand_sim.poses import Pose

APPROACH_DISTANCE = 0.10   # m, length of the checked straight approach
APPROACH_STEP = 0.01       # m, the 2016 controller's 1 cm steps
ROTATION_WEIGHT = 0.5      # rank_score penalty for a half-turn (pi) away from the palm
SWEEP_FRACTIONS = (0.25, 0.5, 0.75)   # of the closing, where the fingers are checked on their way


class SceneFilterError(BoxCheckError):
    """Bad filter input: no fixtures of a usable kind, non-box hand shapes with the numpy backend, bad
    numbers."""


@dataclass(frozen=True)
class FilteredGrasp:
    """A grasp that passed the filter, in the world frame."""

    object_id: str
    candidate_index: int
    pose: Pose              # grasp frame H in the world
    base_pose: Pose         # hand base link in the world (pose * inverse(T_base_grasp))
    quality: float          # stored quality (interfaces_doc/grasp_quality.md)
    rotation_distance: float  # rad, from the current palm pose (0 when none was given)
    rank_score: float
    swept: bool = True      # the closing fingers stay clear of the fixtures (else ranked after those that do)


def _quat_matrices(q: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations of (N, 4) quaternions x, y, z, w (normalised here)."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], 1)


class SceneFilter:
    """The environment filter for one hand and one scene (fixtures fixed at construction).

    clearance (m) grows every fixture box by that much on each side (a negative value tolerates that
    much penetration). approach_distance / approach_step define the straight approach checked before
    the grasp (approach_distance 0 checks the grasp only); approach: an ApproachRule instead (its
    distance wins), e.g. the shelf's slid top grasps. lift (m): the closed hand is also checked raised
    by that much (the lift that carries the object over the shelf's lip; 0: not checked)."""

    def __init__(self, hand_model, fixtures, *, approach_distance: float = APPROACH_DISTANCE,
                 approach_step: float = APPROACH_STEP, clearance: float = 0.0, closed_sigma: float = 1.0,
                 rotation_weight: float = ROTATION_WEIGHT, backend: str = 'numpy',
                 approach: ApproachRule | None = None, lift: float = 0.0):
        for name, v in (('approach_distance', approach_distance), ('approach_step', approach_step),
                        ('clearance', clearance), ('rotation_weight', rotation_weight), ('lift', lift)):
            if not math.isfinite(float(v)):
                raise SceneFilterError(f'{name} must be finite, got {v!r}')
        if approach_distance < 0 or approach_step <= 0:
            raise SceneFilterError('approach_distance must be >= 0 and approach_step > 0 (m)')
        if not 0.0 <= lift <= 0.5:
            raise SceneFilterError(f'lift must be in [0, 0.5] m, got {lift!r}')
        self.lift = float(lift)
        if backend not in ('numpy', 'fcl'):
            raise SceneFilterError(f"backend must be 'numpy' or 'fcl', got {backend!r}")
        self.model = hand_model
        self.backend = backend
        self.closed_sigma = float(closed_sigma)
        self.rotation_weight = float(rotation_weight)
        self.approach = approach if approach is not None else ApproachRule(distance=float(approach_distance))
        self.approach_step = float(approach_step)
        self.T_base_grasp = np.asarray(hand_model.T_base_grasp, dtype=float)
        self.T_grasp_base = np.linalg.inv(self.T_base_grasp)
        self.open_shapes = hand_model.collision_geometry(None)
        self.closed_shapes = hand_model.collision_geometry(hand_model.free_closure(closed_sigma))
        self.fixtures = list(fixtures)
        try:
            self.boxes = BoxSet(self.fixtures, clearance)
            if backend == 'numpy':
                self._open = hand_boxes(self.open_shapes, self.T_grasp_base)
                self._closed = hand_boxes(self.closed_shapes, self.T_grasp_base)
        except BoxCheckError as e:
            raise SceneFilterError(str(e)) from None
        self._batched = None            # built on the first per-grasp configuration
        if backend == 'fcl':
            from softhand_planner.candidates import collision

            b = self.boxes
            self._target = collision.Target.from_boxes(
                [(2.0 * h, _compose(r, c)) for c, r, h in zip(b.centres, b.rotations, b.half)])
            self._open_fcl = collision.HandCollider(self.open_shapes)
            self._closed_fcl = collision.HandCollider(self.closed_shapes)

    # -- collision -----------------------------------------------------------------------------------
    def _collides_fcl(self, T_world_h: np.ndarray, collider) -> np.ndarray:
        return np.array([collider.collides(t @ self.T_grasp_base, self._target) for t in T_world_h],
                        dtype=bool)

    def _closed_poses(self, T_world_h: np.ndarray) -> list:
        """Where the closed hand is checked: at the grasp, and raised by ``lift`` in world z."""
        out = [T_world_h]
        if self.lift > 0:
            up = T_world_h.copy()
            up[:, 2, 3] += self.lift
            out.append(up)
        return out

    def _batched_model(self) -> BatchedHandBoxes:
        if self._batched is None:
            try:
                self._batched = BatchedHandBoxes(self.model, self.T_grasp_base)
            except BoxCheckError as e:
                raise SceneFilterError(str(e)) from None
        return self._batched

    def _per_grasp(self, configs):
        """The hand's boxes in the given joint configurations (one per grasp), batched."""
        return self._batched_model().boxes(configs)

    def _closed_configs(self, closed_q, idx) -> list:
        """The closed configuration of grasps idx: the stored one, else the free closure."""
        free = self.model.free_closure(self.closed_sigma)
        return [closed_q[k] if closed_q is not None and closed_q[k] else free for k in idx]

    def free_mask(self, T_world_h: np.ndarray, closed_q=None) -> np.ndarray:
        """(N,) bool for grasp poses T_world_h (N, 4, 4) of H in the world: True where the open and the
        closed hand at the grasp, the closed hand lifted and the open hand along the approach are clear
        of the fixtures. closed_q: per grasp the stored closed configuration ({joint: rad}) or None
        (then the free closure at closed_sigma); None for all: the free closure everywhere."""
        T_world_h = np.asarray(T_world_h, dtype=float).reshape(-1, 4, 4)
        n = len(T_world_h)
        if not n or not len(self.boxes):
            return np.ones(n, dtype=bool)
        if closed_q is not None and len(closed_q) != n:
            raise SceneFilterError(f'closed_q needs one entry per grasp ({n}), got {len(closed_q)}')
        stored = [] if closed_q is None else [k for k, q in enumerate(closed_q) if q]
        disp = self.approach.offsets(T_world_h, self.approach_step)
        if self.backend == 'fcl':
            return self._fcl_mask(T_world_h, closed_q, stored, disp)
        return self._numpy_mask(T_world_h, closed_q, stored, disp)

    def _numpy_mask(self, T_world_h, closed_q, stored, disp) -> np.ndarray:
        # each check on the grasps the previous ones left; one cull for the whole approach (the open
        # hand swept along it)
        n, b = len(T_world_h), self.boxes
        near_open = b.near(T_world_h, self._open[2], disp)
        free = ~b.collides(T_world_h, self._open, near_open)
        use_free = np.ones(n, dtype=bool)
        use_free[stored] = False
        for T_c in self._closed_poses(T_world_h):     # the closed hand at the grasp, and lifted
            idx = np.nonzero(free & use_free)[0]
            free[idx[b.collides(T_c[idx], self._closed, b.near(T_c[idx], self._closed[2]))]] = False
            idx = np.array([k for k in stored if free[k]], dtype=int)
            if len(idx):   # the closed hand as the trial left it on the object
                free[idx[b.hand_collides(T_c[idx], self._per_grasp([closed_q[k] for k in idx]))]] = False
        for k in range(disp.shape[1]):   # walk back along the approach; only the free grasps near a fixture
            idx = np.nonzero(free & near_open.any(axis=1))[0]
            if not len(idx):
                break
            back = T_world_h[idx].copy()
            back[:, :3, 3] += disp[idx, k]
            free[idx[b.collides(back, self._open, near_open[idx])]] = False
        return free

    def _fcl_mask(self, T_world_h, closed_q, stored, disp) -> np.ndarray:
        from softhand_planner.candidates import collision

        free = ~self._collides_fcl(T_world_h, self._open_fcl)
        own = set(stored)
        for T_c in self._closed_poses(T_world_h):
            idx = np.array([k for k in np.nonzero(free)[0] if k not in own], dtype=int)
            if len(idx):
                free[idx[self._collides_fcl(T_c[idx], self._closed_fcl)]] = False
            for k in stored:
                if free[k]:
                    hand = collision.HandCollider(self.model.collision_geometry(closed_q[k]))
                    free[k] = not hand.collides(T_c[k] @ self.T_grasp_base, self._target)
        for k in range(disp.shape[1]):
            idx = np.nonzero(free)[0]
            back = T_world_h[idx].copy()
            back[:, :3, 3] += disp[idx, k]
            free[idx[self._collides_fcl(back, self._open_fcl)]] = False
        return free

    def swept_mask(self, T_world_h: np.ndarray, closed_q=None) -> np.ndarray:
        """(N,) bool: the closing fingers, at SWEEP_FRACTIONS of the way from open to closed (joint by
        joint, the stored closed configuration or the free closure), stay clear of the fixtures. The
        open and closed hands alone miss fingers that curl through the shelf's lip on their way round
        an object behind it, and then stop on it."""
        T_world_h = np.asarray(T_world_h, dtype=float).reshape(-1, 4, 4)
        n = len(T_world_h)
        ok = np.ones(n, dtype=bool)
        if not n or not len(self.boxes) or self.backend != 'numpy':
            return ok
        bt = self._batched_model()
        rest = bt.angles([self.model.free_closure(0.0)])
        closed = bt.angles(self._closed_configs(closed_q, range(n)))
        for f in SWEEP_FRACTIONS:   # the grasps still clear; interpolated angles stay within the limits
            idx = np.nonzero(ok)[0]
            if not len(idx):
                break
            configs = [dict(zip(bt.movable, row)) for row in rest + f * (closed[idx] - rest)]
            ok[idx[self.boxes.hand_collides(T_world_h[idx], bt.boxes(configs))]] = False
        return ok

    # -- the filter ----------------------------------------------------------------------------------
    def filter(self, grasps, object_pose: Pose, palm_pose: Pose | None = None, *,
               max_results: int | None = None, object_id: str | None = None) -> list:
        """Free grasps in the world frame: those whose closing fingers sweep clear of the fixtures
        (swept_mask) first, each group best rank_score first (ties: higher quality, then candidate
        index). grasps: StoredGrasp records (pose of H in the object frame, quality, candidate_index),
        anything else with a ``pose`` (quality 0 unless it has one, index = position), or plain Poses.
        object_pose: the object in the world. palm_pose: H in the world now (None: no rotation term)."""
        if not isinstance(object_pose, Pose):
            raise SceneFilterError(f'object_pose must be a Pose, got {type(object_pose).__name__}')
        grasps = list(grasps)
        if not grasps:
            return []
        poses = [g if isinstance(g, Pose) else g.pose for g in grasps]
        pos = np.array([p.position for p in poses])
        quat = np.array([p.quaternion for p in poses])
        t_oh = np.zeros((len(poses), 4, 4))
        t_oh[:, :3, :3] = _quat_matrices(quat)
        t_oh[:, :3, 3] = pos
        t_oh[:, 3, 3] = 1.0
        t_wh = np.einsum('ij,njk->nik', object_pose.matrix(), t_oh)
        closed = [getattr(g, 'closed_q', None) for g in grasps]
        closed = closed if any(closed) else None
        free = np.nonzero(self.free_mask(t_wh, closed))[0]
        if not len(free):
            return []
        swept = self.swept_mask(t_wh[free], None if closed is None else [closed[k] for k in free])
        quality = np.array([float(getattr(g, 'quality', 0.0)) for g in grasps])[free]
        index = np.array([int(getattr(g, 'candidate_index', k)) for k, g in enumerate(grasps)])[free]
        if palm_pose is not None:
            # rotation angle of R_palm^T R_grasp: trace = 1 + 2 cos(angle)
            rp = palm_pose.rotation()
            tr = np.einsum('ij,nij->n', rp, t_wh[free, :3, :3])
            angle = np.arccos(np.clip(0.5 * (tr - 1.0), -1.0, 1.0))
        else:
            angle = np.zeros(len(free))
        score = quality - self.rotation_weight * angle / math.pi
        order = np.lexsort((index, -quality, -score, ~swept))
        if max_results is not None:
            order = order[:max(0, int(max_results))]
        out = []
        for k in order:
            g = grasps[free[k]]
            t = t_wh[free[k]]
            oid = object_id if object_id is not None else getattr(g, 'object_id', '')
            out.append(FilteredGrasp(oid, int(index[k]), Pose.from_matrix(t),
                                     Pose.from_matrix(t @ self.T_grasp_base), float(quality[k]),
                                     float(angle[k]), float(score[k]), bool(swept[k])))
        return out


def _compose(r, c) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = r
    t[:3, 3] = c
    return t


OBJECT_CLEARANCE = -0.01   # m: the hand may press this far into a neighbour's boxes (it gives way)
PUSH_CLEARANCE = -0.03     # m: the fallback grasps push this far into a neighbour at most, never through
_MIN_OBSTACLE_SIDE = 0.02  # m: a neighbour's box is never shrunk below this


@functools.lru_cache(maxsize=64)
def _object_boxes(object_id: str, n_points: int, seed: int) -> tuple:
    from softhand_planner.candidates import mvbb
    from softhand_sim.world.objects import get_object

    points = get_object(object_id).surface_points(n_points, seed=seed)
    return tuple((b.extents.copy(), b.matrix()) for b in mvbb.decompose(points))


def object_obstacles(objects: dict, exclude: str | None = None, *, clearance: float = OBJECT_CLEARANCE,
                     n_points: int = 3000, seed: int = 0) -> list:
    """The other objects of a scene as obstacle boxes (size, 4x4 world pose) for SceneFilter: each
    object's MVBB decomposition (Sect. 6, the same boxes its grasps come from, tighter than one bounding
    box for a clamp or a drill) at its world pose, grown by clearance on every side (negative: the hand
    may push into a light neighbour that much; SceneFilter's own clearance applies on top). objects:
    id -> world Pose; exclude: the target. Unknown ids raise softhand_sim.world.objects.ObjectError."""
    out = []
    for oid, pose in sorted(objects.items()):
        if oid == exclude:
            continue
        for size, t in _object_boxes(oid, int(n_points), int(seed)):
            out.append((np.maximum(size + 2.0 * clearance, _MIN_OBSTACLE_SIDE), pose.matrix() @ t))
    return out


def filter_neighbours_first(hand_model, fixtures, grasps, object_pose: Pose, palm_pose: Pose | None = None, *,
                            neighbours: dict | None = None, object_clearance: float = OBJECT_CLEARANCE,
                            push_clearance: float = PUSH_CLEARANCE, object_id: str | None = None,
                            progress=None, **options) -> tuple[list, int]:
    """The grasps free of the fixtures (SceneFilter.filter) and of the neighbours (id -> world Pose, as
    object_obstacles with object_clearance) first, then those that only push a neighbour aside (its
    boxes shrunk by push_clearance, so a hand that would go through a neighbour, such as a slide over a
    soap bar behind a 21 cm box, is never offered). progress(): called after each pass (a sign of life
    for the caller's peers). Returns (grasps, how many are clear of the neighbours)."""
    if not neighbours:
        kept = SceneFilter(hand_model, fixtures, **options).filter(grasps, object_pose, palm_pose,
                                                                   object_id=object_id)
        return kept, len(kept)

    def free_of(clearance):
        obstacles = object_obstacles(neighbours, clearance=clearance)
        return SceneFilter(hand_model, list(fixtures) + obstacles, **options).filter(
            grasps, object_pose, palm_pose, object_id=object_id)
    clear = free_of(object_clearance)
    if progress is not None:
        progress()
    # a candidate may come at several poses (symmetry.turned): a grasp is its index and pose
    first = {_grasp_key(g) for g in clear}
    pushing = free_of(min(push_clearance, object_clearance))
    return clear + [g for g in pushing if _grasp_key(g) not in first], len(clear)


def _grasp_key(g) -> tuple:
    return (g.candidate_index, *np.round(g.pose.position, 6), *np.round(g.pose.quaternion, 6))


def rank_for_scene(hand_model, fixtures, spec, stored, observed: Pose, palm_pose: Pose | None = None,
                   **options) -> tuple[list, int]:
    """The online filter as planner_node's filter_grasps runs it: the object's (spec, an ObjectSpec)
    stored grasps, a ball's at every turn (symmetry), filtered in its grasp frame at ``observed``
    (filter_neighbours_first with ``options``), each candidate at its best turn first, and those
    another engine disputes after the rest. Returns (grasps, how many are clear of the neighbours)."""
    kept, clear = filter_neighbours_first(hand_model, fixtures, symmetric_grasps(spec, stored),
                                          spec.grasp_frame(observed), palm_pose, **options)
    return disputed_last(*candidates_first(kept, clear), stored)


def filter_grasps(db, scene_or_fixtures, object_id: str, object_pose: Pose, hand_model,
                  palm_pose: Pose | None = None, *, mesh_hash: str | None = None, max_results=None,
                  **options) -> list:
    """One call: the object's successful grasps from a GraspDB (current provenance; with mesh_hash, a
    stale database raises), filtered against a Scene (its fixture boxes) or a list of fixture boxes."""
    fixtures = (scene_or_fixtures.fixture_boxes() if hasattr(scene_or_fixtures, 'fixture_boxes')
                else list(scene_or_fixtures))
    stored = db.grasps(object_id, hand_model.name, mesh_hash=mesh_hash, hand_hash=hand_model.params_hash)
    return SceneFilter(hand_model, fixtures, **options).filter(stored, object_pose, palm_pose,
                                                               max_results=max_results, object_id=object_id)
