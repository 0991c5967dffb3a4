"""The hand's box shapes against fixed boxes: the collision kernel of the planner's filters (no rclpy).

Both sides are boxes (the hand models' collision shapes, a scene's fixtures, an object's MVBB boxes), so
the test is the exact separating-axis test for oriented boxes, batched over every grasp, hand box and
fixed box, with axis-aligned-bounds culls in front. The offline candidates (database.candidate_set: the
open hand against the support plane) and the online scene filter (scene_filter) share it; only this
module is part of a database row's provenance, so the online filter's rules can change without a rebuild.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-9


class BoxCheckError(ValueError):
    """Bad collision input: fixed boxes of no usable kind, non-box hand shapes, bad numbers."""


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


def fixture_arrays(fixtures):
    """Centres, rotations and half extents of fixed boxes (FixtureBox, or (size, 4x4 or Pose) pairs)."""
    cs, rs, hs = [], [], []
    for f in fixtures:
        if hasattr(f, 'size') and hasattr(f, 'pose'):
            size, t = f.size, f.pose.matrix()
        else:
            size, t = f
            t = t.matrix() if hasattr(t, 'matrix') else np.asarray(t, dtype=float)
        size = np.asarray(size, dtype=float).reshape(-1)
        if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0):
            raise BoxCheckError(f'a fixture box needs 3 positive finite sizes, got {size.tolist()}')
        cs.append(t[:3, 3])
        rs.append(t[:3, :3])
        hs.append(0.5 * size)
    if not cs:
        return np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3))
    return np.array(cs), np.array(rs), np.array(hs)


def hand_boxes(shapes, T_grasp_base):
    """(J, 4, 4) box poses in the grasp frame H, (J, 3) half extents, and the whole hand's axis-aligned
    bounds in H (centre, half extents)."""
    ts, hs = [], []
    for s in shapes:
        if s.kind != 'box':
            raise BoxCheckError(f'hand link {s.link} has a {s.kind} shape: the numpy backend needs '
                                "boxes; use backend='fcl'")
        ts.append(T_grasp_base @ np.asarray(s.T_base_shape, dtype=float))
        hs.append(0.5 * np.asarray(s.size, dtype=float))
    ts, hs = np.array(ts), np.array(hs)
    ext = np.abs(ts[:, :3, :3]) @ hs[:, :, None]
    lo = (ts[:, :3, 3] - ext[..., 0]).min(axis=0)
    hi = (ts[:, :3, 3] + ext[..., 0]).max(axis=0)
    return ts, hs, (0.5 * (lo + hi), 0.5 * (hi - lo))


class BatchedHandBoxes:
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
                    raise BoxCheckError(f'hand link {name} has a {kind} shape: the numpy backend needs '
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

    def boxes(self, configs) -> tuple:
        """The per-configuration hand boxes (N, J, 4, 4) in H, their half extents (J, 3), and the
        per-configuration bounds in H (centre, half extents: (N, 3) each), for BoxSet.near/collides."""
        tb = self.poses(self.angles(configs))
        ext = (np.abs(tb[:, :, :3, :3]) @ self.half[None, :, :, None])[..., 0]
        lo = (tb[:, :, :3, 3] - ext).min(axis=1)
        hi = (tb[:, :, :3, 3] + ext).max(axis=1)
        return tb, self.half, (0.5 * (lo + hi), 0.5 * (hi - lo))


class BoxSet:
    """Fixed boxes (a scene's fixtures, an object's MVBB boxes) grown by ``clearance`` on every side (a
    negative value tolerates that much penetration), tested against posed hands."""

    def __init__(self, fixtures, clearance: float = 0.0):
        fc, fr, fh = fixture_arrays(fixtures)
        self.centres, self.rotations, self.half = fc, fr, fh + float(clearance)
        if np.any(self.half <= 0):
            raise BoxCheckError(f'clearance {clearance} m shrinks a fixture to nothing')
        # world axis-aligned half extents, for the culls
        self.aabb = np.einsum('fij,fj->fi', np.abs(fr), self.half) if len(fc) else np.zeros((0, 3))

    def __len__(self) -> int:
        return len(self.centres)

    def near(self, T_world_h: np.ndarray, bounds, disp=None) -> np.ndarray:
        """(N, F) bool cull: the hand's axis-aligned bounds in H (centre, half extents: (3,) shared or
        (N, 3) per grasp), swept over the world displacements disp (N, K, 3) of its approach, overlap box
        F's bounds (necessary for any collision)."""
        ch, hh = bounds
        r = T_world_h[:, :3, :3]
        c = np.einsum('nij,nj->ni', r, np.broadcast_to(ch, (len(r), 3))) + T_world_h[:, :3, 3]
        h = np.einsum('nij,nj->ni', np.abs(r), np.broadcast_to(hh, (len(r), 3)))
        if disp is not None and disp.shape[1]:
            lo, hi = np.minimum(0.0, disp.min(axis=1)), np.maximum(0.0, disp.max(axis=1))
            c, h = c + 0.5 * (lo + hi), h + 0.5 * (hi - lo)
        return np.all(np.abs(c[:, None, :] - self.centres[None]) <= h[:, None, :] + self.aabb[None], axis=-1)

    def collides(self, T_world_h: np.ndarray, boxes, near: np.ndarray) -> np.ndarray:
        """(N,) bool: does the hand (boxes in H: shared (J, 4, 4) or per grasp (N, J, 4, 4), and (J, 3)
        half extents) posed by T_world_h (N, 4, 4) touch a box; only the boxes flagged in near (N, F)."""
        hit = np.zeros(len(T_world_h), dtype=bool)
        rows = np.nonzero(near.any(axis=1))[0]
        if not len(rows):
            return hit
        tb, hb = boxes[0], boxes[1]
        tw = T_world_h[rows]
        tb = tb[None] if tb.ndim == 3 else tb[rows]
        r = tw[:, None, :3, :3] @ tb[:, :, :3, :3]                        # (n, J, 3, 3) hand boxes
        c = (tw[:, None, :3, :3] @ tb[:, :, :3, 3:4])[..., 0] + tw[:, None, :3, 3]
        aabb = (np.abs(r) @ hb[None, :, :, None])[..., 0]                  # (n, J, 3) world half extents
        # box-level cull on the (grasp, box) pairs the hand-level cull left, not on all of them
        gi, fi = np.nonzero(near[rows])
        gap = np.abs(c[gi] - self.centres[fi][:, None, :])                  # (P, J, 3)
        p, j = np.nonzero(np.all(gap <= aabb[gi] + self.aabb[fi][:, None, :], axis=-1))
        if not len(p):
            return hit
        g, f = gi[p], fi[p]                                                 # (grasp, hand box, fixed box)
        over = obb_overlap(c[g, j], r[g, j], hb[j], self.centres[f], self.rotations[f], self.half[f])
        hit[rows[g[over]]] = True
        return hit

    def hand_collides(self, T_world_h: np.ndarray, boxes, disp=None) -> np.ndarray:
        """(N,) bool: the hand's boxes (as hand_boxes or BatchedHandBoxes.boxes return them) posed by
        T_world_h, each grasp displaced by disp (N, 3) if given, touch a box."""
        T = np.asarray(T_world_h, dtype=float).reshape(-1, 4, 4)
        if disp is not None:
            T = T.copy()
            T[:, :3, 3] += disp
        if not len(T) or not len(self):
            return np.zeros(len(T), dtype=bool)
        return self.collides(T, boxes, self.near(T, boxes[2]))


def open_hand_free(hand_model, fixtures, T_world_h) -> np.ndarray:
    """(N,) bool: the open hand (q_rest) with its grasp frame H at T_world_h (N, 4, 4) is clear of the
    fixed boxes (the offline candidates' support-plane check)."""
    T_grasp_base = np.linalg.inv(np.asarray(hand_model.T_base_grasp, dtype=float))
    boxes = hand_boxes(hand_model.collision_geometry(None), T_grasp_base)
    return ~BoxSet(fixtures).hand_collides(T_world_h, boxes)
