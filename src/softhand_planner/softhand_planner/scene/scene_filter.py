"""The online scene filter (paper Sect. 7.2, Fig. 12): database grasps that the hand can reach in a scene.

Pure numpy, no rclpy, no pybullet. Given the environment (fixture boxes in the world frame, e.g.
``Scene.fixture_boxes()``), an object's world pose and its stored grasps (pose of the grasp frame H in
the object frame), keep the grasps whose hand does not collide with the environment

- at the grasp, open (q_rest) and closed: in the joint configuration the trial reached once the hand
  had closed on the object (``StoredGrasp.closed_q``; the object stopped the fingers), or, for a grasp
  without a stored configuration, the free closure at ``closed_sigma``; the closed hand also raised by
  ``lift`` (under a shelf's top a grasp whose hand cannot rise over the lip is no grasp), and
- along the approach path: the open hand translated back along H's z (the approach direction) by 1 cm
  steps up to ``approach_distance``, or, for a top grasp in a scene with a ceiling, along the slid
  approach (softhand_planner.scene.approach: the rule the task flies);

only hand vs environment, never hand vs object (the grasp touches the object by design). The survivors
are returned in the world frame, ranked by ``rank_score = quality - rotation_weight * angle / pi``, with
angle the rotation distance between the grasp and the current palm pose (H in the world).

Both sides are boxes (the hand models' collision shapes and the scenes' fixtures), so the test is the
exact separating-axis test for oriented boxes, batched over every grasp, step, hand box and fixture, with
an axis-aligned-bounds cull in front. ``backend='fcl'`` runs the same checks through the planner's
python-fcl module (softhand_planner.candidates.collision), one pose at a time: the reference the numpy path is
tested against, and the fallback for hands with non-box shapes.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from softhand_planner.scene.approach import ApproachRule
from softhand_sim.poses import Pose

APPROACH_DISTANCE = 0.10   # m, length of the checked straight approach
APPROACH_STEP = 0.01       # m, the 2016 controller's 1 cm steps
ROTATION_WEIGHT = 0.5      # rank_score penalty for a half-turn (pi) away from the palm
_EPS = 1e-9


class SceneFilterError(ValueError):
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


def _quat_matrices(q: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations of (N, 4) quaternions x, y, z, w (normalised here)."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], 1)


def obb_overlap(ca, ra, ha, cb, rb, hb) -> np.ndarray:
    """Separating-axis test of pairs of oriented boxes (Gottschalk et al. 1996, 15 axes).

    ca, cb (P, 3) centres; ra, rb (P, 3, 3) rotations (columns = box axes); ha, hb (P, 3) half
    extents. Returns a (P,) bool array, True where the boxes overlap (touching counts)."""
    r = np.einsum('pki,pkj->pij', ra, rb)            # B's axes in A's frame
    t = np.einsum('pki,pk->pi', ra, cb - ca)         # B's centre in A's frame
    ar = np.abs(r) + _EPS                            # epsilon: parallel edges give null cross axes
    sep = np.any(np.abs(t) > ha + np.einsum('pij,pj->pi', ar, hb), axis=1)
    sep |= np.any(np.abs(np.einsum('pi,pij->pj', t, r)) > np.einsum('pi,pij->pj', ha, ar) + hb, axis=1)
    for i in range(3):
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            ra_ = ha[:, i1] * ar[:, i2, j] + ha[:, i2] * ar[:, i1, j]
            rb_ = hb[:, j1] * ar[:, i, j2] + hb[:, j2] * ar[:, i, j1]
            sep |= np.abs(t[:, i2] * r[:, i1, j] - t[:, i1] * r[:, i2, j]) > ra_ + rb_
    return ~sep


def _fixture_arrays(fixtures):
    """Centres, rotations and half extents of fixture boxes (FixtureBox, or (size, 4x4) pairs)."""
    cs, rs, hs = [], [], []
    for f in fixtures:
        if hasattr(f, 'size') and hasattr(f, 'pose'):
            size, t = f.size, f.pose.matrix()
        else:
            size, t = f
            t = t.matrix() if isinstance(t, Pose) else np.asarray(t, dtype=float)
        size = np.asarray(size, dtype=float).reshape(-1)
        if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0):
            raise SceneFilterError(f'a fixture box needs 3 positive finite sizes, got {size.tolist()}')
        cs.append(t[:3, 3])
        rs.append(t[:3, :3])
        hs.append(0.5 * size)
    if not cs:
        return np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3))
    return np.array(cs), np.array(rs), np.array(hs)


def _hand_boxes(shapes, T_grasp_base):
    """(J, 4, 4) box poses in the grasp frame H, (J, 3) half extents, and the whole hand's axis-aligned
    bounds in H (centre, half extents)."""
    ts, hs = [], []
    for s in shapes:
        if s.kind != 'box':
            raise SceneFilterError(f'hand link {s.link} has a {s.kind} shape: the numpy backend needs '
                                   "boxes; use backend='fcl'")
        ts.append(T_grasp_base @ np.asarray(s.T_base_shape, dtype=float))
        hs.append(0.5 * np.asarray(s.size, dtype=float))
    ts, hs = np.array(ts), np.array(hs)
    ext = np.abs(ts[:, :3, :3]) @ hs[:, :, None]
    lo = (ts[:, :3, 3] - ext[..., 0]).min(axis=0)
    hi = (ts[:, :3, 3] + ext[..., 0]).max(axis=0)
    return ts, hs, (0.5 * (lo + hi), 0.5 * (hi - lo))


class _BatchedHandBoxes:
    """The hand's box shapes in H for many joint configurations at once (batched forward kinematics
    over the model's joint tree: one (N, 4, 4) product per joint instead of one FK per grasp)."""

    def __init__(self, hand_model, T_grasp_base):
        self.model = hand_model
        self.T_grasp_base = T_grasp_base
        self.joints = [j for j in hand_model._order]          # parents before children
        self.movable = hand_model.movable_joints
        self.shapes = []                                      # (link, T_link_shape, half extents)
        for name, lk in hand_model.links.items():
            for kind, size, t in lk.shapes:
                if kind != 'box':
                    raise SceneFilterError(f'hand link {name} has a {kind} shape: the numpy backend needs '
                                           "boxes; use backend='fcl'")
                self.shapes.append((name, np.asarray(t, dtype=float), 0.5 * np.asarray(size, dtype=float)))
        self.half = np.array([h for _, _, h in self.shapes])

    def angles(self, configs) -> np.ndarray:
        """(N, M) angles of the movable joints (the model's full_configuration of each dict)."""
        return np.array([[qf[n] for n in self.movable] for qf in map(self.model.full_configuration, configs)])

    def poses(self, q: np.ndarray) -> np.ndarray:
        """(N, J, 4, 4) box poses in H for angles q (N, M)."""
        n = len(q)
        col = {name: k for k, name in enumerate(self.movable)}
        frames = {self.model.base_link: np.broadcast_to(self.T_grasp_base, (n, 4, 4))}
        for j in self.joints:
            t = frames[j.parent] @ j.T_origin
            if j.type in ('revolute', 'continuous') and j.name in col:
                a = q[:, col[j.name]]
                x, y, z = j.axis
                c, si = np.cos(a), np.sin(a)
                C = 1.0 - c
                r = np.zeros((n, 4, 4))
                r[:, 0] = np.stack([c + x * x * C, x * y * C - z * si, x * z * C + y * si, 0 * a], -1)
                r[:, 1] = np.stack([y * x * C + z * si, c + y * y * C, y * z * C - x * si, 0 * a], -1)
                r[:, 2] = np.stack([z * x * C - y * si, z * y * C + x * si, c + z * z * C, 0 * a], -1)
                r[:, 3, 3] = 1.0
                t = t @ r
            elif j.type == 'prismatic' and j.name in col:
                m = np.tile(np.eye(4), (n, 1, 1))
                m[:, :3, 3] = np.outer(q[:, col[j.name]], j.axis)
                t = t @ m
            frames[j.child] = t
        return np.stack([frames[link] @ ts for link, ts, _ in self.shapes], axis=1)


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
        self.rotation_weight = float(rotation_weight)
        self.approach = approach if approach is not None else ApproachRule(distance=float(approach_distance))
        self.approach_step = float(approach_step)
        self.T_base_grasp = np.asarray(hand_model.T_base_grasp, dtype=float)
        self.T_grasp_base = np.linalg.inv(self.T_base_grasp)
        self.open_shapes = hand_model.collision_geometry(None)
        self.closed_shapes = hand_model.collision_geometry(hand_model.free_closure(closed_sigma))
        self.fixtures = list(fixtures)
        fc, fr, fh = _fixture_arrays(self.fixtures)
        self._fc, self._fr, self._fh = fc, fr, fh + float(clearance)
        if np.any(self._fh <= 0):
            raise SceneFilterError(f'clearance {clearance} m shrinks a fixture to nothing')
        # world axis-aligned half extents of the fixtures, for the cull
        self._f_aabb = np.einsum('fij,fj->fi', np.abs(fr), self._fh) if len(fc) else np.zeros((0, 3))
        if backend == 'numpy':
            self._open = _hand_boxes(self.open_shapes, self.T_grasp_base)
            self._closed = _hand_boxes(self.closed_shapes, self.T_grasp_base)
            self._batched = None        # built on the first grasp with a stored closed configuration
        else:
            from softhand_planner.candidates import collision

            self._target = collision.Target.from_boxes(
                [(2.0 * h, _compose(r, c)) for c, r, h in zip(fc, fr, self._fh)])
            self._open_fcl = collision.HandCollider(self.open_shapes)
            self._closed_fcl = collision.HandCollider(self.closed_shapes)

    # -- collision -----------------------------------------------------------------------------------
    def _near(self, T_world_h: np.ndarray, aabb, disp=None) -> np.ndarray:
        """(N, F) bool cull: the hand's axis-aligned bounds (aabb = centre, half extents in H), swept
        over the world displacements disp (N, K, 3) of its approach, overlap fixture F's bounds
        (necessary for any collision)."""
        ch, hh = aabb
        r = T_world_h[:, :3, :3]
        c = r @ ch + T_world_h[:, :3, 3]
        h = np.abs(r) @ hh
        if disp is not None and disp.shape[1]:
            lo, hi = np.minimum(0.0, disp.min(axis=1)), np.maximum(0.0, disp.max(axis=1))
            c, h = c + 0.5 * (lo + hi), h + 0.5 * (hi - lo)
        return np.all(np.abs(c[:, None, :] - self._fc[None]) <= h[:, None, :] + self._f_aabb[None], axis=-1)

    def _collides(self, T_world_h: np.ndarray, boxes, near: np.ndarray) -> np.ndarray:
        """(N,) bool: does the hand (boxes in H) posed by T_world_h (N, 4, 4) touch a fixture; only the
        fixtures flagged in near (N, F) are tested."""
        hit = np.zeros(len(T_world_h), dtype=bool)
        rows = np.nonzero(near.any(axis=1))[0]
        if not len(rows):
            return hit
        tb, hb, _ = boxes
        tw = T_world_h[rows]
        tb = tb[None] if tb.ndim == 3 else tb[rows]                        # shared or per-grasp hand boxes
        r = tw[:, None, :3, :3] @ tb[:, :, :3, :3]                        # (n, J, 3, 3) hand boxes
        c = (tw[:, None, :3, :3] @ tb[:, :, :3, 3:4])[..., 0] + tw[:, None, :3, 3]
        aabb = (np.abs(r) @ hb[None, :, :, None])[..., 0]                  # (n, J, 3) world half extents
        # box-level cull on the (grasp, fixture) pairs the hand-level cull left, not on all of them
        gi, fi = np.nonzero(near[rows])
        gap = np.abs(c[gi] - self._fc[fi][:, None, :])                      # (P, J, 3)
        p, j = np.nonzero(np.all(gap <= aabb[gi] + self._f_aabb[fi][:, None, :], axis=-1))
        if not len(p):
            return hit
        g, f = gi[p], fi[p]                                                 # (grasp, hand box, fixture)
        over = obb_overlap(c[g, j], r[g, j], hb[j], self._fc[f], self._fr[f], self._fh[f])
        hit[rows[g[over]]] = True
        return hit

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

    def free_mask(self, T_world_h: np.ndarray, closed_q=None) -> np.ndarray:
        """(N,) bool for grasp poses T_world_h (N, 4, 4) of H in the world: True where the open and the
        closed hand at the grasp and the open hand along the approach are collision-free. closed_q: per
        grasp the stored closed configuration ({joint: rad}) or None (then the free closure at
        closed_sigma); None for all: the free closure everywhere."""
        # one batched pass over the checks (open, closed, lifted, approach), each on the grasps the
        # previous ones left: kept together so the culls and the survivors are computed once
        T_world_h = np.asarray(T_world_h, dtype=float).reshape(-1, 4, 4)
        n = len(T_world_h)
        if not n or not len(self._fc):
            return np.ones(n, dtype=bool)
        if closed_q is not None and len(closed_q) != n:
            raise SceneFilterError(f'closed_q needs one entry per grasp ({n}), got {len(closed_q)}')
        stored = [] if closed_q is None else [k for k, q in enumerate(closed_q) if q]
        if self.backend == 'fcl':
            free = ~self._collides_fcl(T_world_h, self._open_fcl)
            own = set(stored)
            from softhand_planner.candidates import collision
            for T_c in self._closed_poses(T_world_h):
                idx = np.array([k for k in np.nonzero(free)[0] if k not in own], dtype=int)
                if len(idx):
                    free[idx[self._collides_fcl(T_c[idx], self._closed_fcl)]] = False
                for k in stored:
                    if free[k]:
                        hand = collision.HandCollider(self.model.collision_geometry(closed_q[k]))
                        free[k] = not hand.collides(T_c[k] @ self.T_grasp_base, self._target)
            disp = self.approach.offsets(T_world_h, self.approach_step)
            for k in range(disp.shape[1]):
                idx = np.nonzero(free)[0]
                back = T_world_h[idx].copy()
                back[:, :3, 3] += disp[idx, k]
                free[idx[self._collides_fcl(back, self._open_fcl)]] = False
            return free
        # one cull for the whole approach (the open hand swept along it), one for the closed hand
        disp = self.approach.offsets(T_world_h, self.approach_step)
        near_open = self._near(T_world_h, self._open[2], disp)
        free = ~self._collides(T_world_h, self._open, near_open)
        use_free = np.ones(n, dtype=bool)
        use_free[stored] = False
        for T_c in self._closed_poses(T_world_h):     # the closed hand at the grasp, and lifted
            near_closed = self._near(T_c, self._closed[2])
            idx = np.nonzero(free & use_free)[0]
            free[idx[self._collides(T_c[idx], self._closed, near_closed[idx])]] = False
            idx = np.array([k for k in stored if free[k]], dtype=int)
            if len(idx):   # the closed hand as the trial left it on the object, batched forward kinematics
                if self._batched is None:
                    self._batched = _BatchedHandBoxes(self.model, self.T_grasp_base)
                bt = self._batched
                tb = bt.poses(bt.angles([closed_q[k] for k in idx]))
                hb = bt.half
                ext = (np.abs(tb[:, :, :3, :3]) @ hb[None, :, :, None])[..., 0]
                lo = (tb[:, :, :3, 3] - ext).min(axis=1)
                hi = (tb[:, :, :3, 3] + ext).max(axis=1)
                r = T_c[idx, :3, :3]                            # per-grasp bounds cull, as in _near
                c = np.einsum('nij,nj->ni', r, 0.5 * (lo + hi)) + T_c[idx, :3, 3]
                h = np.einsum('nij,nj->ni', np.abs(r), 0.5 * (hi - lo))
                near = np.all(np.abs(c[:, None] - self._fc[None]) <= h[:, None] + self._f_aabb[None], axis=-1)
                free[idx[self._collides(T_c[idx], (tb, hb, None), near)]] = False
        for k in range(disp.shape[1]):   # walk back along the approach; only the free grasps near a fixture
            idx = np.nonzero(free & near_open.any(axis=1))[0]
            if not len(idx):
                break
            back = T_world_h[idx].copy()
            back[:, :3, 3] += disp[idx, k]
            free[idx[self._collides(back, self._open, near_open[idx])]] = False
        return free

    # -- the filter ----------------------------------------------------------------------------------
    def filter(self, grasps, object_pose: Pose, palm_pose: Pose | None = None, *,
               max_results: int | None = None, object_id: str | None = None) -> list:
        """Free grasps in the world frame, best rank_score first (ties: higher quality, then candidate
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
        free = np.nonzero(self.free_mask(t_wh, closed if any(closed) else None))[0]
        if not len(free):
            return []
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
        order = np.lexsort((index, -quality, -score))
        if max_results is not None:
            order = order[:max(0, int(max_results))]
        out = []
        for k in order:
            g = grasps[free[k]]
            t = t_wh[free[k]]
            oid = object_id if object_id is not None else getattr(g, 'object_id', '')
            out.append(FilteredGrasp(oid, int(index[k]), Pose.from_matrix(t),
                                     Pose.from_matrix(t @ self.T_grasp_base), float(quality[k]),
                                     float(angle[k]), float(score[k])))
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
    first = {g.candidate_index for g in clear}
    pushing = free_of(min(push_clearance, object_clearance))
    return clear + [g for g in pushing if g.candidate_index not in first], len(clear)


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
