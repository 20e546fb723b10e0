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


def _ldlt_band(A: sp.spmatrix, b: int) -> tuple[np.ndarray, np.ndarray]:
    """``L D L^T`` of a banded SPD matrix as ``(lrow, lcol)`` (module docstring)."""
    A = sp.coo_matrix(A)
    n = A.shape[0]
    low = np.zeros((b + 1, n))  # LAPACK lower storage: low[i - j, j] = A[i, j]
    keep = A.row >= A.col
    np.add.at(low, (A.row[keep] - A.col[keep], A.col[keep]), A.data[keep])
    cb = sla.cholesky_banded(low, lower=True)  # cb[i - j, j] = Lc[i, j], A = Lc Lc^T
    inv_d = 1.0 / cb[0] ** 2
    cb = cb / cb[0][None, :]  # unit lower L = Lc diag(1 / Lc_jj), D = diag(Lc_jj^2)
    lcol = np.ascontiguousarray(cb.T)  # lcol[j, k] = L[j + k, j]
    lrow = np.zeros((n, b + 1))
    for k in range(b + 1):
        lrow[k:, k] = cb[k, : n - k]  # L[i, i - k]
    lrow[:, 0] = lcol[:, 0] = inv_d
    return lrow, lcol


TWISTED_MIN = 32  # smallest size solved from both ends


def cholesky_band(A: sp.spmatrix, b: int) -> tuple[np.ndarray, np.ndarray]:
    """``L D L^T`` factor of a symmetric positive definite matrix of half bandwidth <= ``b``.

    For ``b = 4`` and ``n >= TWISTED_MIN`` the factor is *twisted*: the top block
    ``T = [0, k)`` is factorised from the top, the bottom block ``B = [k + 4, n)`` from the
    bottom, and the 4 separator DOFs ``S = [k, k + 4)`` (``k = (n - 4) // 2``) are eliminated
    last through their Schur complement.  The two sweeps of a solve are then independent and
    run interleaved, halving the chain of dependent multiply–adds.  Storage: ``lrow``/``lcol``
    rows of T and B at their own indices (B's in bottom-up order), and 12 extra rows of
    ``lrow``: ``Z_T = L_T^-1 A_TS`` and ``Z_B`` restricted to their 4 non-zero rows, and
    ``S^-1``, the inverse of the 4 x 4 Schur complement.
    """
    A = sp.csr_matrix(A)
    n = A.shape[0]
    if b != 4 or n < TWISTED_MIN:
        return _ldlt_band(A, b)
    k = (n - 4) // 2
    sep = slice(k, k + 4)
    rev = np.arange(n - 1, k + 3, -1)  # B bottom-up
    lr_t, lc_t = _ldlt_band(A[:k, :k], 4)
    lr_b, lc_b = _ldlt_band(A[rev][:, rev], 4)
    lrow, lcol = np.zeros((n + 12, 5)), np.zeros((n, 5))
    lrow[:k], lcol[:k] = lr_t, lc_t
    lrow[rev], lcol[rev] = lr_b, lc_b
    schur = A[sep, sep].toarray()
    for block, (lr, rows) in enumerate(((lr_t, np.arange(k)), (lr_b, rev))):
        m = len(rows)
        ab = np.zeros((5, m))  # unit lower L in LAPACK band storage for solve_banded
        for d in range(5):
            ab[d, : m - d] = lr[d:, d] if d else 1.0
        Z = sla.solve_banded((4, 0), ab, A[rows][:, sep].toarray())[-4:]  # non-zero rows
        schur -= Z.T @ (lr[-4:, 0][:, None] * Z)
        lrow[n + 4 * block: n + 4 * block + 4, :4] = Z
    lrow[n + 8: n + 12, :4] = np.linalg.inv(schur)
    return lrow, lcol


def diagonals(A: sp.spmatrix, w: int) -> np.ndarray:
    """``2w + 1`` diagonals of ``A``: ``D[w + o, i] = A[i, i + o]`` for ``|o| <= w``
    (zero-padded)."""
    A = sp.coo_matrix(A)
    D = np.zeros((2 * w + 1, A.shape[0]))
    np.add.at(D, (A.col - A.row + w, A.row), A.data)
    return D
