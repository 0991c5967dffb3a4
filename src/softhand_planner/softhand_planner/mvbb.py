"""Minimum volume bounding box (MVBB) decomposition of a point cloud (paper Sect. 6.1, Algorithms 1-2).

A box is fitted to the points by PCA (axes with deterministic signs, right-handed; the box is the
axis-aligned bound of the points in that frame). Algorithm 2 projects the points onto the three
non-opposite faces of the box and cuts each face along both of its axes; the cost of a cut is the
sum of the areas of the two 2D bounding rectangles. Here every cut of a face is scored at once by a
sorted sweep with prefix/suffix minima and maxima, O(n log n) per face instead of the O(n^2) of
recomputing both rectangles per cut. Algorithm 1 keeps a split while the children's volume ratio
(V1 + V2) / V is below t; the 2016 code's guards (area gain, minimum points, minimum volume) are
options. Pure numpy, no rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from softhand_sim.poses import Pose

BOX_ORDERS = ('outermost', 'largest', 'tree')
MIN_CLOUD_POINTS = 8
REFINE_POINTS = 1024     # points used to refine a box's rotation (the final bounds use all)


class MVBBError(ValueError):
    """A cloud the decomposition cannot use: too few points, NaN, wrong shape, flat or degenerate."""


@dataclass(frozen=True)
class Box:
    """A bounding box in the cloud's frame.

    ``axes`` columns are the box axes (PCA order, right-handed), ``extents`` the full side lengths
    along them, ``center`` the box centre (not the point mean), ``indices`` the points it bounds.
    """

    center: np.ndarray
    axes: np.ndarray
    extents: np.ndarray
    indices: np.ndarray = field(repr=False)
    depth: int = 0

    @property
    def volume(self) -> float:
        return float(np.prod(self.extents))

    @property
    def longest(self) -> int:
        """Index of the box axis along the longest side."""
        return int(np.argmax(self.extents))

    def matrix(self) -> np.ndarray:
        t = np.eye(4)
        t[:3, :3] = self.axes
        t[:3, 3] = self.center
        return t

    def pose(self) -> Pose:
        return Pose.from_matrix(self.matrix())

    def transformed(self, t: np.ndarray) -> Box:
        """The same box seen from another frame (t maps this frame into it)."""
        t = np.asarray(t, dtype=float)
        return Box(t[:3, :3] @ self.center + t[:3, 3], t[:3, :3] @ self.axes, self.extents.copy(),
                   self.indices, self.depth)


@dataclass(frozen=True)
class Split:
    """The best cut of a box: along box axis ``axis``, first ``index`` points of ``order`` on one side."""

    cost: float          # (a1 + a2) / face area, the face's own normalised cost
    axis: int
    face_axis: int       # the other in-plane axis of the face
    index: int
    order: np.ndarray


def validate_cloud(points) -> np.ndarray:
    """(n, 3) float array of a finite, non-degenerate cloud, or MVBBError saying what is wrong."""
    try:
        pts = np.asarray(points, dtype=float)
    except (TypeError, ValueError) as exc:
        raise MVBBError(f'points are not numeric: {exc}') from exc
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise MVBBError(f'points must have shape (n, 3), got {pts.shape}')
    if len(pts) < MIN_CLOUD_POINTS:
        raise MVBBError(f'a cloud needs at least {MIN_CLOUD_POINTS} points, got {len(pts)}')
    bad = ~np.all(np.isfinite(pts), axis=1)
    if bad.any():
        raise MVBBError(f'{int(bad.sum())} of {len(pts)} points are NaN or infinite')
    spread = np.linalg.svd(pts - pts.mean(0), compute_uv=False) / np.sqrt(len(pts))
    if spread[0] < 1e-6:
        raise MVBBError('the cloud is degenerate: all points coincide (spread < 1 um)')
    if spread[2] < 1e-4 * spread[0] or spread[2] < 1e-7:
        kind = 'a line' if spread[1] < 1e-4 * spread[0] else 'flat'
        raise MVBBError(f'the cloud is degenerate ({kind}): principal spreads {spread.tolist()} m have no '
                        'thickness to bound with a box')
    return pts


def _sign_axes(axes: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Deterministic signs: positive third moment of the points along the axis (frame-invariant),
    else (symmetric clouds) the largest component positive; the third axis makes it right-handed."""
    axes = axes.copy()
    proj = x @ axes
    scale = max(float(np.abs(proj).max()), 1e-12)
    for k in range(2):
        skew = float(np.mean((proj[:, k] / scale) ** 3))
        if abs(skew) > 1e-6:
            flip = skew < 0
        else:
            j = int(np.argmax(np.abs(axes[:, k])))
            flip = axes[j, k] < 0
        if flip:
            axes[:, k] *= -1.0
    axes[:, 2] = np.cross(axes[:, 0], axes[:, 1])
    return axes


def _min_area_rotation(uv: np.ndarray) -> float:
    """Angle of the least-area 2D bounding rectangle of points uv (n, 2): one hull edge is flush."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = uv[ConvexHull(uv).vertices]
    except (QhullError, ValueError):
        return 0.0
    edges = np.roll(hull, -1, axis=0) - hull
    # in [-pi/4, pi/4): the smallest turn, so that the box axes keep their identities
    ang = np.mod(np.arctan2(edges[:, 1], edges[:, 0]) + np.pi / 4, np.pi / 2) - np.pi / 4
    c, s = np.cos(ang), np.sin(ang)
    pu = hull[:, 0][None, :] * c[:, None] + hull[:, 1][None, :] * s[:, None]
    pv = -hull[:, 0][None, :] * s[:, None] + hull[:, 1][None, :] * c[:, None]
    area = (pu.max(1) - pu.min(1)) * (pv.max(1) - pv.min(1))
    return float(ang[int(np.argmin(area))])


def fit_box(points: np.ndarray, indices: np.ndarray | None = None, depth: int = 0,
            refine: bool = True) -> Box:
    """Box of points: PCA axes (descending variance) with deterministic signs, right-handed.

    refine: PCA of a sampled surface is noisy by a few degrees (the covariance of a box surface is
    diagonal only in expectation), which inflates the box and lets splits "gain" volume that is only
    misfit. Refinement rotates the box about each of its axes to the least-area rectangle of the
    projected points (rotating calipers on the 2D hull), then orders axes by extent. Both steps
    are geometric, so the box stays invariant under rigid transforms of the cloud.
    """
    pts = np.asarray(points, dtype=float)
    idx = np.arange(len(pts)) if indices is None else indices
    mean = pts.mean(0)
    x = pts - mean
    if len(pts) < 3:
        axes = np.eye(3)
    else:
        w, v = np.linalg.eigh(x.T @ x)
        axes = v[:, ::-1].copy()
        if refine and len(pts) >= 4:
            # the rotation needs only the outline: a fixed stride subsample (invariant, deterministic)
            xs = x[::max(1, len(x) // REFINE_POINTS)]
            for k in (2, 0, 1):
                i, j = [a for a in range(3) if a != k]
                uv = xs @ axes[:, [i, j]]
                th = _min_area_rotation(uv)
                if th:
                    c, s = np.cos(th), np.sin(th)
                    ai, aj = axes[:, i].copy(), axes[:, j].copy()
                    axes[:, i], axes[:, j] = c * ai + s * aj, -s * ai + c * aj
            local = x @ axes
            ext = local.max(0) - local.min(0)
            axes = axes[:, np.argsort(-ext, kind='stable')]
        axes = _sign_axes(axes, x)
    local = x @ axes
    lo, hi = local.min(0), local.max(0)
    center = mean + axes @ ((lo + hi) / 2)
    return Box(center, axes, hi - lo, idx, depth)


def best_split(local: np.ndarray, min_points: int = 3, min_thickness: float = 0.0) -> Split | None:
    """The least-cost cut over the three non-opposite faces and both directions (Algorithm 2).

    ``local`` are the points in the box frame. For a cut along axis a, sorting by a once gives the
    bounds of both sides of every cut from prefix and suffix minima and maxima: O(n log n) for the
    two faces that contain a. The cost of a cut on face (a, b) is the sum of the two rectangles'
    areas, normalised by the face area so that the three faces compare fairly. Cuts fall between
    consecutive distinct values, leave at least ``min_points`` on each side and (guard) no side
    thinner than ``min_thickness`` along any axis: a flat sheet of surface points has no volume, so
    it would pass the volume rule without describing any part of the object.
    """
    n = len(local)
    if n < 2 * min_points:
        return None
    best = None
    i = np.arange(min_points, n - min_points + 1)     # left = first i sorted points
    for a in range(3):
        order = np.argsort(local[:, a], kind='stable')
        s = local[order]
        va = s[:, a]
        ok = va[i] > va[i - 1]
        if not ok.any():
            continue
        pmin, pmax = np.minimum.accumulate(s, axis=0), np.maximum.accumulate(s, axis=0)
        smin = np.minimum.accumulate(s[::-1], axis=0)[::-1]
        smax = np.maximum.accumulate(s[::-1], axis=0)[::-1]
        ii = i[ok]
        ext_left = pmax[ii - 1] - pmin[ii - 1]          # (m, 3) extents of each side
        ext_right = smax[ii] - smin[ii]
        if min_thickness > 0:
            keep = (ext_left.min(1) >= min_thickness) & (ext_right.min(1) >= min_thickness)
            ii, ext_left, ext_right = ii[keep], ext_left[keep], ext_right[keep]
            if not len(ii):
                continue
        for b in range(3):
            if b == a:
                continue
            face = (va[-1] - va[0]) * (pmax[-1, b] - pmin[-1, b])
            if face <= 0:
                continue
            cost = (ext_left[:, a] * ext_left[:, b] + ext_right[:, a] * ext_right[:, b]) / face
            k = int(np.argmin(cost))
            if best is None or cost[k] < best.cost:
                best = Split(float(cost[k]), a, b, int(ii[k]), order)
    return best


@dataclass(frozen=True)
class Settings:
    """The decomposition's parameters (see decompose)."""

    t: float = 0.8
    area_gain: float | None = None
    min_points: int = 3
    min_volume: float | None = 5e-6
    min_thickness: float = 0.005
    lookahead: int = 1
    merge: bool = True
    refine: bool = True
    max_boxes: int = 32
    max_depth: int = 8


def decompose(points, *, t: float = 0.8, area_gain: float | None = None, min_points: int = 3,
              min_volume: float | None = 5e-6, min_thickness: float = 0.005, lookahead: int = 1,
              merge: bool = True, refine: bool = True, max_boxes: int = 32, max_depth: int = 8,
              order: str = 'outermost', split_search=best_split) -> list[Box]:
    """Decompose a cloud into boxes (Algorithm 1). Returns the leaves in the requested ``order``.

    t: keep a split while (V1 + V2) / V < t (the paper's rule; 0 < t <= 1, smaller = fewer splits).
    area_gain: optionally also require cut cost < area_gain x face area (0.9 library, 0.7 competition).
    min_points: each half keeps at least this many points (the 2016 code: more than 2, i.e. 3).
    min_volume: optionally both children must be larger than this (m^3; 5e-7 example, 5e-6 competition).
    min_thickness: cuts leaving a side thinner than this (m) are not considered (0 = off).
    lookahead: levels to look past a split that does not pay by itself. An H is the case: no single
    cut of an H reduces the bounded volume, the cut after it does. 0 = the paper's greedy rule.
    merge: afterwards merge pairs of leaves whose joint box the t rule would not have split
    (the lookahead can cut a bar in two).
    refine: least-area refinement of each PCA box (see fit_box); False = the paper's plain PCA.
    max_boxes, max_depth: hard bounds on the recursion.
    order: 'outermost' (farthest box centre from the cloud centroid first, the paper's choice),
    'largest' (volume), 'tree' (depth-first split order).
    split_search: the cut finder (the benchmark passes the naive O(n^2) reference).
    """
    pts = validate_cloud(points)
    if not np.isfinite(t) or not (0.0 < t <= 1.0):
        raise MVBBError(f't must be in (0, 1], got {t!r}')
    if area_gain is not None and not (0.0 < area_gain <= 1.0):
        raise MVBBError(f'area_gain must be in (0, 1] or None, got {area_gain!r}')
    if int(min_points) < 1:
        raise MVBBError(f'min_points must be >= 1, got {min_points!r}')
    if min_volume is not None and not (min_volume >= 0.0):
        raise MVBBError(f'min_volume must be >= 0 or None, got {min_volume!r}')
    if not (min_thickness >= 0.0) or int(lookahead) < 0 or int(max_boxes) < 1:
        raise MVBBError('min_thickness, lookahead must be >= 0 and max_boxes >= 1')
    if order not in BOX_ORDERS:
        raise MVBBError(f'order must be one of {BOX_ORDERS}, got {order!r}')
    cfg = Settings(float(t), area_gain, int(min_points), min_volume, float(min_thickness), int(lookahead),
                   bool(merge), bool(refine), int(max_boxes), int(max_depth))
    leaves: list[Box] = []
    memo: dict = {}
    stack = [fit_box(pts, refine=refine)]
    while stack:
        box = stack.pop()
        children = None
        if box.depth < cfg.max_depth and len(leaves) + len(stack) + 2 <= cfg.max_boxes:
            children = _accepted_split(pts, box, cfg, split_search, cfg.lookahead, memo)
        if children is None:
            leaves.append(box)
        else:
            stack.extend(children[::-1])      # depth-first, first child next
    if cfg.merge:
        leaves = _merge_leaves(pts, leaves, cfg)
    return order_boxes(leaves, pts.mean(0), order)


def _split(pts, box: Box, cfg: Settings, split_search, memo: dict):
    """The best split of a box as two refitted children, or None if no cut passes the guards."""
    if id(box) in memo:
        return memo[id(box)][1]
    memo[id(box)] = (box, _split_uncached(pts, box, cfg, split_search))   # box kept alive: ids stay unique
    return memo[id(box)][1]


def _split_uncached(pts, box: Box, cfg: Settings, split_search):
    sub = pts[box.indices]
    local = (sub - box.center) @ box.axes
    if split_search is best_split:
        split = best_split(local, cfg.min_points, cfg.min_thickness)
    else:
        split = split_search(local, cfg.min_points, cfg.min_thickness)
    if split is None or (cfg.area_gain is not None and split.cost >= cfg.area_gain):
        return None
    left = box.indices[split.order[:split.index]]
    right = box.indices[split.order[split.index:]]
    p = fit_box(pts[left], left, box.depth + 1, cfg.refine)
    q = fit_box(pts[right], right, box.depth + 1, cfg.refine)
    if cfg.min_volume is not None and (p.volume <= cfg.min_volume or q.volume <= cfg.min_volume):
        return None
    return p, q


def _best_volume(pts, box: Box, cfg: Settings, split_search, depth: int, memo: dict) -> float:
    """Least total volume reachable from box within depth further splits (for the lookahead)."""
    if depth <= 0 or box.volume <= 0:
        return box.volume
    children = _split(pts, box, cfg, split_search, memo)
    if children is None:
        return box.volume
    return min(box.volume, sum(_best_volume(pts, c, cfg, split_search, depth - 1, memo) for c in children))


def _accepted_split(pts, box: Box, cfg: Settings, split_search, lookahead: int, memo: dict):
    children = _split(pts, box, cfg, split_search, memo)
    if children is None or box.volume <= 0:
        return None
    p, q = children
    if (p.volume + q.volume) / box.volume < cfg.t:       # Algorithm 1, line 5
        return children
    if lookahead > 0:
        reach = sum(_best_volume(pts, c, cfg, split_search, lookahead, memo) for c in children)
        if reach / box.volume < cfg.t:
            return children
    return None


def _merge_leaves(pts, leaves: list[Box], cfg: Settings) -> list[Box]:
    """Greedily merge the touching pair whose joint box wastes least, while V_joint * t < V1 + V2."""
    leaves = list(leaves)
    while len(leaves) > 1:
        best = None
        for i in range(len(leaves)):
            for j in range(i + 1, len(leaves)):
                a, b = leaves[i], leaves[j]
                reach = (np.linalg.norm(a.extents) + np.linalg.norm(b.extents)) / 2
                if np.linalg.norm(a.center - b.center) > reach + 1e-6:
                    continue          # bounding spheres apart: the joint box is surely wasteful
                idx = np.concatenate([a.indices, b.indices])
                joint = fit_box(pts[idx], idx, min(a.depth, b.depth), cfg.refine)
                ratio = joint.volume * cfg.t / max(a.volume + b.volume, 1e-300)
                if ratio < 1.0 and (best is None or ratio < best[0]):
                    best = (ratio, i, j, joint)
        if best is None:
            break
        _, i, j, joint = best
        leaves = [b for k, b in enumerate(leaves) if k not in (i, j)] + [joint]
    return leaves


def order_boxes(boxes: list[Box], centroid: np.ndarray, order: str = 'outermost') -> list[Box]:
    """Boxes sorted by the chosen rule (stable, so ties keep the tree order)."""
    if order == 'tree':
        return list(boxes)
    if order == 'outermost':
        key = [-float(np.linalg.norm(b.center - centroid)) for b in boxes]
    else:
        key = [-b.volume for b in boxes]
    return [boxes[k] for k in np.argsort(key, kind='stable')]
