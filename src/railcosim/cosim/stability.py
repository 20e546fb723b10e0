"""Stability of a co-simulation: the spectral radius of its one-macro-step map, matrix-free.

The state of a co-simulation at a macro-step boundary is ``w = (z_1, ..., z_N, U)``: every
Newmark subsystem's ``z_i = (x, v, a)`` and the master's coupling values with the predictor's
history ``U``.  One macro step is a map ``w -> Phi(w)``; around a state ``w*`` (the static
state, where the Hertz contacts take their tangent stiffness) its linearisation is applied to a
direction ``d`` by a forward difference of two macro steps of the real master and subsystems,

    J d = (Phi(w* + eps S d) - Phi(w*)) / (eps S),

with ``S`` the diagonal scale (displacement ``s``, velocity ``s / H``, acceleration ``s / H^2``,
for the states and the coupling kinematics ``*.x``, ``*.v``; coupling forces their magnitude) that
keeps every perturbation ``eps`` relative.  The dominant
eigenvalues come from ARPACK (:func:`scipy.sparse.linalg.eigs`, a bounded number of
applications: the undamped and lightly damped track modes cluster at ``|lambda| = 1``, so a
stable map may not converge, while a growing mode does quickly); below ``DENSE`` unknowns the
whole matrix is built.  :meth:`StepMap.growth` is a power iteration with ``J`` instead, for the
verdict where ARPACK does not converge.  The macro step is stable when ``rho(J) <= 1`` (to the
difference's accuracy, about ``eps``); schemes, predictors and iterations are the master's own,
so the map is that of the configuration actually run (iterate to a tolerance far below ``eps``).

Supports subsystems exposing their dynamic state in :meth:`save_state`
(:meth:`~railcosim.cosim.subsystem.Subsystem.dynamic_slice`): the vehicle/track structural
subsystems and the FE soil (the sleeper/soil split), whose integrators factorise their operator
once per step size and reuse it for every application.
"""
from __future__ import annotations

from itertools import repeat

import numpy as np
import scipy.sparse.linalg as spla

DENSE = 80  # unknowns up to which the map is built whole (eigenvalues of a dense matrix)
EPS = 1e-4  # relative perturbation: roundoff / EPS (large H) against Hertz curvature * EPS


class StepMap:
    """Linearised one-macro-step map of ``master`` at its current state (module docstring)."""

    def __init__(self, master, H: float, eps: float = EPS):
        self.m, self.H, self.eps = master, float(H), float(eps)
        self.slices = [sub.dynamic_slice() for sub in master.subs]
        for sub, sl in zip(master.subs, self.slices, strict=True):
            if sl is None:
                raise ValueError(f"{sub.name}: the stability map needs subsystems exposing "
                                 "their dynamic state (dynamic_slice)")
        self.base = master.save_state()
        self._saved = [self.base[f"state/{i}"] for i in range(len(master.subs))]
        states = [z[sl] for z, sl in zip(self._saved, self.slices, strict=True)]
        sx = max(max(float(np.max(np.abs(z[:z.size // 3]))) for z in states), 1e-300)
        scales = []
        for z in states:
            n = z.size // 3
            scales += [np.full(n, sx), np.full(n, sx / H), np.full(n, sx / H**2)]
        su = np.ones(master.layout.size)
        ref = {"x": sx, "v": sx / H}  # kinematics as the states; forces by their size
        for e in master.layout.entries:
            size = float(np.max(np.abs(master.u[e.slice])))
            su[e.slice] = ref.get(e.name.rsplit(".", 1)[-1], size if size > 0 else 1.0)
        self.n_hist = master.predictor.depth  # past values beyond u(t) = values[0]
        self.scale = np.concatenate(scales + [su] * (1 + self.n_hist))
        self._cuts = np.cumsum([z.size for z in states])
        self._starts = np.concatenate([[0], self._cuts[:-1]])
        self.w0 = self._read()
        self.n = self.w0.size
        master.step(H)
        self.w1 = self._read()
        self.calls = 0
        self.last: np.ndarray | None = None  # the growth test's final direction

    def _read(self) -> np.ndarray:
        m = self.m
        parts = [sub.save_state()[sl] for sub, sl in zip(m.subs, self.slices, strict=True)]
        return np.concatenate(parts + [m.u] + list(m.predictor.values[1:])) / self.scale

    def _write(self, w: np.ndarray) -> None:
        """Set the state ``w`` (scaled) over the linearisation point's other entries; the
        subsystems hold the coupling values of ``w``."""
        m, w = self.m, w * self.scale
        for sub, z0, sl, a, b in zip(m.subs, self._saved, self.slices, self._starts,
                                     self._cuts, strict=True):
            z0 = z0.copy()
            z0[sl] = w[a:b]
            sub.restore_state(z0)
        m.t = float(self.base["t"][0])
        m.predictor.restore(self.base)
        pos, n = self._cuts[-1], m.layout.size
        m.u[:] = w[pos:pos + n]
        m.predictor.values[0] = m.u.copy()
        for j in range(1, self.n_hist + 1):
            m.predictor.values[j] = w[pos + j * n:pos + (j + 1) * n].copy()
        for sub, views in zip(m.subs, m.u_views, strict=False):
            sub.set_inputs(views)

    def apply(self, d: np.ndarray) -> np.ndarray:
        """``J d`` (scaled)."""
        self.calls += 1
        m = self.m
        self._write(self.w0 + self.eps * np.real(d))
        m.step(self.H)
        return (self._read() - self.w1) / self.eps

    def restore(self) -> None:
        """The master and its subsystems back at the linearisation point."""
        self.m.restore_state(self.base)

    def matrix(self) -> np.ndarray:
        """The whole map (``n`` applications)."""
        return np.array([self.apply(e) for e in np.eye(self.n)]).T

    def spectral_radius(self, k: int = 6, tol: float = 1e-3, restarts: int = 10,
                        v0: np.ndarray | None = None) -> tuple[float, bool]:
        """``(rho, converged)``: the largest eigenvalue magnitude (ARPACK above ``DENSE``,
        ``k`` eigenvalues to the relative accuracy ``tol``, at most about
        ``restarts * (ncv - k)`` applications, from ``v0`` (default random)).  Without
        convergence: the largest of the eigenvalues that converged (a lower bound of rho), NaN
        when none did."""
        if self.n <= DENSE:
            return float(np.max(np.abs(np.linalg.eigvals(self.matrix())))), True
        op = spla.LinearOperator((self.n, self.n), matvec=self.apply, dtype=float)
        v0 = np.random.default_rng(0).standard_normal(self.n) if v0 is None else v0
        try:
            vals = spla.eigs(op, k=k, which="LM", tol=tol, ncv=min(self.n - 1, max(7 * k, 20)),
                             maxiter=restarts, v0=v0, return_eigenvectors=False)
            return float(np.max(np.abs(vals))), True
        except spla.ArpackNoConvergence as exc:
            vals = exc.eigenvalues
            return (float(np.max(np.abs(vals))) if len(vals) else float("nan")), False

    def growth(self, steps: int, stop: float = np.inf) -> tuple[float, float]:
        """``(g, rate)`` of the power iteration ``d <- J d / |J d|`` from a random ``d`` over
        ``steps`` applications (each from the linearisation point): :func:`power_growth` of
        this map repeated; its final direction is kept in :attr:`last`."""
        g, rate, self.last = power_growth(repeat(self, steps), steps, stop)
        return g, rate

    def random(self) -> np.ndarray:
        """A random unit direction (seeded: the tests are reproducible)."""
        d = np.random.default_rng(1).standard_normal(self.n)
        return d / np.linalg.norm(d)


def power_growth(maps, steps: int, stop: float = np.inf) -> tuple[float, float, np.ndarray]:
    """``(g, rate, d)`` of the power iteration ``d <- J_k d / |J_k d|`` over the ``steps``
    maps ``J_k`` of the iterable ``maps`` (:class:`StepMap`, one per macro step: the same
    map repeated, or those along a path), from a random ``d``: ``g`` the product of the norm
    ratios over the second half, ``rate = g^(1 / (steps - steps // 2))`` their mean, which
    tends to rho for a repeated map (for a complex pair, on average).  ``g`` is about
    ``rho^(steps / 2)`` times the transient of the modes that do not grow.  The iteration
    ends early, ``g`` and ``rate`` then over the part of the second half done, once ``g``
    exceeds ``stop``; ``d`` is the final direction."""
    d, logs, half = None, [], steps // 2
    for i, J in enumerate(maps):
        d = J.apply(J.random() if d is None else d)
        size = float(np.linalg.norm(d))
        if not 0 < size < np.inf:
            return (float("inf"), float("inf"), d) if size else (0.0, 0.0, d)
        logs.append(np.log(size))
        d /= size
        if i >= half and np.sum(logs[half:]) > np.log(stop):
            break
    tail = logs[half:]
    return float(np.exp(np.sum(tail))), float(np.exp(np.mean(tail))), d


def spectral_radius(master, H: float, eps: float = EPS, k: int = 4) -> tuple[float, bool]:
    """Spectral radius of the one-macro-step map of ``master`` at its state (restored after)."""
    step = StepMap(master, H, eps)
    try:
        return step.spectral_radius(k)
    finally:
        step.restore()
