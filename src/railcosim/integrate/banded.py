"""Symmetric banded matrices: storage, Cholesky factorisation and compiled kernels.

Storage (``b`` = half bandwidth, ``n`` = size):
* ``2w + 1`` diagonals (:func:`diagonals`) for matrix–vector products;
* an ``L D L^T`` factor (``L`` unit lower triangular, from the Cholesky factor) kept twice,
  ``lrow[i, k] = L[i, i - k]`` (forward sweep) and ``lcol[j, k] = L[j + k, j]`` (backward
  sweep), ``k = 1..b``, so both sweeps read memory contiguously and each row depends on the
  previous one through a single multiply-add; column ``k = 0`` holds ``1 / D[i]``
  (solved by :func:`railcosim.integrate.newmark_kernel.band_solve`).
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp


def half_bandwidth(A: sp.spmatrix) -> int:
    A = sp.coo_matrix(A)
    return int(np.max(np.abs(A.row - A.col), initial=0))


def cholesky_band(A: sp.spmatrix, b: int) -> tuple[np.ndarray, np.ndarray]:
    """``L D L^T`` factor of a symmetric positive definite matrix of half bandwidth <= ``b``."""
    A = sp.coo_matrix(A)
    n = A.shape[0]
    low = np.zeros((b + 1, n))  # LAPACK lower storage: low[i - j, j] = A[i, j]
    keep = A.row >= A.col
    np.add.at(low, (A.row[keep] - A.col[keep], A.col[keep]), A.data[keep])
    cb = sla.cholesky_banded(low, lower=True)  # cb[i - j, j] = Lc[i, j], A = Lc Lc^T
    cb = cb / cb[0][None, :]  # unit lower L = Lc diag(1 / Lc_jj), D = diag(Lc_jj^2)
    inv_d = 1.0 / sla.cholesky_banded(low, lower=True)[0] ** 2
    lcol = np.ascontiguousarray(cb.T)  # lcol[j, k] = L[j + k, j]
    lrow = np.zeros((n, b + 1))
    for k in range(b + 1):
        lrow[k:, k] = cb[k, : n - k]  # L[i, i - k]
    lrow[:, 0] = lcol[:, 0] = inv_d
    return lrow, lcol


def diagonals(A: sp.spmatrix, w: int) -> np.ndarray:
    """``2w + 1`` diagonals of ``A``: ``D[w + o, i] = A[i, i + o]`` for ``|o| <= w`` (zero-padded)."""
    A = sp.coo_matrix(A)
    D = np.zeros((2 * w + 1, A.shape[0]))
    np.add.at(D, (A.col - A.row + w, A.row), A.data)
    return D
