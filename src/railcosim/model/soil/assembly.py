"""Finite element matrices of the linear elastic soil (P1: a compiled loop over elements).

K u = f with sigma = lambda tr(eps) I + 2 G eps, consistent mass M = int rho u.v dV, and the
HRZ lumped mass (diagonal of M scaled to keep the total mass; equal to row-sum lumping for P1
and positive for P2, where row sums are not; Hinton, Rock & Zienkiewicz 1976).

P1 (linear tetrahedra) is assembled in closed form — constant gradients ``g_a`` of the
barycentric coordinates, volume ``V``:

    K_(a i)(b j) = V (lambda g_a,i g_b,j + G (g_a,j g_b,i + delta_ij g_a . g_b)),
    M_(a i)(b j) = rho V (1 + delta_ab) delta_ij / 20,

accumulated on the vertex-pair pattern by a compiled loop over the elements (numba), about
100 times faster than scikit-fem's generic quadrature, which P2 uses.
"""
from __future__ import annotations

import numba
import numpy as np
import scipy.sparse as sp
from skfem import BilinearForm, CellBasis, ElementTetP1, ElementTetP2, ElementVector, MeshTet1, asm
from skfem.helpers import ddot, dot, sym_grad, trace

from .params import SoilParams


def element(order: int) -> ElementVector:
    """The vector P1 or P2 tetrahedral element."""
    return ElementVector({1: ElementTetP1, 2: ElementTetP2}[order]())


def elastic_basis(mesh: MeshTet1, order: int) -> CellBasis:
    """Vector P1 or P2 basis on ``mesh`` (P2: quadrature exact for the mass matrix; P1's
    matrices are assembled in closed form, so its basis carries one quadrature point)."""
    return CellBasis(mesh, element(order), intorder=2 * order if order == 2 else 1)


def _is_p1(basis: CellBasis) -> bool:
    return basis.elem.maxdeg == 1


def vertex_pattern(t: np.ndarray, n_nodes: int) -> tuple[sp.csr_matrix, np.ndarray]:
    """The sorted vertex-pair pattern of the tetrahedra ``t`` (4, n_el) and the entry of each
    element's local vertex pair (a, b) in it (index 16 e + 4 a + b): 16 pairs per element to
    sort, found once for all the matrices, instead of 144 per matrix."""
    a, b = np.divmod(np.arange(16), 4)
    keys = t[a].T.ravel().astype(np.int64) * n_nodes + t[b].T.ravel()  # element-major pairs
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    first = np.r_[True, sorted_keys[1:] != sorted_keys[:-1]]
    pos = np.empty(keys.size, dtype=np.int64)
    pos[order] = np.cumsum(first) - 1
    pairs = sorted_keys[first]
    indptr = np.searchsorted(pairs, np.arange(n_nodes + 1, dtype=np.int64) * n_nodes)
    pattern = sp.csr_matrix((np.ones(pairs.size), pairs % n_nodes, indptr),
                            shape=(n_nodes, n_nodes))
    return pattern, pos


@numba.njit(cache=True, nogil=True)
def _p1_blocks(p, t, pos, lam, mu, rho, K, m):  # pragma: no cover - compiled
    """Add each tetrahedron's 3x3 stiffness blocks K_(a i)(b j) to ``K[pos, 3 i + j]`` and its
    mass coefficient rho V (1 + delta_ab) / 20 to ``m[pos]`` (module docstring)."""
    g = np.empty((4, 3))
    J = np.empty((3, 3))
    for e in range(t.shape[1]):
        for k in range(3):
            for r in range(3):
                J[r, k] = p[r, t[k + 1, e]] - p[r, t[0, e]]
        c00 = J[1, 1] * J[2, 2] - J[1, 2] * J[2, 1]
        c01 = J[1, 2] * J[2, 0] - J[1, 0] * J[2, 2]
        c02 = J[1, 0] * J[2, 1] - J[1, 1] * J[2, 0]
        det = J[0, 0] * c00 + J[0, 1] * c01 + J[0, 2] * c02
        # rows of J^-1: the gradients of the barycentric coordinates 1..3
        g[1, 0], g[2, 0], g[3, 0] = c00 / det, c01 / det, c02 / det
        g[1, 1] = (J[0, 2] * J[2, 1] - J[0, 1] * J[2, 2]) / det
        g[2, 1] = (J[0, 0] * J[2, 2] - J[0, 2] * J[2, 0]) / det
        g[3, 1] = (J[0, 1] * J[2, 0] - J[0, 0] * J[2, 1]) / det
        g[1, 2] = (J[0, 1] * J[1, 2] - J[0, 2] * J[1, 1]) / det
        g[2, 2] = (J[0, 2] * J[1, 0] - J[0, 0] * J[1, 2]) / det
        g[3, 2] = (J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]) / det
        for i in range(3):
            g[0, i] = -(g[1, i] + g[2, i] + g[3, i])
        V = abs(det) / 6.0
        for a in range(4):
            for b in range(4):
                q = pos[16 * e + 4 * a + b]
                dot = g[a, 0] * g[b, 0] + g[a, 1] * g[b, 1] + g[a, 2] * g[b, 2]
                for i in range(3):
                    for j in range(3):
                        v = lam * g[a, i] * g[b, j] + mu * g[a, j] * g[b, i]
                        if i == j:
                            v += mu * dot
                        K[q, 3 * i + j] += V * v
                m[q] += rho * V * (2.0 if a == b else 1.0) / 20.0


def block_matrix(pattern: sp.csr_matrix, blocks: np.ndarray) -> sp.csr_matrix:
    """The (3 n, 3 n) matrix of 3x3 ``blocks`` (nnz, 9) on the vertex ``pattern`` (DOF 3 node
    + i, scikit-fem's numbering of the P1 vector DOFs)."""
    n = 3 * pattern.shape[0]
    return sp.bsr_matrix((blocks.reshape(-1, 3, 3), pattern.indices, pattern.indptr),
                         shape=(n, n)).tocsr()


def p1_matrices(mesh: MeshTet1, params: SoilParams) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """Closed-form P1 stiffness K [N/m] and consistent mass M [kg] (module docstring)."""
    t = np.ascontiguousarray(mesh.t, dtype=np.int64)
    pattern, pos = vertex_pattern(t, mesh.p.shape[1])
    K, m = np.zeros((pattern.nnz, 9)), np.zeros(pattern.nnz)
    _p1_blocks(np.ascontiguousarray(mesh.p, dtype=float), t, pos, params.lame_lambda,
               params.shear_modulus, params.density, K, m)
    return block_matrix(pattern, K), block_matrix(pattern, m[:, None] * np.eye(3).ravel())


def _stiffness_basis(basis: CellBasis) -> CellBasis:
    """Same element, quadrature exact for products of gradients (one point for P1)."""
    return CellBasis(basis.mesh, basis.elem, intorder=2 * (basis.elem.maxdeg - 1))


@BilinearForm
def _elasticity(u, v, w):
    eps_u, eps_v = sym_grad(u), sym_grad(v)
    return w.lam * trace(eps_u) * trace(eps_v) + 2.0 * w.mu * ddot(eps_u, eps_v)


@BilinearForm
def _mass(u, v, w):
    return w.rho * dot(u, v)


def stiffness_matrix(basis: CellBasis, params: SoilParams) -> sp.csr_matrix:
    """K [N/m] of the isotropic elastic solid."""
    if _is_p1(basis):
        return p1_matrices(basis.mesh, params)[0]
    return asm(_elasticity, _stiffness_basis(basis), lam=params.lame_lambda,
               mu=params.shear_modulus).tocsr()


def mass_matrix(basis: CellBasis, params: SoilParams) -> sp.csr_matrix:
    """Consistent mass M [kg]."""
    if _is_p1(basis):
        return p1_matrices(basis.mesh, params)[1]
    return asm(_mass, basis, rho=params.density).tocsr()


def elastic_matrices(basis: CellBasis, params: SoilParams) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """K [N/m] and M [kg] (:func:`stiffness_matrix`, :func:`mass_matrix`); P1 in one pass."""
    if _is_p1(basis):
        return p1_matrices(basis.mesh, params)
    return stiffness_matrix(basis, params), mass_matrix(basis, params)


def lumped_mass(M: sp.spmatrix) -> np.ndarray:
    """HRZ lumping: diag(M) * sum(M) / trace(M) [kg] (affine elements share one ratio)."""
    d = M.diagonal()
    return d * (M.sum() / d.sum())
