"""The contact-torque map of the hand emulator: pybullet contact wrenches on the hand's links to the
contact torques tau_c = J^T f_c on the underactuated joints (paper eq. 4's input), with its cache of
joint axes and points.

Per touched link L the contacts are summed into one force F and one moment about the world origin
M = sum p x F; an axis a through the point o acting on L (its child link is L or an ancestor of L) takes
a . (M - o x F). A joint's tau_c sums its axes with weights w (a rolling pair: one axis through the
midpoint of its two halves, see ContactTorqueMap._build_tables). The joint axes and points are re-read
every geometry_refresh substeps and for a newly touched link; the wrenches every substep. All pybullet
calls go through ``softhand_sim.engine.physics`` (the HandBody).

An engine whose solver has the contacts' Jacobian (MuJoCo) gives J^T f itself at the hand's joints
(HandBody.contact_force_reader); tau_c[k] is then the weighted sum of its joint and partners' entries,
the same torques without the per-link sums and axes.
"""

from __future__ import annotations

import numpy as np

from softhand_sim.engine import physics


class ContactTorqueMap:
    """tau_c on the underactuated joints (model.underactuated order) from the contacts of a HandBody.

    Parameters: model (HandModel), hand (physics.HandBody), weights (rows W, each n_u long: weighted()
    gives W tau_c in one pass per link, the emulator's W is the law's A), geometry_refresh (substeps
    between re-reads of the joint axes and points). State of the last query: last_contacts (pybullet's
    tuples; None when the engine gives J^T f: read hand.contacts()), per_link ({link index: [Fx, Fy, Fz,
    Mx, My, Mz]}), tau_c (a list, or None until formed).
    The caller ages the geometry cache with tick() once per substep.
    """

    def __init__(self, model, hand, weights, geometry_refresh: int):
        self.model, self.hand = model, hand
        self.n_u = len(model.underactuated)
        self.geometry_refresh = geometry_refresh
        self._build_tables()
        # per tau_c axis and row of W, the coefficient W[r][k] w
        self._axis_coef = [[row[k] * w for k, _, _, _, w in self._axes] for row in weights]
        self._n_w = len(self._axis_coef)
        self._engine_forces = None
        if getattr(hand, 'contact_force_reader', None) is not None:
            self._build_joint_weights(weights)
        self.reset()

    def _build_joint_weights(self, weights) -> None:
        """tau_c = T g and W tau_c = (W T) g for g = J^T f at the joints feeding tau_c: T[k, j] = w, a
        rolling pair's halves 1/2 each (the mean of their torques, as the axis through the midpoint)."""
        m = self.model
        joints = []
        for u in m.underactuated:
            joints += [u] + [mm for mm, uu in m.matched_to.items() if uu == u]
        self._engine_forces = self.hand.contact_force_reader([self.hand.joint_index[j] for j in joints])
        T = np.zeros((self.n_u, len(joints)))
        col = 0
        for k, u in enumerate(m.underactuated):
            group = 1 + sum(1 for uu in m.matched_to.values() if uu == u)
            T[k, col:col + group] = 1.0 / group
            col += group
        self._T, self._WT = T, np.asarray(weights, dtype=float) @ T

    def _build_tables(self) -> None:
        """For every hand link, the axes between it and the base that feed tau_c.

        tau_c[k] = sum_axes w * axis . ((p - o) x F), w = 1 for a single joint. A rolling pair (matched
        half m, then underactuated half u, parallel axes, no collision shape on the link between) acts as
        one axis through the midpoint of the two joint points: (tau_m + tau_u) / 2 = a . (M - o_mid x F);
        its frame is the link between the halves, so one frame serves both (fewer link-frame reads)."""
        m, h = self.model, self.hand
        axes = []     # (u index k, link index of the frame, axis in that frame, point in that frame, weight)
        for k, u in enumerate(m.underactuated):
            ju = m.joints[u]
            partners = [mm for mm, uu in m.matched_to.items() if uu == u]
            if len(partners) == 1:
                jm = m.joints[partners[0]]
                a_m = jm.axis
                a_u_in_m = ju.T_origin[:3, :3] @ ju.axis
                between = m.links[jm.child]
                if jm.child == ju.parent and np.allclose(a_m, a_u_in_m, atol=1e-9) and not between.shapes:
                    mid = (0.5 * ju.T_origin[:3, 3]).tolist()
                    axes.append((k, h.joint_index[partners[0]], a_m.tolist(), mid, 1.0))
                    continue
            w = 1.0 / (1 + len(partners))
            for j in [u] + partners:
                axes.append((k, h.joint_index[j], m.joints[j].axis.tolist(), [0.0, 0.0, 0.0], w))
        # fast path: the axis a signed unit vector and the point on the frame's x axis (both hands here)
        self._axis_fast = []
        for _, _, axis, point, _ in axes:
            nz = [i for i, v in enumerate(axis) if v != 0.0]
            unit = len(nz) == 1 and abs(abs(axis[nz[0]]) - 1.0) < 1e-12
            on_x = point[1] == 0.0 and point[2] == 0.0
            self._axis_fast.append((nz[0], axis[nz[0]], point[0]) if unit and on_x else None)
        self._axes = axes
        # ancestors: axis a acts on link L when the axis's child link is L or an ancestor of L
        parent_of = {j.child: j.parent for j in m.joints.values()}
        link_of_index = {i: name for name, i in h.link_index.items()}
        self._link_axes = {}
        for li, lname in link_of_index.items():
            chain, cur = set(), lname
            while cur in parent_of:
                chain.add(cur)
                cur = parent_of[cur]
            self._link_axes[li] = [ai for ai, a in enumerate(axes) if link_of_index[a[1]] in chain]

    # ---- state --------------------------------------------------------------------------------------
    def reset(self) -> None:
        """No contacts, and the joint axes re-read at the next query."""
        self.clear()
        self._geo, self._link_uv, self._age = {}, {}, self.geometry_refresh

    def clear(self) -> None:
        """Forget the last query (contact feedback off)."""
        self.last_contacts, self.per_link, self.tau_c, self._generalized = (), {}, None, None

    def tick(self) -> None:
        """One substep older: the cached axes are re-read once geometry_refresh substeps old."""
        self._age += 1

    def expire(self) -> None:
        """Re-read the joint axes at the next use."""
        self._age = self.geometry_refresh

    # ---- the map ------------------------------------------------------------------------------------
    def query(self) -> None:
        """One contact query: the engine's J^T f at the joints, or the per-link wrench sums."""
        if self._engine_forces is not None:
            self.last_contacts, self.per_link, self.tau_c = None, {}, None
            self._generalized = self._engine_forces()
        else:
            self.link_wrenches()

    def contact_term(self) -> list:
        """W tau_c from a fresh contact query (the emulator's per-substep input, eq. 4's A tau_c)."""
        self.query()
        if self._generalized is not None:
            return (self._WT @ self._generalized).tolist()
        return self.weighted(self.per_link)

    def link_wrenches(self) -> dict:
        """One contact query of the engine's contact points: per touched hand link the summed world force
        F and moment about the world origin M = sum p x F, as [Fx, Fy, Fz, Mx, My, Mz]. The force on the
        hand link is the normal part plus s (f1 d1 + f2 d2), s = sign((d1 x d2) . n)
        (physics.contact_force_on_a, inlined: it runs for every contact of every substep)."""
        cs = self.hand.contacts()
        self.last_contacts = cs
        per_link = {}
        for c in cs:
            fn, f1, f2 = c[9], c[10], c[12]
            if fn == 0.0 and f1 == 0.0 and f2 == 0.0:
                continue                     # a contact within the margin that carries no force
            n, d1, d2 = c[7], c[11], c[13]
            if ((d1[1] * d2[2] - d1[2] * d2[1]) * n[0] + (d1[2] * d2[0] - d1[0] * d2[2]) * n[1]
                    + (d1[0] * d2[1] - d1[1] * d2[0]) * n[2]) < 0.0:
                f1, f2 = -f1, -f2
            fx = fn * n[0] + f1 * d1[0] + f2 * d2[0]
            fy = fn * n[1] + f1 * d1[1] + f2 * d2[1]
            fz = fn * n[2] + f1 * d1[2] + f2 * d2[2]
            px, py, pz = c[5]
            acc = per_link.get(c[3])
            if acc is None:
                per_link[c[3]] = [fx, fy, fz, py * fz - pz * fy, pz * fx - px * fz, px * fy - py * fx]
            else:
                acc[0] += fx
                acc[1] += fy
                acc[2] += fz
                acc[3] += py * fz - pz * fy
                acc[4] += pz * fx - px * fz
                acc[5] += px * fy - py * fx
        self.per_link = per_link
        self.tau_c = None                    # tau_c itself is formed on demand (joint_torques)
        return per_link

    def weighted(self, per_link) -> list:
        """W tau_c (one value per row of W) without forming tau_c: for a link L with summed force F and
        moment M (about the world origin), sum over the axes acting on L of W_k w a . (M - o x F) =
        M . U_L - F . V_L with U_L = sum W_k w a and V_L = sum W_k w (a x o) (a . (o x F) = F . (a x o));
        U_L and V_L are cached with the axis geometry."""
        out = [0.0] * self._n_w
        if not per_link:
            return out
        if self._age >= self.geometry_refresh:
            self._refresh_geometry(per_link)
        else:
            new = [li for li in per_link if li not in self._link_uv]
            if new:                          # links touched since the last refresh
                self._refresh_geometry(new)
        uv_all = self._link_uv
        for li, (fx, fy, fz, mx, my, mz) in per_link.items():
            uv = uv_all.get(li)
            if uv is None:
                uv = uv_all[li] = self._link_uv_of(li)
            for a_, (ux, uy, uz, vx, vy, vz) in enumerate(uv):
                out[a_] += mx * ux + my * uy + mz * uz - (fx * vx + fy * vy + fz * vz)
        return out

    def _link_uv_of(self, li) -> list:
        """(U_L, V_L) of link li per row of W, from the geometry cache (see weighted)."""
        geo, coef = self._geo, self._axis_coef
        uv = []
        for a_ in range(self._n_w):
            ux = uy = uz = vx = vy = vz = 0.0
            for ai in self._link_axes.get(li, ()):
                (ax, ay, az), (ox, oy, oz) = geo[ai]
                c = coef[a_][ai]
                ux += c * ax
                uy += c * ay
                uz += c * az
                vx += c * (ay * oz - az * oy)
                vy += c * (az * ox - ax * oz)
                vz += c * (ax * oy - ay * ox)
            uv.append((ux, uy, uz, vx, vy, vz))
        return uv

    def tau_c_from(self, per_link) -> list:
        """tau_c on the underactuated joints (model.underactuated order) from per-link wrench sums and
        the geometry cache: tau_c[k] = sum over axes of k of w a . (M - o x F) on the links below."""
        tau_c = [0.0] * self.n_u
        if not per_link:
            return tau_c
        self._refresh_geometry(per_link)
        axes, geo = self._axes, self._geo
        for li, (fx, fy, fz, mx, my, mz) in per_link.items():
            for ai in self._link_axes.get(li, ()):
                (ax, ay, az), (ox, oy, oz) = geo[ai]
                tx = mx - (oy * fz - oz * fy)
                ty = my - (oz * fx - ox * fz)
                tz = mz - (ox * fy - oy * fx)
                tau_c[axes[ai][0]] += axes[ai][4] * (ax * tx + ay * ty + az * tz)
        return tau_c

    def joint_torques(self) -> list:
        """tau_c of the last query, formed once (kept in self.tau_c)."""
        if self.tau_c is None:
            g = self._generalized
            self.tau_c = (self._T @ g).tolist() if g is not None else self.tau_c_from(self.per_link)
        return self.tau_c

    def compute(self) -> list:
        """tau_c from a fresh contact query with freshly read joint axes (the exact value)."""
        self.expire()
        self.query()
        return self.joint_torques()

    # ---- geometry cache -----------------------------------------------------------------------------
    def _refresh_geometry(self, links) -> None:
        """Make sure the geometry cache covers every axis acting on these links; a new cache every
        geometry_refresh substeps (the joint axes move little in a few ms; the reference measured the
        contact feedback at 27 us instead of 59 us per substep with a 5 ms refresh)."""
        if self._age >= self.geometry_refresh:
            self._geo, self._link_uv, self._age = {}, {}, 0
        geo = self._geo
        missing = sorted({ai for li in links for ai in self._link_axes.get(li, ()) if ai not in geo})
        if missing:
            self._axis_geometry(missing)

    def _axis_geometry(self, axis_ids) -> None:
        """World joint axis a and joint point o of the given tau_c axes into the geometry cache, from one
        cached link-frame read (computeForwardKinematics=0: the frames the contacts were solved with)."""
        axes, fast, geo = self._axes, self._axis_fast, self._geo
        frames = self.hand.link_frames([axes[ai][1] for ai in axis_ids])
        for ai, (o, qo) in zip(axis_ids, frames):
            fp = fast[ai]
            if fp is not None:               # columns of the frame's rotation matrix, no full rotation
                x, y, z, qw = qo
                i, sgn, px = fp
                if i == 0:
                    a = (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + z * qw), 2.0 * (x * z - y * qw))
                elif i == 1:
                    a = (2.0 * (x * y - z * qw), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + x * qw))
                else:
                    a = (2.0 * (x * z + y * qw), 2.0 * (y * z - x * qw), 1.0 - 2.0 * (x * x + y * y))
                if sgn < 0.0:
                    a = (-a[0], -a[1], -a[2])
                if px != 0.0:
                    o = (o[0] + px * (1.0 - 2.0 * (y * y + z * z)), o[1] + px * 2.0 * (x * y + z * qw),
                         o[2] + px * 2.0 * (x * z - y * qw))
            else:
                _, _, axis, point, _ = axes[ai]
                a = physics.quat_rotate(qo, axis)
                if point[0] or point[1] or point[2]:
                    d = physics.quat_rotate(qo, point)
                    o = (o[0] + d[0], o[1] + d[1], o[2] + d[2])
            geo[ai] = (a, o)
