"""Finite element matrices of the linear elastic soil (scikit-fem, vectorised over elements).

K u = f with sigma = lambda tr(eps) I + 2 G eps, consistent mass M = int rho u.v dV, and the
HRZ lumped mass (diagonal of M scaled to keep the total mass; equal to row-sum lumping for P1
and positive for P2, where row sums are not; Hinton, Rock & Zienkiewicz 1976).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from skfem import BilinearForm, CellBasis, ElementTetP1, ElementTetP2, ElementVector, MeshTet1, asm
from skfem.helpers import ddot, dot, sym_grad, trace

from .params import SoilParams


def elastic_basis(mesh: MeshTet1, order: int) -> CellBasis:
    """Vector P1 or P2 basis on ``mesh`` (quadrature exact for the mass matrix)."""
    element = {1: ElementTetP1, 2: ElementTetP2}[order]()
    return CellBasis(mesh, ElementVector(element), intorder=2 * order)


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
    return asm(_elasticity, _stiffness_basis(basis), lam=params.lame_lambda,
               mu=params.shear_modulus).tocsr()


def mass_matrix(basis: CellBasis, params: SoilParams) -> sp.csr_matrix:
    """Consistent mass M [kg]."""
    return asm(_mass, basis, rho=params.density).tocsr()


def lumped_mass(M: sp.spmatrix) -> np.ndarray:
    """HRZ lumping: diag(M) * sum(M) / trace(M) [kg] (affine elements share one ratio)."""
    d = M.diagonal()
    return d * (M.sum() / d.sum())
