"""Finite element matrices of the linear elastic soil, vectorised over elements.

K u = f with sigma = lambda tr(eps) I + 2 G eps, consistent mass M = int rho u.v dV, and the
HRZ lumped mass (diagonal of M scaled to keep the total mass; equal to row-sum lumping for P1
and positive for P2, where row sums are not; Hinton, Rock & Zienkiewicz 1976).

P1 (linear tetrahedra) is assembled in closed form — constant gradients ``g_a`` of the
barycentric coordinates, volume ``V``:

    K_(a i)(b j) = V (lambda g_a,i g_b,j + G (g_a,j g_b,i + delta_ij g_a . g_b)),
    M_(a i)(b j) = rho V (1 + delta_ab) delta_ij / 20,

about ten times faster than scikit-fem's generic quadrature, which P2 uses.
"""
from __future__ import annotations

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


_CHUNK = 40_000  # elements per block of the closed-form P1 assembly (bounds the memory)


def _p1_assemble(basis: CellBasis, *element_matrices) -> list[sp.csr_matrix]:
    """Sums of ``element_matrices(g, V)`` (each (n, 12, 12), local DOF 3 a + i) over the
    tetrahedra, ``g`` (n, 4, 3) the gradients of the barycentric coordinates, ``V`` (n,).

    Assembled by 3x3 vertex blocks (scikit-fem numbers the P1 vector DOFs 3 node + i) on the
    vertex pattern, found once for all the matrices: 16 block entries per element to sort
    instead of 144 per matrix."""
    mesh = basis.mesh
    n_nodes, t = mesh.p.shape[1], mesh.t
    a, b = np.divmod(np.arange(16), 4)
    rows, cols = t[a].T.ravel(), t[b].T.ravel()  # element-major: (n_el, 16) pairs
    pattern = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(n_nodes, n_nodes))
    pattern.sort_indices()
    keys = np.repeat(np.arange(n_nodes, dtype=np.int64), np.diff(pattern.indptr)) * n_nodes
    pos = np.searchsorted(keys + pattern.indices, rows.astype(np.int64) * n_nodes + cols)
    blocks = [np.zeros((pattern.nnz, 9)) for _ in element_matrices]
    for start in range(0, t.shape[1], _CHUNK):
        X = mesh.p[:, t[:, start:start + _CHUNK]].transpose(2, 1, 0)  # (n, 4 nodes, 3)
        J = (X[:, 1:] - X[:, :1]).transpose(0, 2, 1)  # columns x_k - x_0
        inv = np.linalg.inv(J)  # rows: gradients of the barycentric coordinates 1..3
        g = np.concatenate([-inv.sum(axis=1, keepdims=True), inv], axis=1)
        V = np.abs(np.linalg.det(J)) / 6.0
        p = pos[16 * start:16 * (start + len(V))]
        for out, matrices in zip(blocks, element_matrices, strict=True):
            Ae = matrices(g, V).reshape(-1, 4, 3, 4, 3).transpose(0, 1, 3, 2, 4).reshape(-1, 9)
            for k in range(9):
                out[:, k] += np.bincount(p, weights=Ae[:, k], minlength=pattern.nnz)
    n = 3 * n_nodes
    return [sp.bsr_matrix((B.reshape(-1, 3, 3), pattern.indices, pattern.indptr),
                          shape=(n, n)).tocsr() for B in blocks]


def _p1_stiffness(g: np.ndarray, V: np.ndarray, lam: float, mu: float) -> np.ndarray:
    gV = g * V[:, None, None]
    Ke = (lam * gV)[:, :, :, None, None] * g[:, None, None, :, :]  # (e, a, i, b, j)
    Ke += (mu * gV)[:, :, None, None, :] * g.transpose(0, 2, 1)[:, None, :, :, None]
    dots = np.einsum("eak,ebk->eab", gV, g)  # V g_a . g_b
    for i in range(3):
        Ke[:, :, i, :, i] += mu * dots
    return Ke.reshape(-1, 12, 12)


def _p1_mass(V: np.ndarray, rho: float) -> np.ndarray:
    local = np.kron(np.ones((4, 4)) + np.eye(4), np.eye(3)) / 20.0
    return rho * V[:, None, None] * local


def _p1_stiffness_of(params: SoilParams):
    lam, mu = params.lame_lambda, params.shear_modulus
    return lambda g, V: _p1_stiffness(g, V, lam, mu)


def _p1_mass_of(params: SoilParams):
    return lambda g, V: _p1_mass(V, params.density)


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
        return _p1_assemble(basis, _p1_stiffness_of(params))[0]
    return asm(_elasticity, _stiffness_basis(basis), lam=params.lame_lambda,
               mu=params.shear_modulus).tocsr()


def mass_matrix(basis: CellBasis, params: SoilParams) -> sp.csr_matrix:
    """Consistent mass M [kg]."""
    if _is_p1(basis):
        return _p1_assemble(basis, _p1_mass_of(params))[0]
    return asm(_mass, basis, rho=params.density).tocsr()


def elastic_matrices(basis: CellBasis, params: SoilParams) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """K [N/m] and M [kg] (:func:`stiffness_matrix`, :func:`mass_matrix`); P1 in one pass."""
    if _is_p1(basis):
        K, M = _p1_assemble(basis, _p1_stiffness_of(params), _p1_mass_of(params))
        return K, M
    return stiffness_matrix(basis, params), mass_matrix(basis, params)


def lumped_mass(M: sp.spmatrix) -> np.ndarray:
    """HRZ lumping: diag(M) * sum(M) / trace(M) [kg] (affine elements share one ratio)."""
    d = M.diagonal()
    return d * (M.sum() / d.sum())
