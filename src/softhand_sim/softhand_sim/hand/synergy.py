"""Adaptive-synergy math (paper Sect. 5.1, eqs. 2-8), numpy only.

Notation: n_a synergies (tendons), n_u underactuated joints; R (n_a x n_u) the transmission, E (n_u x n_u)
the joint stiffness, q_rest the rest pose. With M = (R E^-1 R^T)^-1 (Sect. 5 of synergy_emulation.md):

    A = effort_scaling * M R E^-1                     f = A tau_c + B s            (eq. 4)
    B = M sigma_scaling                               q = q_rest + C tau_c + D s   (eq. 5)
    C = effort_scaling * (-E^-1 + E^-1 R^T M R E^-1)
    D = E^-1 R^T M sigma_scaling
    tau = R^T f - E (q - q_rest)                                                    (eqs. 3, 8)
    tau + G(q) is what the joints get                                               (eq. 6)

with s = sigma + sigma_offset (eq. 7: the synergy command sigma in [0, 1], 0 open, 1 closed; the
scaling is folded into B and D as in the 2016 emulator). With effort_scaling = -1 these are the exact
equilibrium R^T f - E (q - q_rest) + tau_c = 0, R (q - q_rest) = sigma_scaling * s. A configuration
dependent transmission R(q) is supported by passing ``R_of_q``; the matrices are then recomputed for
the R of the current q (the paper's small-displacement assumption between substeps).

``AdaptiveSynergy`` is the reference (numpy). ``SubstepLaw`` is the same law for the emulator's 1 ms
substep in plain Python floats (numpy's per-call overhead exceeds the arithmetic of these tiny arrays),
with the emulator's clamps: the tendon cannot push or exceed its cap, the joint springs' target stays
inside the joint limits; test_synergy pins it to the reference over random states.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


class SynergyError(ValueError):
    """Malformed synergy parameters (shapes, singular R E^-1 R^T, non-positive stiffness)."""


@dataclass(frozen=True)
class SynergyMatrices:
    M: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray


class AdaptiveSynergy:
    """The adaptive-synergy transmission of one hand.

    R: (n_a, n_u) or (n_u,) for one synergy; E: (n_u,) diagonal or (n_u, n_u); q_rest: (n_u,);
    sigma_scaling, sigma_offset: scalars or (n_a,); R_of_q: optional callable q_u -> R.
    """

    def __init__(self, R, E, q_rest=None, sigma_scaling=1.0, sigma_offset=0.0, effort_scaling=-1.0,
                 R_of_q=None):
        R = np.atleast_2d(np.asarray(R, dtype=float))
        n_a, n_u = R.shape
        E = np.asarray(E, dtype=float)
        if E.ndim == 1:
            E = np.diag(E)
        if E.shape != (n_u, n_u):
            raise SynergyError(f'E must be {n_u}x{n_u} (or {n_u} diagonal entries), got {E.shape}')
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(E))):
            raise SynergyError('R and E must be finite')
        if np.any(np.linalg.eigvalsh(0.5 * (E + E.T)) <= 0):
            raise SynergyError('E must be positive definite (joint stiffness > 0)')
        q_rest = np.zeros(n_u) if q_rest is None else np.asarray(q_rest, dtype=float).reshape(-1)
        if q_rest.shape != (n_u,):
            raise SynergyError(f'q_rest must have {n_u} entries, got {q_rest.shape[0]}')
        self.n_a, self.n_u = n_a, n_u
        self.R0 = R
        self.E = E
        self.E_inv = np.linalg.inv(E)
        self.q_rest = q_rest
        self.sigma_scaling = np.broadcast_to(np.asarray(sigma_scaling, dtype=float), (n_a,)).copy()
        self.sigma_offset = np.broadcast_to(np.asarray(sigma_offset, dtype=float), (n_a,)).copy()
        self.effort_scaling = float(effort_scaling)
        self.R_of_q = R_of_q
        self._const = self._matrices(R)

    def _matrices(self, R) -> SynergyMatrices:
        R = np.atleast_2d(np.asarray(R, dtype=float))
        if R.shape != (self.n_a, self.n_u):
            raise SynergyError(f'R must be {self.n_a}x{self.n_u}, got {R.shape}')
        rer = R @ self.E_inv @ R.T
        if np.linalg.cond(rer) > 1e12:
            raise SynergyError('R E^-1 R^T is singular: a synergy moves no joint')
        M = np.linalg.inv(rer)
        es, ss = self.effort_scaling, np.diag(self.sigma_scaling)
        A = es * M @ R @ self.E_inv
        B = M @ ss
        C = es * (-self.E_inv + self.E_inv @ R.T @ M @ R @ self.E_inv)
        D = self.E_inv @ R.T @ M @ ss
        return SynergyMatrices(M, A, B, C, D)

    def R(self, q_u=None) -> np.ndarray:
        """The transmission at q_u (constant unless R_of_q was given)."""
        if self.R_of_q is None or q_u is None:
            return self.R0
        return np.atleast_2d(np.asarray(self.R_of_q(np.asarray(q_u, dtype=float)), dtype=float))

    def matrices(self, q_u=None) -> SynergyMatrices:
        """A, B, C, D (eqs. 4-5) at q_u."""
        if self.R_of_q is None or q_u is None:
            return self._const
        return self._matrices(self.R(q_u))

    def s(self, sigma) -> np.ndarray:
        """Eq. 7: actuator displacement from the synergy command, s = sigma + sigma_offset."""
        return np.broadcast_to(np.asarray(sigma, dtype=float), (self.n_a,)) + self.sigma_offset

    def tendon_force(self, sigma, tau_c=None, q_u=None) -> np.ndarray:
        """Eq. 4: f = A tau_c + B s; tau_c (n_u,) are the contact torques on the joints (J^T f_c)."""
        m = self.matrices(q_u)
        f = m.B @ self.s(sigma)
        if tau_c is not None:
            f = f + m.A @ np.asarray(tau_c, dtype=float)
        return f

    def joint_torques(self, f, q_u) -> np.ndarray:
        """Eqs. 3 and 8: tau = R^T f - E (q - q_rest) (gravity compensation is added by the caller, eq. 6)."""
        q_u = np.asarray(q_u, dtype=float)
        return self.R(q_u).T @ np.atleast_1d(np.asarray(f, dtype=float)) - self.E @ (q_u - self.q_rest)

    def equilibrium(self, sigma, tau_c=None, q_u=None) -> np.ndarray:
        """Eq. 5: q = q_rest + C tau_c + D s, the configuration the hand settles at."""
        m = self.matrices(q_u)
        q = self.q_rest + m.D @ self.s(sigma)
        if tau_c is not None:
            q = q + m.C @ np.asarray(tau_c, dtype=float)
        return q

    def free_closure(self, sigma) -> np.ndarray:
        """q_rest + D s: the equilibrium without contact (not clamped to joint limits)."""
        return self.equilibrium(sigma)

    def residual(self, q_u, f, tau_c) -> np.ndarray:
        """R^T f - E (q - q_rest) + tau_c: zero at a contact equilibrium."""
        return self.joint_torques(f, q_u) + np.asarray(tau_c, dtype=float)

    def substep_law(self, f_max=None, lower=None, upper=None, limit_margin: float = 0.01,
                    limit_stiffness: float = 1.0) -> SubstepLaw:
        """This law as a SubstepLaw (plain floats, with the tendon and joint-limit clamps)."""
        return SubstepLaw(self, f_max, lower, upper, limit_margin, limit_stiffness)


class SubstepLaw:
    """Eqs. 4, 6-8 of an AdaptiveSynergy in plain Python lists, for one emulator substep.

    f_max: the tendon cap (scalar or one per synergy; None = no cap); lower, upper: the underactuated
    joints' limits (None = none); limit_margin (rad) and limit_stiffness (N m/rad): the joint springs'
    target q_rest + E^-1 R^T f is clamped limit_margin inside the limits (never excluding the rest pose)
    and a soft spring limit_stiffness acts beyond them, so no torque is held against a hard stop.
    E must be diagonal (the URDF block gives one stiffness per joint). A, B, Rt (R^T) are lists of rows;
    at(q_u) re-evaluates them for a configuration-dependent R. The expressions are evaluated in a fixed
    order (the emulator's runs are reproduced bit for bit); the reference is AdaptiveSynergy.
    """

    def __init__(self, synergy: AdaptiveSynergy, f_max=None, lower=None, upper=None,
                 limit_margin: float = 0.01, limit_stiffness: float = 1.0):
        if not (limit_margin >= 0 and limit_stiffness >= 0):
            raise ValueError('limit_margin and limit_stiffness must be >= 0')
        E = synergy.E
        if np.any(E != np.diag(np.diag(E))):
            raise SynergyError('the substep law needs a diagonal E (one stiffness per joint)')
        self.synergy = synergy
        self.n_a, self.n_u = synergy.n_a, synergy.n_u
        mats = synergy.matrices()
        self.A = mats.A.tolist()
        self.B = mats.B.tolist()
        self.Rt = synergy.R().T.tolist()
        self.E = np.diag(E).tolist()
        self.q_rest = synergy.q_rest.tolist()
        self.s_off = synergy.sigma_offset.tolist()
        self.f_max = [math.inf] * self.n_a if f_max is None else [
            float(x) for x in np.broadcast_to(np.asarray(f_max, dtype=float), (self.n_a,))]
        self.k_lim = float(limit_stiffness)
        lower = [-math.inf] * self.n_u if lower is None else lower
        upper = [math.inf] * self.n_u if upper is None else upper
        self.zone_lo = [min(lo + limit_margin, r) for lo, r in zip(lower, self.q_rest)]
        self.zone_hi = [max(hi - limit_margin, r) for hi, r in zip(upper, self.q_rest)]

    def at(self, q_u) -> None:
        """A, B and R^T at q_u (a configuration-dependent R: the small-displacement assumption per
        substep)."""
        mats = self.synergy.matrices(q_u)
        self.A, self.B = mats.A.tolist(), mats.B.tolist()
        self.Rt = self.synergy.R(q_u).T.tolist()

    def s(self, sigma) -> list:
        """Eq. 7: s = sigma + sigma_offset."""
        return [x + off for x, off in zip(sigma, self.s_off)]

    def contact_term(self, tau_c) -> list:
        """A tau_c, eq. 4's contact term."""
        return [sum(c * x for c, x in zip(row, tau_c)) for row in self.A]

    def tendon_force(self, s, contact) -> list:
        """Eq. 4 with the tendon clamp: f = min(f_max, max(0, B s + contact)), contact = A tau_c (a
        tendon cannot push)."""
        return [min(fm, max(0.0, sum(b * x for b, x in zip(row, s)) + ct))
                for row, ct, fm in zip(self.B, contact, self.f_max)]

    def joint_torques(self, f, q_u) -> list:
        """Eqs. 8 and 3: tau = R^T f - E (q - q_rest) = E (q_target - q), q_target = q_rest + E^-1 R^T f
        clamped inside the limits, plus the soft limit springs beyond them (G(q) is the caller's, eq. 6)."""
        k_lim = self.k_lim
        if self.n_a == 1:
            f0 = f[0]
            drive = [r[0] * f0 for r in self.Rt]
        else:
            drive = [sum(r * x for r, x in zip(rk, f)) for rk in self.Rt]
        tau_u = []
        for qk, ek, rest, dk, lo, hi in zip(q_u, self.E, self.q_rest, drive, self.zone_lo, self.zone_hi):
            target = rest + dk / ek
            target = hi if target > hi else (lo if target < lo else target)
            t = ek * (target - qk)
            if qk > hi:
                t -= k_lim * (qk - hi)
            elif qk < lo:
                t += k_lim * (lo - qk)
            tau_u.append(t)
        return tau_u
