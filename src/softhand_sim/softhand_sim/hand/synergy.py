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
"""

from __future__ import annotations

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
