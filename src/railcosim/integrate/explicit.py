"""Explicit central-difference integration of M a + C v + K x = f(t) with a lumped mass.

Velocity-Verlet form with the damping force taken at the half-step velocity (Belytschko,
Liu & Moran 2000, box 6.1):

    v_{n+1/2} = v_n + dt/2 a_n,         x_{n+1} = x_n + dt v_{n+1/2},
    a_{n+1}   = M^-1 (f_{n+1} - K x_{n+1} - C v_{n+1/2}),   v_{n+1} = v_{n+1/2} + dt/2 a_{n+1}.

Per mode (omega, modal damping rate eta = 2 xi omega) this is x_{n+1} = (2 - W^2 - c) x_n
- (1 - c) x_{n-1} with W = omega dt, c = eta dt; the Jury conditions give the exact bound
W^2 + 2 c <= 4, i.e. dt <= (sqrt(eta^2 + 4 omega^2) - eta) / omega^2
= (2/omega)(sqrt(1 + xi^2) - xi).  With C = beta K, eta = beta omega^2 and the highest mode
governs.  :func:`stable_time_step` evaluates the bound with omega_max^2 = lambda_max(M^-1 K) and
eta_max = lambda_max(M^-1 C) (exact for
Rayleigh damping; for the boundary dashpots, which do not commute with K, it combines two upper
bounds of the modal values and is applied with a safety factor, 0.9 by default).
"""
from __future__ import annotations

import math

import numba
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import SubsystemDiverged
from .hht import LinearIntegrator


@numba.njit(cache=True)
def _drift(x, v, a, dt, beta, z):
    """In place: v <- v + dt/2 a, x <- x + dt v, z = x + beta v; returns max |x| (NaN if any)."""
    peak = 0.0
    for i in range(x.size):
        vi = v[i] + 0.5 * dt * a[i]
        xi = x[i] + dt * vi
        v[i], x[i], z[i] = vi, xi, xi + beta * vi
        ax = abs(xi)
        if not ax <= peak and not math.isnan(peak):
            peak = ax
    return peak


@numba.njit(cache=True)
def _kick(a, v, f, g, m_inv, dt):
    """In place: a <- M^-1 (f - g), v <- v + dt/2 a."""
    for i in range(a.size):
        ai = m_inv[i] * (f[i] - g[i])
        a[i] = ai
        v[i] += 0.5 * dt * ai


def _lambda_max(A: sp.spmatrix, m: np.ndarray, tol: float) -> float:
    """Largest eigenvalue of M^-1 A for a diagonal M = diag(m) (Lanczos on M^-1/2 A M^-1/2)."""
    s = 1.0 / np.sqrt(m)
    S = sp.diags(s) @ A @ sp.diags(s)
    if S.nnz == 0:
        return 0.0
    if S.shape[0] < 50:
        return float(np.linalg.eigvalsh(S.toarray())[-1])
    return float(spla.eigsh(S, k=1, which="LA", tol=tol, return_eigenvectors=False)[0])


def stable_time_step(m: np.ndarray, C, K, rayleigh_beta: float = 0.0, safety: float = 0.9,
                     tol: float = 1e-4) -> float:
    """safety * (sqrt(eta^2 + 4 omega^2) - eta) / omega^2 [s] (module docstring), with the
    total damping C + rayleigh_beta K and the lumped masses ``m`` [kg]."""
    K = sp.csr_matrix(K)
    omega2 = _lambda_max(K, m, tol)
    eta = _lambda_max(sp.csr_matrix(C) + rayleigh_beta * K, m, tol)
    return safety * (np.sqrt(eta ** 2 + 4.0 * omega2) - eta) / omega2


class CentralDifference(LinearIntegrator):
    """Explicit central differences (module docstring); ``step(f_next)`` advances by ``dt``.

    Parameters
    ----------
    M_lumped : array (n,) or diagonal sparse matrix
        Lumped masses [kg], all > 0.
    C, K : sparse (n, n)
        Damping [N s/m] and stiffness [N/m].
    dt : float or None
        Time step [s]; None: :func:`stable_time_step` with ``safety``.
    rayleigh_beta : float
        Extra stiffness-proportional damping [s]: total damping C + rayleigh_beta K.
    """

    def __init__(self, M_lumped, C, K, dt: float | None = None, *, rayleigh_beta: float = 0.0,
                 safety: float = 0.9, name: str = "central-difference", limit: float = np.inf):
        m = M_lumped.diagonal() if sp.issparse(M_lumped) else np.asarray(M_lumped, float)
        if not np.all(m > 0):
            raise ValueError("lumped masses must all be > 0")
        self.m_inv = 1.0 / m
        if dt is None:
            dt = stable_time_step(m, C, K, rayleigh_beta, safety)
        super().__init__(C, K, dt, rayleigh_beta, name, limit)
        self._z = np.empty(0)  # x + beta v, reused by step

    def consistent_acceleration(self) -> None:
        """a = M^-1 (f - C v - K x)."""
        self.a = self.m_inv * (self.f - self.internal_force(self.x, self.v))

    def set_load(self, f: np.ndarray) -> None:
        """Replace the load at the current time; a changes by M^-1 (f_new - f_old)."""
        f = np.array(f, dtype=float)
        self.a = self.a + self.m_inv * (f - self.f)
        self.f = f

    def step(self, f_next: np.ndarray) -> None:
        """Advance from t to t + dt with the load ``f_next`` at t + dt."""
        if self._z.shape != self.x.shape:
            self._z = np.empty_like(self.x)
        z = self._z
        peak = _drift(self.x, self.v, self.a, self.dt, self.rayleigh_beta, z)  # v: v_{n+1/2}
        self.t += self.dt
        if not peak < self.limit:
            raise SubsystemDiverged(self.name, self.t, "max |x|", peak)
        self.f[:] = f_next
        _kick(self.a, self.v, self.f, self._force(z, self.v), self.m_inv, self.dt)
