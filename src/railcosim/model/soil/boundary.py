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


def tolerance(p: np.ndarray) -> float:
    """Length [m] under which coordinates of the mesh vertices ``p`` (3, n) count as equal."""
    return 1e-6 * float(np.ptp(p, axis=1).max())


def _curved(p: np.ndarray, facets: np.ndarray) -> np.ndarray:
    """Which ``facets`` (3 vertices, n) are not on z = 0 nor on y = 0."""
    x, tol = p[:, facets], tolerance(p)  # (3, 3 vertices, n)
    return ~(np.all(np.abs(x[2]) <= tol, axis=0) | np.all(np.abs(x[1]) <= tol, axis=0))


def absorbing_facets(basis: CellBasis) -> np.ndarray:
    """Boundary facets on the hemispherical surface (not on z = 0 nor on y = 0)."""
    mesh = basis.mesh
    facets = mesh.boundary_facets()
    return facets[_curved(mesh.p, mesh.facets[:, facets])]


def absorbing_triangles(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Vertices (3, n) of the boundary triangles of the tetrahedra ``t`` on the hemispherical
    surface: the faces of one tetrahedron only, not on z = 0 nor on y = 0."""
    faces = np.sort(np.hstack([t[[0, 1, 2]], t[[0, 1, 3]], t[[0, 2, 3]], t[[1, 2, 3]]]),
                    axis=0).astype(np.int64)
    n = p.shape[1]
    if n ** 3 < 2 ** 63:  # one integer key per face
        order = np.argsort((faces[0] * n + faces[1]) * n + faces[2])
    else:
        order = np.lexsort(faces[::-1])
    faces = faces[:, order]
    same = np.all(faces[:, 1:] == faces[:, :-1], axis=0)
    faces = faces[:, ~(np.r_[same, False] | np.r_[False, same])]
    return faces[:, _curved(p, faces)]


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


def p1_boundary_matrices(p: np.ndarray, t: np.ndarray,
                         params: SoilParams) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """:func:`boundary_matrices` of linear tetrahedra in closed form: on a triangle of area A
    and normal n, int N_a N_b dA = A (1 + delta_ab) / 12 times the 3x3 block
    c_N n n^T + c_T (I - n n^T) (DOF 3 node + i)."""
    tri = absorbing_triangles(p, t)
    x = p[:, tri]  # (3 coordinates, 3 vertices, n)
    cross = np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0], axis=0)
    norm = np.linalg.norm(cross, axis=0)
    n = cross / norm
    nn = n[:, None, :] * n[None, :, :]  # (3, 3, n_tri)
    a, b = np.divmod(np.arange(9), 3)
    weight = (norm / 24.0) * (1.0 + (a == b)[:, None])  # A (1 + delta_ab) / 12, (9 pairs, n)
    i, j = np.divmod(np.arange(9), 3)
    rows = (3 * tri[a][:, None, :] + i[None, :, None]).ravel()  # (pairs, components, n)
    cols = (3 * tri[b][:, None, :] + j[None, :, None]).ravel()
    size = 3 * p.shape[1]
    rho, g, r = params.density, params.shear_modulus, params.radius

    def matrix(normal: float, tangential: float) -> sp.csr_matrix:
        block = (normal - tangential) * nn.reshape(9, -1) + tangential * (i == j)[:, None]
        values = (weight[:, None, :] * block[None, :, :]).ravel()
        return sp.csr_matrix((values, (rows, cols)), shape=(size, size))

    C = matrix(rho * params.pressure_wave_speed, rho * params.shear_wave_speed)
    K = matrix(params.boundary_spring_normal * g / r, params.boundary_spring_tangential * g / r)
    return C, K


def basis_dofs(basis: CellBasis) -> tuple[np.ndarray, np.ndarray]:
    """Position (3, N) [m] and component 0, 1, 2 (x, y, z) of every DOF of ``basis``."""
    comp = np.empty(basis.N, dtype=np.int8)
    for c, idx in enumerate(basis.split_indices()):
        comp[idx] = c
    return basis.doflocs, comp


def p1_dofs(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position and component of the P1 vector DOFs 3 node + i of the vertices ``p`` (3, n)."""
    return np.repeat(p, 3, axis=1), np.tile(np.arange(3, dtype=np.int8), p.shape[1])


def symmetry_dofs(doflocs: np.ndarray, comp: np.ndarray, tol: float) -> np.ndarray:
    """u_y DOFs on the plane y = 0 (DOFs at ``doflocs`` (3, N) of components ``comp``)."""
    return np.flatnonzero((comp == 1) & (np.abs(doflocs[1]) <= tol))


def footing_dofs(doflocs: np.ndarray, comp: np.ndarray, tol: float,
                 footprints: list[Footprint]) -> list[np.ndarray]:
    """u_z DOFs of the nodes of every footprint."""
    vertical = comp == 2
    dofs = [np.flatnonzero(vertical & f.contains(doflocs, tol)) for f in footprints]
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
    """T^T A T (symmetric when A is), sorted, without explicit zeros: with T's 0/1 entries, one
    per row at most, each entry A_IJ adds to (r(I), r(J)) when neither DOF is fixed (r: the
    column of T's row), which is a relabelling and a sum instead of two sparse products."""
    T = sp.csr_matrix(T)
    col = np.full(T.shape[0], -1, dtype=np.int64)
    col[np.repeat(np.arange(T.shape[0]), np.diff(T.indptr))] = T.indices
    A = sp.coo_matrix(A)
    r, c = col[A.row], col[A.col]
    keep = (r >= 0) & (c >= 0)
    m = T.shape[1]
    R = sp.csr_matrix((A.data[keep], (r[keep], c[keep])), shape=(m, m))  # sums duplicates
    R.eliminate_zeros()
    R.sort_indices()
    return R
