"""Boundary conditions of the soil kernel: absorbing dashpots, symmetry plane, rigid footings.

* Lysmer & Kuhlemeyer (1969) viscous boundary on the hemispherical surface: traction
  t = -rho c_p v_n n - rho c_s (v - v_n n), assembled as a facet damping matrix C_b.
* Weak boundary springs t = -(a_N G/R) u_n n - (a_T G/R)(u - u_n n) (the viscous-spring
  boundary of Deeks & Randolph 1994, a_N = 2, a_T = 1 by default): they make statics well posed
  (no rigid-body modes) and model the static stiffness of the soil beyond R, K_b.
* Symmetry plane y = 0: u_y = 0 (DOFs removed).
* Rigid smooth footings: the vertical DOFs of all nodes of a footprint equal the vertical DOF of
  its reference point; horizontal DOFs stay free and rocking is not modelled (the track model
  loads each footing at its centre only).  Written u = T q with a sparse 0/1 matrix T, so the
  reduced matrices T^T A T stay symmetric.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from skfem import BilinearForm, CellBasis, FacetBasis, asm
from skfem.helpers import dot

from .mesh import Footprint
from .params import SoilParams


def _tolerance(basis: CellBasis) -> float:
    return 1e-6 * float(np.ptp(basis.mesh.p, axis=1).max())


def absorbing_facets(basis: CellBasis) -> np.ndarray:
    """Boundary facets on the hemispherical surface (not on z = 0 nor on y = 0)."""
    mesh, tol = basis.mesh, _tolerance(basis)
    facets = mesh.boundary_facets()
    x = mesh.p[:, mesh.facets[:, facets]]  # (3, 3 vertices, n)
    flat = np.all(np.abs(x[2]) <= tol, axis=0) | np.all(np.abs(x[1]) <= tol, axis=0)
    return facets[~flat]


@BilinearForm
def _normal_tangential(u, v, w):
    un, vn = dot(u, w.n), dot(v, w.n)
    return w.normal * un * vn + w.tangential * (dot(u, v) - un * vn)


def boundary_matrices(basis: CellBasis, params: SoilParams) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """Dashpot matrix C_b [N s/m] and spring matrix K_b [N/m] on the hemispherical surface."""
    fbasis = FacetBasis(basis.mesh, basis.elem, facets=absorbing_facets(basis),
                        intorder=2 * basis.elem.maxdeg)
    rho, g, r = params.density, params.shear_modulus, params.radius
    C = asm(_normal_tangential, fbasis, normal=rho * params.pressure_wave_speed,
            tangential=rho * params.shear_wave_speed)
    K = asm(_normal_tangential, fbasis, normal=params.boundary_spring_normal * g / r,
            tangential=params.boundary_spring_tangential * g / r)
    return C.tocsr(), K.tocsr()


def dof_components(basis: CellBasis) -> np.ndarray:
    """Component 0, 1, 2 (x, y, z) of every DOF."""
    comp = np.empty(basis.N, dtype=np.int8)
    for c, idx in enumerate(basis.split_indices()):
        comp[idx] = c
    return comp


def symmetry_dofs(basis: CellBasis) -> np.ndarray:
    """u_y DOFs on the plane y = 0."""
    comp = dof_components(basis)
    return np.flatnonzero((comp == 1) & (np.abs(basis.doflocs[1]) <= _tolerance(basis)))


def footing_dofs(basis: CellBasis, footprints: list[Footprint]) -> list[np.ndarray]:
    """u_z DOFs of the nodes of every footprint."""
    comp, tol = dof_components(basis), _tolerance(basis)
    vertical = comp == 2
    dofs = [np.flatnonzero(vertical & f.contains(basis.doflocs, tol)) for f in footprints]
    empty = [k for k, d in enumerate(dofs) if d.size == 0]
    if empty:
        raise ValueError(f"footprints {empty} contain no mesh node")
    return dofs


def reduction(n: int, fixed: np.ndarray, groups: list[np.ndarray]) -> sp.csr_matrix:
    """T (n, m) with u = T q: ``fixed`` DOFs zero, each group of DOFs equal to one reduced DOF.

    The reduced DOFs are the remaining free DOFs in order, then one DOF per group (the footing
    reference points, indices m - len(groups) ... m - 1).
    """
    col = np.zeros(n, dtype=np.int64)
    col[fixed] = -1
    for g in groups:
        col[g] = -2
    free = np.flatnonzero(col == 0)
    col[free] = np.arange(free.size)
    for k, g in enumerate(groups):
        col[g] = free.size + k
    rows = np.flatnonzero(col >= 0)
    return sp.csr_matrix((np.ones(rows.size), (rows, col[rows])),
                         shape=(n, free.size + len(groups)))


def reduce_matrix(T: sp.csr_matrix, A: sp.spmatrix) -> sp.csr_matrix:
    """T^T A T (symmetric when A is)."""
    R = (T.T @ A @ T).tocsr()
    R.sort_indices()
    return R
