"""Minimum volume bounding box (MVBB) decomposition of a point cloud (paper Sect. 6.1, Algorithms 1-2).

A box is fitted to the points by PCA (axes with deterministic signs, right-handed; the box is the
axis-aligned bound of the points in that frame). Algorithm 2 projects the points onto the three
non-opposite faces of the box and cuts each face along both of its axes; the cost of a cut is the
sum of the areas of the two 2D bounding rectangles. Here every cut of a face is scored at once by a
sorted sweep with prefix/suffix minima and maxima, O(n log n) per face instead of the O(n^2) of
recomputing both rectangles per cut. Algorithm 1 keeps a split while the children's volume ratio
(V1 + V2) / V is below t; the 2016 code's guards (area gain, minimum points, minimum volume) are
options. Pure numpy, no rclpy.

Where the time goes, and what keeps it small (ms_10k in benchmarks/mvbb_bench.py):
- points are held column-major (3, n): numpy's reductions of a (n, 3) array along axis 0 are ~50x
  slower, and the fits and the sweep are nothing but such passes;
- the least-area refinement (2D hulls, rotating calipers) runs only for the root and the final
  leaves; the boxes of the search (children, lookahead grandchildren that are mostly thrown away)
  take the smaller of their parent's frame and their own PCA frame (_search_box);
- the sweep's sort need not be stable: children keep the cloud's order (a mask), so ties cannot
  change them, and the naive reference in the benchmark gives the same boxes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from softhand_sim.poses import Pose

BOX_ORDERS = ('outermost', 'largest', 'tree')
MIN_CLOUD_POINTS = 8
REFINE_POINTS = 1024     # points used to refine a box's rotation (the final bounds use all)
# the root's second frame, tried when the least-area one gives no paying split (see _root_box):
# PCA refined only in planes whose outline is not round (some flush rectangle > 10 % over the least)
ROUND_OUTLINE = 0.10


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
    if not np.isfinite(pts).all():
        bad = ~np.all(np.isfinite(pts), axis=1)
        raise MVBBError(f'{int(bad.sum())} of {len(pts)} points are NaN or infinite')
    cols = pts.T - pts.mean(0)[:, None]
    # principal spreads from the 3x3 scatter matrix (same values as the SVD of the cloud, far cheaper)
    spread = np.sqrt(np.clip(np.linalg.eigvalsh(cols @ cols.T)[::-1], 0.0, None) / len(pts))
    if spread[0] < 1e-6:
        raise MVBBError('the cloud is degenerate: all points coincide (spread < 1 um)')
    if spread[2] < 1e-4 * spread[0] or spread[2] < 1e-7:
        kind = 'a line' if spread[1] < 1e-4 * spread[0] else 'flat'
        raise MVBBError(f'the cloud is degenerate ({kind}): principal spreads {spread.tolist()} m have no '
                        'thickness to bound with a box')
    return pts


# Internally points are kept column-major, (3, n): numpy reduces a (n, 3) array along axis 0 about
# 50x slower than a (3, n) one along axis 1, and the sweep and the fits are nothing but such passes.

def _columns(points) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(points, dtype=float).T)


def _sign_flips(axes: np.ndarray, local: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Deterministic axis signs (+1/-1 per column of ``axes``) from the points' coordinates ``local``
    (3, n) along them (bounds lo, hi): the first two axes get a positive third moment
    (frame-invariant), else (symmetric clouds) their largest component positive; the third makes
    the frame right-handed."""
    scale = max(float(max(np.abs(lo[:2]).max(), np.abs(hi[:2]).max())), 1e-12)
    q = local[:2] / scale
    skew = (q * q * q).mean(1)               # q * q * q: ** 3 goes through pow, 50x slower
    flips = np.ones(3)
    for k in range(2):
        if abs(skew[k]) > 1e-6:
            flips[k] = -1.0 if skew[k] < 0 else 1.0
        else:
            j = int(np.argmax(np.abs(axes[:, k])))
            flips[k] = -1.0 if axes[j, k] < 0 else 1.0
    flips[2] = 1.0 if _cross(axes[:, 0] * flips[0], axes[:, 1] * flips[1]) @ axes[:, 2] >= 0 else -1.0
    return flips


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross has ~20 us of overhead per call)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


# the 8 directions of the Akl-Toussaint octagon, counter-clockwise, as rows
_OCTAGON = np.array([[1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1]], dtype=float)
_NEXT = np.r_[1:8, 0]


def _hull_2d(uv: np.ndarray) -> np.ndarray:
    """Vertices (h, 2) of the 2D convex hull of the points uv (2, n), counter-clockwise (Qhull).

    Akl-Toussaint prefilter: a point inside or on the octagon spanned by the extreme points along 8
    directions is a convex combination of them, so it cannot be a hull vertex. Dropping those (most
    of a projected surface cloud) leaves Qhull a fraction of the points: the same hull, cheaper.
    """
    from scipy.spatial import ConvexHull

    ext = uv[:, np.argmax(_OCTAGON @ uv, axis=1)].T           # (8, 2), counter-clockwise
    edge = ext[_NEXT] - ext
    length = np.hypot(edge[:, 0], edge[:, 1])
    scale = max(float(np.abs(ext).max()), 1e-300)
    real = length > 1e-9 * scale                                # two directions may share a point
    if np.count_nonzero(real) >= 3:
        e, p0 = edge[real], ext[real]
        # left of (or on) edge k: e_k x (p - p0_k) >= 0, i.e. n_k . p + c_k >= 0, for all k
        normal = np.stack([-e[:, 1], e[:, 0]], axis=1)
        c = e[:, 1] * p0[:, 0] - e[:, 0] * p0[:, 1] + 1e-9 * scale * length[real]
        covered = (normal @ uv + c[:, None]).min(axis=0) >= 0.0
        pts = np.concatenate([ext, uv[:, ~covered].T])         # repeated extreme points are harmless
    else:
        pts = np.ascontiguousarray(uv.T)
    return pts[ConvexHull(pts).vertices]


def _rectangles(uv: np.ndarray):
    """(angles, areas) of the bounding rectangles of the points uv (2, n) with one hull edge flush
    (rotating calipers), angles in [-pi/4, pi/4); None for a degenerate outline."""
    from scipy.spatial import QhullError

    try:
        hull = _hull_2d(uv)
    except (QhullError, ValueError):
        return None
    edges = hull[np.r_[1:len(hull), 0]] - hull
    # in [-pi/4, pi/4): the smallest turn, so that the box axes keep their identities
    ang = np.mod(np.arctan2(edges[:, 1], edges[:, 0]) + np.pi / 4, np.pi / 2) - np.pi / 4
    c, s = np.cos(ang), np.sin(ang)
    pu = hull[:, 0][None, :] * c[:, None] + hull[:, 1][None, :] * s[:, None]
    pv = -hull[:, 0][None, :] * s[:, None] + hull[:, 1][None, :] * c[:, None]
    return ang, (pu.max(1) - pu.min(1)) * (pv.max(1) - pv.min(1))


def _min_area_rotation(uv: np.ndarray, keep_round: float | None = None) -> float:
    """Angle of the least-area 2D bounding rectangle of the points uv (2, n): one hull edge is flush.
    keep_round: no turn (0) when every flush rectangle is within this fraction of the least, i.e. the
    outline is round and its least-area orientation says nothing (see _root_box)."""
    rect = _rectangles(uv)
    if rect is None:
        return 0.0
    ang, area = rect
    if keep_round is not None and area.max() <= (1.0 + keep_round) * area.min():
        return 0.0
    return float(ang[int(np.argmin(area))])


def _rotated(axes: np.ndarray, k: int, th: float) -> np.ndarray:
    """axes turned by th about their own axis k (the other two rotate in their plane)."""
    i, j = [a for a in range(3) if a != k]
    c, s = np.cos(th), np.sin(th)
    out = axes.copy()
    out[:, i], out[:, j] = c * axes[:, i] + s * axes[:, j], -s * axes[:, i] + c * axes[:, j]
    return out


def _box_in_frame(x: np.ndarray, mean: np.ndarray, axes: np.ndarray, idx, depth: int,
                  by_extent: bool, local: np.ndarray | None = None) -> Box:
    """The box of the centred points x (3, n) along ``axes`` (columns): optionally reordered longest
    side first, then signed deterministically (_sign_flips) and made right-handed.
    local: axes.T @ x when the caller has it already."""
    local = axes.T @ x if local is None else local
    lo, hi = local.min(1), local.max(1)
    if by_extent:
        perm = np.argsort(lo - hi, kind='stable')             # longest side first
        axes, local, lo, hi = axes[:, perm], local[perm[:2]], lo[perm], hi[perm]
    f = _sign_flips(axes, local, lo, hi)
    axes = axes * f
    axes[:, 2] = _cross(axes[:, 0], axes[:, 1])
    # a flipped axis swaps and negates the bounds along it; no second pass over the points
    lo, hi = np.where(f > 0, lo, -hi), np.where(f > 0, hi, -lo)
    return Box(mean + axes @ ((lo + hi) / 2), axes, hi - lo, idx, depth)


def _pca_axes(x: np.ndarray) -> np.ndarray:
    """Principal axes (columns) of the centred points x (3, n), descending variance."""
    return np.linalg.eigh(x @ x.T)[1][:, ::-1].copy()


def _refined_axes(x: np.ndarray, axes: np.ndarray, keep_round: float | None = None) -> np.ndarray:
    """Turn ``axes`` about each of its axes to the least-area rectangle of the projected points x (3, n)
    (keep_round: not in planes where the outline is round, see _min_area_rotation)."""
    # the rotation needs only the outline: a fixed stride subsample (invariant, deterministic)
    xs = x[:, ::max(1, x.shape[1] // REFINE_POINTS)]
    for k in (2, 0, 1):
        i, j = [a for a in range(3) if a != k]
        th = _min_area_rotation(axes[:, [i, j]].T @ xs, keep_round)
        if th:
            axes = _rotated(axes, k, th)
    return axes.copy()


def fit_box(points: np.ndarray, indices: np.ndarray | None = None, depth: int = 0,
            refine: bool = True, start: np.ndarray | None = None) -> Box:
    """Box of points (n, 3): PCA axes (descending variance) with deterministic signs, right-handed.

    refine: PCA of a sampled surface is noisy by a few degrees (the covariance of a box surface is
    diagonal only in expectation), which inflates the box and lets splits "gain" volume that is only
    misfit. Refinement rotates the box about each of its axes to the least-area rectangle of the
    projected points (rotating calipers on the 2D hull), then orders axes by extent. Both steps
    are geometric, so the box stays invariant under rigid transforms of the cloud.
    start: refine from these axes (columns, orthonormal) instead of the PCA axes.
    """
    cols = _columns(points)
    return _fit_columns(cols, np.arange(cols.shape[1]) if indices is None else indices, depth, refine, start)


def _fit_columns(cols: np.ndarray, idx, depth: int, refine: bool, start=None) -> Box:
    """fit_box of the points cols (3, n)."""
    mean = cols.mean(1)
    x = cols - mean[:, None]
    if cols.shape[1] < 3:
        lo, hi = x.min(1), x.max(1)
        return Box(mean + (lo + hi) / 2, np.eye(3), hi - lo, idx, depth)
    axes = _pca_axes(x) if start is None else np.array(start, dtype=float)
    polish = refine and cols.shape[1] >= 4
    if polish:
        axes = _refined_axes(x, axes)
    return _box_in_frame(x, mean, axes, idx, depth, polish)


def _search_box(cols: np.ndarray, idx: np.ndarray, depth: int, parent_axes: np.ndarray) -> Box:
    """A child's box during the split search, from its points cols (3, n): the smaller of the box in
    its parent's frame and the one in its own PCA frame (no hull work). A cut is axis-aligned in the
    parent frame, so a child made of the parent's parts is bounded exactly by that frame; a part at
    an angle gets its PCA box. Only the final leaves are refined (see decompose): most boxes the
    search fits are lookahead children that are thrown away."""
    if cols.shape[1] < 4:
        return _fit_columns(cols, idx, depth, False)
    mean = cols.mean(1)
    x = cols - mean[:, None]
    pca = _pca_axes(x)
    # compare the volumes first; only the chosen frame is signed and ordered
    inherited, own = parent_axes.T @ x, pca.T @ x
    if np.prod(inherited.max(1) - inherited.min(1)) <= np.prod(own.max(1) - own.min(1)):
        return _box_in_frame(x, mean, parent_axes, idx, depth, True, inherited)
    return _box_in_frame(x, mean, pca, idx, depth, True, own)


def best_split(local: np.ndarray, min_points: int = 3, min_thickness: float = 0.0) -> Split | None:
    """The least-cost cut over the three non-opposite faces and both directions (Algorithm 2).

    ``local`` (n, 3) are the points in the box frame. For a cut along axis a, sorting by a once gives
    the bounds of both sides of every cut from prefix and suffix minima and maxima: O(n log n) for
    the two faces that contain a. The cost of a cut on face (a, b) is the sum of the two rectangles'
    areas, normalised by the face area so that the three faces compare fairly. Cuts fall between
    consecutive distinct values, leave at least ``min_points`` on each side and (guard) no side
    thinner than ``min_thickness`` along any axis: a flat sheet of surface points has no volume, so
    it would pass the volume rule without describing any part of the object.
    Ties (same cost) go to the first axis a, then the first face b, then the smallest cut index.
    """
    n = len(local)
    if n < 2 * min_points:
        return None
    cols = np.ascontiguousarray(np.asarray(local, dtype=float).T)     # (3, n), no copy if already so
    lo, hi = min_points, n - min_points                               # left side = first i points
    span = cols.max(1) - cols.min(1)
    best = None
    for a in range(3):
        # any sort will do: cuts fall between distinct values, so a cut's two sides never depend
        # on how ties are ordered (and the default sort is several times faster than a stable one)
        order = np.argsort(cols[a])
        va = cols[a, order]
        ii = np.flatnonzero(va[lo:hi + 1] > va[lo - 1:hi]) + lo
        if not len(ii):
            continue
        el, er = [None] * 3, [None] * 3                               # side extents per axis
        el[a], er[a] = va[ii - 1] - va[0], va[-1] - va[ii]
        for c in range(3):
            if c == a:
                continue
            v = cols[c, order]
            el[c] = (np.maximum.accumulate(v) - np.minimum.accumulate(v))[ii - 1]
            r = v[::-1]
            er[c] = (np.maximum.accumulate(r) - np.minimum.accumulate(r))[::-1][ii]
        if min_thickness > 0:
            # a side's extents only grow as it takes more points: the cuts leaving both sides
            # thick enough are one run [first, last), found by bisection instead of masks
            first = max(int(np.searchsorted(e, min_thickness, side='left')) for e in el)
            last = min(len(ii) - int(np.searchsorted(e[::-1], min_thickness, side='left')) for e in er)
            if first >= last:
                continue
            if first > 0 or last < len(ii):
                ii = ii[first:last]
                el = [e[first:last] for e in el]
                er = [e[first:last] for e in er]
        for b in range(3):
            if b == a:
                continue
            face = span[a] * span[b]
            if face <= 0:
                continue
            cost = (el[a] * el[b] + er[a] * er[b]) / face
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
    refine: least-area refinement of the root and of the final leaves (see fit_box; the search in
    between uses the cheaper _search_box); False = the paper's plain PCA boxes throughout.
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
    cols = _columns(pts)
    leaves: list[Box] = []
    memo: dict = {}
    root = least_area = _fit_columns(cols, np.arange(len(pts)), 0, cfg.refine)
    if cfg.refine and cfg.max_depth > 0 and cfg.max_boxes >= 2:
        root = _root_box(cols, root, cfg, split_search, memo)
    stack = [root]
    while stack:
        box = stack.pop()
        children = None
        if box.depth < cfg.max_depth and len(leaves) + len(stack) + 2 <= cfg.max_boxes:
            children = _accepted_split(cols, box, cfg, split_search, cfg.lookahead, memo)
        if children is None:
            leaves.append(box)
        else:
            stack.extend(children[::-1])      # depth-first, first child next
    if cfg.refine:
        # the search used cheap boxes (_search_box); the leaves get the least-area polish, started
        # from their search frame (an exact inherited frame stays put, a PCA frame is corrected)
        leaves = [b if b is root else _fit_columns(cols[:, b.indices], b.indices, b.depth, True, b.axes)
                  for b in leaves]
    if cfg.merge:
        leaves = _merge_leaves(cols, leaves, cfg, () if root is least_area else (root.axes,))
    return order_boxes(leaves, pts.mean(0), order)


def _root_box(cols, root: Box, cfg: Settings, split_search, memo: dict) -> Box:
    """The root box: the least-area one, unless it gives no paying split and the PCA frame, refined
    only in the planes where the outline is not round, does.

    A round body with a handle is the case. PCA puts the first axis along the handle (the only
    asymmetry), as in the paper; the least-area outline seen from above, though, is turned ~30 deg
    off it with the handle tucked into a corner, and no cut in that frame separates the handle.
    The handle-aligned box is only a few percent larger and its cut pays at once (Algorithm 1's
    rule, unchanged). A round outline's least-area orientation is arbitrary anyway.
    """
    children = _split(cols, root, cfg, split_search, memo)
    if children is not None and root.volume > 0 and sum(c.volume for c in children) / root.volume < cfg.t:
        return root
    mean = cols.mean(1)
    x = cols - mean[:, None]
    box = _box_in_frame(x, mean, _refined_axes(x, _pca_axes(x), ROUND_OUTLINE), root.indices, 0, True)
    if np.allclose(box.axes, root.axes, atol=1e-9):
        return root
    children = _split(cols, box, cfg, split_search, memo)
    if children is not None and box.volume > 0 and sum(c.volume for c in children) / box.volume < cfg.t:
        return box
    return root


def _split(cols, box: Box, cfg: Settings, split_search, memo: dict):
    """The best split of a box as two refitted children, or None if no cut passes the guards."""
    if id(box) in memo:
        return memo[id(box)][1]
    memo[id(box)] = (box, _split_uncached(cols, box, cfg, split_search))   # box kept: ids stay unique
    return memo[id(box)][1]


def _split_uncached(cols, box: Box, cfg: Settings, split_search):
    sub = cols[:, box.indices]
    local = box.axes.T @ (sub - box.center[:, None])        # (3, n); .T is the (n, 3) view
    split = split_search(local.T, cfg.min_points, cfg.min_thickness)
    if split is None or (cfg.area_gain is not None and split.cost >= cfg.area_gain):
        return None
    # each side keeps the cloud's own point order (a mask, not the sort order): the children do
    # not depend on the sort used or on how it orders ties, so the naive reference agrees exactly
    side = np.zeros(len(box.indices), dtype=bool)
    side[split.order[:split.index]] = True
    left, right = box.indices[side], box.indices[~side]
    if cfg.refine:
        p = _search_box(sub[:, side], left, box.depth + 1, box.axes)
        q = _search_box(sub[:, ~side], right, box.depth + 1, box.axes)
    else:
        p = _fit_columns(sub[:, side], left, box.depth + 1, False)
        q = _fit_columns(sub[:, ~side], right, box.depth + 1, False)
    if cfg.min_volume is not None and (p.volume <= cfg.min_volume or q.volume <= cfg.min_volume):
        return None
    return p, q


def _best_volume(cols, box: Box, cfg: Settings, split_search, depth: int, memo: dict) -> float:
    """Least total volume reachable from box within depth further splits (for the lookahead)."""
    if depth <= 0 or box.volume <= 0:
        return box.volume
    children = _split(cols, box, cfg, split_search, memo)
    if children is None:
        return box.volume
    return min(box.volume, sum(_best_volume(cols, c, cfg, split_search, depth - 1, memo) for c in children))


def _accepted_split(cols, box: Box, cfg: Settings, split_search, lookahead: int, memo: dict):
    children = _split(cols, box, cfg, split_search, memo)
    if children is None or box.volume <= 0:
        return None
    p, q = children
    if (p.volume + q.volume) / box.volume < cfg.t:       # Algorithm 1, line 5
        return children
    if lookahead > 0:
        reach = sum(_best_volume(cols, c, cfg, split_search, lookahead, memo) for c in children)
        if reach / box.volume < cfg.t:
            return children
    return None


def _merge_leaves(cols, leaves: list[Box], cfg: Settings, frames=()) -> list[Box]:
    """Greedily merge the touching pair whose joint box wastes least, while V_joint * t < V1 + V2."""
    leaves = list(leaves)
    # (id a, id b) -> (ratio, joint, a, b): a pair's test outlives a merge elsewhere (a and b are
    # kept alive in the value, so their ids cannot be reused by a new box)
    seen: dict = {}
    while len(leaves) > 1:
        best = None
        for i in range(len(leaves)):
            for j in range(i + 1, len(leaves)):
                a, b = leaves[i], leaves[j]
                if (id(a), id(b)) in seen:
                    ratio, joint = seen[id(a), id(b)][:2]
                    if ratio < 1.0 and (best is None or ratio < best[0]):
                        best = (ratio, i, j, joint)
                    continue
                reach = (np.linalg.norm(a.extents) + np.linalg.norm(b.extents)) / 2
                if np.linalg.norm(a.center - b.center) > reach + 1e-6:
                    seen[id(a), id(b)] = (np.inf, None, a, b)
                    continue          # bounding spheres apart: the joint box is surely wasteful
                idx = np.sort(np.concatenate([a.indices, b.indices]))
                sub = cols[:, idx]
                joint = _fit_columns(sub, idx, min(a.depth, b.depth), cfg.refine)
                # the t rule also in the frames the splits were decided in (the root's, when
                # _root_box turned it): a split that paid there (a handle off a round body) is not
                # undone only because a turned joint box is a few percent smaller
                v = joint.volume
                for axes in frames:
                    mean = sub.mean(1)
                    v = max(v, _box_in_frame(sub - mean[:, None], mean, axes, idx, 0, False).volume)
                ratio = v * cfg.t / max(a.volume + b.volume, 1e-300)
                seen[id(a), id(b)] = (ratio, joint, a, b)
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
