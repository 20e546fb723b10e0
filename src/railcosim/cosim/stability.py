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

Supports subsystems exposing a Newmark integrator ``integ`` (``x``, ``v``, ``a``), i.e. the
vehicle/track structural subsystems.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla

DENSE = 80  # unknowns up to which the map is built whole (eigenvalues of a dense matrix)
EPS = 1e-4  # relative perturbation: roundoff / EPS (large H) against Hertz curvature * EPS


class StepMap:
    """Linearised one-macro-step map of ``master`` at its current state (module docstring)."""

    def __init__(self, master, H: float, eps: float = EPS):
        self.m, self.H, self.eps = master, float(H), float(eps)
        for sub in master.subs:
            if not hasattr(sub, "integ"):
                raise ValueError(f"{sub.name}: the stability map needs Newmark subsystems")
        self.base = master.save_state()
        sx = max(max(float(np.max(np.abs(s.integ.x))) for s in master.subs), 1e-300)
        scales = []
        for sub in master.subs:
            n = sub.integ.x.size
            scales += [np.full(n, sx), np.full(n, sx / H), np.full(n, sx / H**2)]
        su = np.ones(master.layout.size)
        ref = {"x": sx, "v": sx / H}  # kinematics as the states; forces by their size
        for e in master.layout.entries:
            size = float(np.max(np.abs(master.u[e.slice])))
            su[e.slice] = ref.get(e.name.rsplit(".", 1)[-1], size if size > 0 else 1.0)
        self.n_hist = master.predictor.depth  # past values beyond u(t) = values[0]
        self.scale = np.concatenate(scales + [su] * (1 + self.n_hist))
        self.w0 = self._read()
        self.n = self.w0.size
        master.step(H)
        self.w1 = self._read()
        self.calls = 0

    def _read(self) -> np.ndarray:
        m = self.m
        parts = [q for s in m.subs for q in (s.integ.x, s.integ.v, s.integ.a)]
        return np.concatenate(parts + [m.u] + list(m.predictor.values[1:])) / self.scale

    def _write(self, w: np.ndarray) -> None:
        """Set the state ``w`` (scaled); the subsystems hold the coupling values of ``w``."""
        m, w = self.m, w * self.scale
        pos = 0
        for s in m.subs:
            for q in (s.integ.x, s.integ.v, s.integ.a):
                q[:] = w[pos:pos + q.size]
                pos += q.size
        n = m.layout.size
        m.u[:] = w[pos:pos + n]
        m.predictor.values[0] = m.u.copy()
        for j in range(1, self.n_hist + 1):
            m.predictor.values[j] = w[pos + j * n:pos + (j + 1) * n].copy()
        for sub, views in zip(m.subs, m.u_views, strict=False):
            sub.set_inputs(views)

    def apply(self, d: np.ndarray, exchange: bool = False) -> np.ndarray:
        """``J d`` (scaled); ``exchange``: first replace the coupling values of the perturbed
        state by the subsystems' outputs (a consistent start, for accuracy probes)."""
        self.calls += 1
        m = self.m
        m.restore_state(self.base)
        self._write(self.w0 + self.eps * np.real(d))
        if exchange:  # kinematics first, then the forces that depend on them
            for i in sorted(range(len(m.subs)), key=lambda i: bool(m.subs[i].feedthrough)):
                m.gather(i, m.t)
                for sub, views in zip(m.subs, m.u_views, strict=False):
                    sub.set_inputs(views)
            m.predictor.reset(m.t, m.u)
        m.step(self.H)
        out = (self._read() - self.w1) / self.eps
        m.restore_state(self.base)
        return out

    def matrix(self) -> np.ndarray:
        """The whole map (``n`` applications)."""
        return np.array([self.apply(e) for e in np.eye(self.n)]).T

    def spectral_radius(self, k: int = 6, tol: float = 1e-3, restarts: int = 10
                        ) -> tuple[float, bool]:
        """``(rho, converged)``: the largest eigenvalue magnitude (ARPACK above ``DENSE``,
        ``k`` eigenvalues to the relative accuracy ``tol``, at most about
        ``restarts * (ncv - k)`` applications).  Without convergence: the largest of the
        eigenvalues that converged (a lower bound of rho), NaN when none did."""
        if self.n <= DENSE:
            return float(np.max(np.abs(np.linalg.eigvals(self.matrix())))), True
        op = spla.LinearOperator((self.n, self.n), matvec=self.apply, dtype=float)
        v0 = np.random.default_rng(0).standard_normal(self.n)
        try:
            vals = spla.eigs(op, k=k, which="LM", tol=tol, ncv=min(self.n - 1, 7 * k),
                             maxiter=restarts, v0=v0, return_eigenvectors=False)
            return float(np.max(np.abs(vals))), True
        except spla.ArpackNoConvergence as exc:
            vals = exc.eigenvalues
            return (float(np.max(np.abs(vals))) if len(vals) else float("nan")), False


    def growth(self, steps: int) -> tuple[float, float]:
        """``(g, rate)`` of the power iteration ``d <- J d / |J d|`` from a random ``d`` over
        ``steps`` applications (each from the linearisation point): ``g`` the product of the
        norm ratios over the second half, ``rate = g^(1 / (steps - steps // 2))`` their mean,
        which tends to rho (for a complex pair, on average).  ``g`` is about
        ``rho^(steps / 2)`` times the transient of the modes that do not grow."""
        d, logs = self._random(), []
        for _ in range(steps):
            d = self.apply(d)
            size = float(np.linalg.norm(d))
            if not 0 < size < np.inf:
                return (float("inf"), float("inf")) if size else (0.0, 0.0)
            logs.append(np.log(size))
            d /= size
        tail = logs[steps // 2:]
        return float(np.exp(np.sum(tail))), float(np.exp(np.mean(tail)))

    def _random(self) -> np.ndarray:
        d = np.random.default_rng(1).standard_normal(self.n)
        return d / np.linalg.norm(d)


def spectral_radius(master, H: float, eps: float = EPS, k: int = 4) -> tuple[float, bool]:
    """Spectral radius of the one-macro-step map of ``master`` at its state (restored after)."""
    return StepMap(master, H, eps).spectral_radius(k)
