"""Accelerations of the fixed point ``x = G(x)`` of coupling iterations (and the static start).

``G`` is one pass of the subsystems: from a guess ``x`` of the coupling values it returns their
new values ``G(x)``; the residual is ``r = G(x) - x``.  An acceleration proposes the next guess
from the passes so far.  Template (cf. ``scipy.integrate.OdeSolver``): the public methods check
and keep the bookkeeping, a subclass implements :meth:`Acceleration._impl`.

* :class:`Constant`: ``x' = x + omega r``.
* :class:`Aitken`: the same with ``omega`` updated by Aitken's delta-squared rule,
  ``omega_k = -omega_{k-1} r_{k-1}.(r_k - r_{k-1}) / |r_k - r_{k-1}|^2`` (Küttler & Wall 2008).
* :class:`IQNILS`: interface quasi-Newton with an inverse Jacobian from least squares
  (Degroote, Bathe & Vierendeels 2009): with ``V`` the differences of residuals and ``W`` those
  of ``G(x)``, ``c = argmin |V c + r|`` and ``x' = G(x) + W c``; the columns of the last
  ``reuse`` macro steps are kept (the first pass of a macro step uses them), those nearly dependent
  on the newer ones dropped by a QR2 filter (:func:`qr_filter`, Haelterman et al. 2016).

Vectors mix units (forces, displacements): inner products and least squares are taken on
``x / scale``, the scale given by :meth:`Acceleration.start` (None: unscaled).
"""
from __future__ import annotations

import numba
import numpy as np
from scipy.linalg import solve_triangular


class Acceleration:
    """Base: ``start(scale)`` once per fixed-point problem, then ``next(x, gx)`` per pass."""

    def __init__(self, relaxation: float = 0.5):
        if not 0 < relaxation <= 1:
            raise ValueError(f"relaxation: {relaxation!r}; allowed 0 < relaxation <= 1")
        self.relaxation = float(relaxation)
        self.scale: np.ndarray | None = None

    def start(self, scale: np.ndarray | None = None) -> None:
        """Begin a new fixed-point problem (a macro step or the static start)."""
        self.scale = scale
        self._start()

    def next(self, x: np.ndarray, gx: np.ndarray) -> np.ndarray:
        """The next guess after the pass ``gx = G(x)`` (same shapes)."""
        if x.shape != gx.shape:
            raise ValueError(f"acceleration: x {x.shape} and G(x) {gx.shape} differ")
        return self._impl(x, gx)

    def _scaled(self, v: np.ndarray) -> np.ndarray:
        """``v / scale`` (rows of a matrix), ``v`` itself unscaled."""
        s = self.scale
        return v if s is None else (v / s if v.ndim == 1 else v / s[:, None])

    def finish(self) -> None:
        """The fixed point was accepted (what a reuse keeps is stored here)."""

    def _start(self) -> None:
        pass

    def _impl(self, x: np.ndarray, gx: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class Constant(Acceleration):
    """Constant under-relaxation ``x' = x + omega (G(x) - x)``."""

    def _impl(self, x, gx):
        return x + self.relaxation * (gx - x)


class Aitken(Acceleration):
    """Aitken's dynamic relaxation, starting from ``relaxation``."""

    def _start(self):
        self._omega, self._r = self.relaxation, None

    def _impl(self, x, gx):
        r = gx - x
        if self._r is not None:
            dr = r - self._r
            sr, sdr = self._scaled(self._r), self._scaled(dr)
            if sdr @ sdr > 0:
                self._omega = -self._omega * float(sr @ sdr) / float(sdr @ sdr)
        self._r = r
        return x + self._omega * r


FILTER = 1e-2  # QR2 filter: a reused column whose new direction is below this fraction goes


def qr_filter(V: np.ndarray, eps: float, kept: int = 0) -> np.ndarray:
    """Indices of the columns of ``V`` (newest first) that the QR2 filter of Haelterman et al.
    (2016) keeps: beyond the first ``kept`` (always kept), column ``i`` is dropped when its part
    orthogonal to the columns kept before it (Gram–Schmidt) is below ``eps`` times its norm
    (nearly dependent columns of past macro steps make the least squares ill-conditioned and
    the reused quasi-Newton step blow up)."""
    keep, _, _, _ = _qr2(np.asarray(V, dtype=float), np.zeros(V.shape[0]), eps, kept)
    return np.flatnonzero(keep)


@numba.njit(cache=True)
def _qr2(V, b, eps, kept):
    """:func:`qr_filter`'s Gram–Schmidt (twice, Giraud et al. 2005) with the factors of the
    least squares ``min |V[:, keep] c - b|``: the kept mask, ``R`` (r x cols: ``V[:, keep] =
    Q R[:, keep]``, Q the m x r orthonormal basis built), ``Q^T b`` and whether every kept
    column added a basis vector (then ``R[:, keep]`` is upper triangular).  Compiled loops, no
    BLAS: numpy's threaded BLAS took milliseconds for these small products on 2 loaded cores."""
    m, cols = V.shape
    Qt = np.zeros((min(m, cols), m))  # the basis, one row per vector
    R = np.zeros((min(m, cols), cols))
    keep = np.zeros(cols, np.bool_)
    w = np.empty(m)
    r, triangular = 0, True
    for i in range(cols):
        w[:] = V[:, i]
        norm_v = np.sqrt(np.sum(w * w))
        for _ in range(2):
            for j in range(r):
                c = 0.0
                for p in range(m):
                    c += Qt[j, p] * w[p]
                R[j, i] += c
                for p in range(m):
                    w[p] -= c * Qt[j, p]
        n = np.sqrt(np.sum(w * w))
        if i < kept or n > eps * norm_v:
            keep[i] = True
            if r < m and n > 0:
                Qt[r] = w / n
                R[r, i] = n
                r += 1
            else:
                triangular = False
    qb = np.zeros(r)
    for j in range(r):
        for p in range(m):
            qb[j] += Qt[j, p] * b[p]
    return keep, R[:r], qb, triangular


def _least_squares(V: np.ndarray, b: np.ndarray, eps: float, kept: int, rcond: float):
    """``(keep, c)``: the QR2-filtered columns of ``V`` and ``c = argmin |V[:, keep] c - b|``,
    by back substitution when the kept columns are independent (their diagonal within ``rcond``
    of the largest), else by ``lstsq`` with ``rcond`` on the filter's factor."""
    keep, R, qb, triangular = _qr2(V, b, eps, kept)
    Rk = R[:, keep]
    if not Rk.size:  # every column zero
        return keep, np.zeros(int(keep.sum()))
    d = np.abs(np.diag(Rk))
    if triangular and d.min() > rcond * d.max():
        return keep, solve_triangular(Rk, qb)
    return keep, np.linalg.lstsq(Rk, qb, rcond=rcond)[0]


class IQNILS(Acceleration):
    """IQN-ILS with the columns of the last ``reuse`` macro steps (0: none)."""

    def __init__(self, relaxation: float = 0.5, reuse: int = 8, rcond: float = 1e-10,
                 filter: float = FILTER):
        super().__init__(relaxation)
        if reuse < 0:
            raise ValueError(f"reuse: {reuse!r}; allowed >= 0")
        self.reuse, self.rcond, self.filter = int(reuse), rcond, float(filter)
        self._old: list[tuple[np.ndarray, np.ndarray]] = []  # (V, W) unscaled, newest first

    def _start(self):
        self._last = None  # (r, G(x)) of the previous pass, unscaled
        self._cols: list[tuple[np.ndarray, np.ndarray]] = []  # this macro step's (dr, dg)

    def _impl(self, x, gx):
        r = gx - x
        if self._last is not None:
            self._cols.insert(0, (r - self._last[0], gx - self._last[1]))
        self._last = (r, gx)
        cols = self._cols + [c for V, W in self._old for c in zip(V.T, W.T, strict=False)]
        if not cols:
            return x + self.relaxation * r
        V = self._scaled(np.array([c[0] for c in cols]).T)  # kept unscaled: the scale
        W = np.array([c[1] for c in cols]).T                # changes between macro steps
        # this macro step's columns all kept
        keep, c = _least_squares(V, -self._scaled(r), self.filter, len(self._cols), self.rcond)
        return gx + W[:, keep] @ c

    def finish(self):
        if self.reuse and self._cols:
            V = np.array([c[0] for c in self._cols]).T
            W = np.array([c[1] for c in self._cols]).T
            self._old = [(V, W), *self._old][:self.reuse]


ACCELERATIONS = {"constant": Constant, "aitken": Aitken, "iqn-ils": IQNILS}


def make_acceleration(name: str, relaxation: float = 0.5, reuse: int = 8) -> Acceleration:
    """The acceleration called ``name`` (``constant``, ``aitken`` or ``iqn-ils``)."""
    if name not in ACCELERATIONS:
        raise ValueError(f"acceleration: unknown {name!r}; one of {sorted(ACCELERATIONS)}")
    if name == "iqn-ils":
        return IQNILS(relaxation, reuse)
    return ACCELERATIONS[name](relaxation)
