"""The assembled, reduced 3D finite element soil (paper §2.1, §4.2).

Reduced equations (u = T q, see :mod:`.boundary`):

    M_r q'' + (beta K_r + C_b,r) q' + (K_r + K_b,r) q = f(t),

where f is zero except at the footing reference DOFs, f_k = -load_factor * F_k (F_k: ballast
force of sleeper k, downward positive; the soil DOF u_z is upward).  Outputs are -q_k and -q_k'.
The static response ``S = (K_r + K_b,r)^-1 E`` (E: the footing columns of the identity) gives
every static state q = S f_footing without a factorisation once it is known.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from skfem import MeshTet1
from skfem.assembly import Dofs
from skfem.mapping import MappingAffine

from .assembly import elastic_basis, elastic_matrices, element, lumped_mass, p1_matrices
from .boundary import (
    basis_dofs,
    boundary_matrices,
    footing_dofs,
    p1_boundary_matrices,
    p1_dofs,
    reduce_matrix,
    reduction,
    symmetry_dofs,
    tolerance,
)
from .mesh import Footprint, soil_mesh
from .params import SoilParams


@dataclass
class SoilModel:
    """Assembled, reduced soil: matrices act on q (free DOFs, then one DOF per footing);
    ``static`` (n_dofs, n_footings): the static response S, None until computed
    (:func:`railcosim.cosim.soil.static_response`); ``ordering``: the fill-reducing permutation
    of that factorisation of K (PARDISO's), which the HHT matrix, of the same pattern, reuses."""

    params: SoilParams
    mesh: MeshTet1
    footprints: list[Footprint]
    T: sp.csr_matrix
    M: sp.csr_matrix
    K: sp.csr_matrix
    C: sp.csr_matrix
    footing: np.ndarray
    static: np.ndarray | None = field(default=None, repr=False)
    ordering: np.ndarray | None = field(default=None, repr=False)

    @property
    def n_dofs(self) -> int:
        return self.T.shape[1]

    @functools.cached_property
    def basis(self):
        """The scikit-fem basis of the mesh (built when first needed: 0.3-1 s at 80k DOFs)."""
        return elastic_basis(self.mesh, self.params.element_order)

    @property
    def m_lumped(self) -> np.ndarray:
        return lumped_mass(self.M)

    def full(self, q: np.ndarray) -> np.ndarray:
        """Full displacement vector u = T q of the scikit-fem basis."""
        return self.T @ q

    def probe_matrix(self, xy: np.ndarray) -> sp.csr_matrix:
        """P (n_points, n_dofs): -P q is the downward displacement at surface points (x, y) [m]
        (y mirrored to |y| with symmetry)."""
        xy = np.atleast_2d(np.asarray(xy, float))
        y = np.abs(xy[:, 1]) if self.params.symmetry else xy[:, 1]
        if np.any(np.hypot(xy[:, 0], y) >= self.params.radius):
            raise ValueError(f"probe points must lie within the radius {self.params.radius} m")
        pts = np.vstack([xy[:, 0], y, np.zeros(len(y))])
        return (_vertical_probes(self.mesh, self.params.element_order, pts) @ self.T).tocsr()


def _containing_cells(mesh: MeshTet1, mapping: MappingAffine, pts: np.ndarray) -> np.ndarray:
    """The tetrahedron containing each point (3, n): of those whose bounding box holds it, the
    nearest by centroid with barycentric coordinates >= -eps (scikit-fem's element finder's
    choice, without its k-d tree of all elements)."""
    X = mesh.p[:, mesh.t]  # (3, 4, n_el)
    lo, hi, centre = X.min(axis=1), X.max(axis=1), X.mean(axis=1)
    eps = np.finfo(float).eps
    cells = np.empty(pts.shape[1], dtype=np.int64)
    for i, x in enumerate(pts.T):
        box = np.flatnonzero(np.all((lo <= x[:, None]) & (x[:, None] <= hi), axis=0))
        box = box[np.argsort(np.linalg.norm(centre[:, box] - x[:, None], axis=0))]
        b = mapping.invF(x[:, None, None], tind=box)[:, :, 0]  # (3, n_box)
        inside = np.flatnonzero(np.all(b >= -eps, axis=0) & (1 - b.sum(axis=0) >= -3 * eps))
        if inside.size == 0:
            raise ValueError(f"point {x.tolist()} lies outside the soil mesh")
        cells[i] = box[inside[0]]
    return cells


def _vertical_probes(mesh: MeshTet1, order: int, pts: np.ndarray) -> sp.csr_matrix:
    """P (n_points, n_full_dofs): P u is u_z at the points ``pts`` (3, n) [m] (what the basis'
    ``probes`` gives, from the mapping and the DOF numbering alone: no whole basis)."""
    elem = element(order)
    mapping = MappingAffine(mesh)
    cells = _containing_cells(mesh, mapping, pts)
    local = mapping.invF(pts[:, :, np.newaxis], tind=cells)
    dofs = Dofs(mesh, elem)
    values = [np.asarray(elem.gbasis(mapping, local, k, tind=cells)[0])[2].ravel()
              for k in range(dofs.element_dofs.shape[0])]
    n = pts.shape[1]
    rows = np.tile(np.arange(n), len(values))
    return sp.csr_matrix((np.concatenate(values), (rows, dofs.element_dofs[:, cells].ravel())),
                         shape=(n, dofs.N))


def build_model(params: SoilParams, footprints: list[Footprint], mesh) -> SoilModel:
    """Assemble and reduce the soil matrices on ``mesh`` with rigid ``footprints`` (P1 in
    closed form, without a scikit-fem basis; P2 by scikit-fem's quadrature)."""
    basis = None
    if params.element_order == 1:
        (K, M), (C_b, K_b) = p1_matrices(mesh, params), p1_boundary_matrices(mesh.p, mesh.t, params)
        doflocs, comp = p1_dofs(mesh.p)
    else:
        basis = elastic_basis(mesh, params.element_order)
        (K, M), (C_b, K_b) = elastic_matrices(basis, params), boundary_matrices(basis, params)
        doflocs, comp = basis_dofs(basis)
    tol = tolerance(mesh.p)
    fixed = symmetry_dofs(doflocs, comp, tol) if params.symmetry else np.zeros(0, dtype=np.int64)
    T = reduction(len(comp), fixed, footing_dofs(doflocs, comp, tol, footprints))
    n_foot = len(footprints)
    footing = np.arange(T.shape[1] - n_foot, T.shape[1])
    model = SoilModel(params, mesh, footprints, T, reduce_matrix(T, M),
                      reduce_matrix(T, K + K_b), reduce_matrix(T, C_b), footing)
    if basis is not None:
        model.basis = basis  # already built
    return model


def soil_model(params: SoilParams, sleeper_x: np.ndarray) -> SoilModel:
    """Mesh (gmsh), assemble and reduce the soil under sleepers at ``sleeper_x`` [m]."""
    mesh, footprints = soil_mesh(params, sleeper_x)
    return build_model(params, footprints, mesh)


def default_probes(sleeper_x: np.ndarray, sleeper: int = 19) -> list[tuple[str, float, float]]:
    """Under the 20th sleeper (index 19) and at 5, 10, 20 m lateral distance opposite it."""
    x = float(np.asarray(sleeper_x)[min(sleeper, len(sleeper_x) - 1)])
    return [("sleeper20", x, 0.0)] + [(f"lateral{d}m", x, float(d)) for d in (5, 10, 20)]
