"""The 3D finite element soil as a co-simulation subsystem (paper §2.1-2.2, §4.2).

Reduced equations (u = T q, see :mod:`.boundary`):

    M_r q'' + (beta K_r + C_b,r) q' + (K_r + K_b,r) q = f(t),

where f is zero except at the footing reference DOFs, f_k = -load_factor * F_k (F_k: ballast
force of sleeper k, downward positive; the soil DOF u_z is upward).  Outputs are -q_k and -q_k'.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import meshio
import numpy as np
import scipy.sparse as sp

from railcosim.cosim.subsystem import StepReport, Subsystem
from railcosim.integrate.explicit import CentralDifference
from railcosim.integrate.hht import HHTAlpha, factorize

from .assembly import elastic_basis, lumped_mass, mass_matrix, stiffness_matrix
from .boundary import boundary_matrices, footing_dofs, reduce_matrix, reduction, symmetry_dofs
from .mesh import Footprint, soil_mesh
from .params import SoilParams


@dataclass
class SoilModel:
    """Assembled, reduced soil: matrices act on q (free DOFs, then one DOF per footing)."""

    params: SoilParams
    basis: object
    footprints: list[Footprint]
    T: sp.csr_matrix
    M: sp.csr_matrix
    K: sp.csr_matrix
    C: sp.csr_matrix
    footing: np.ndarray

    @property
    def n_dofs(self) -> int:
        return self.T.shape[1]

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
        n = pts.shape[1]
        P = self.basis.probes(pts).tocsr()[2 * n:3 * n]
        return (P @ self.T).tocsr()


def build_model(params: SoilParams, footprints: list[Footprint], mesh) -> SoilModel:
    """Assemble and reduce the soil matrices on ``mesh`` with rigid ``footprints``."""
    basis = elastic_basis(mesh, params.element_order)
    K = stiffness_matrix(basis, params)
    M = mass_matrix(basis, params)
    C_b, K_b = boundary_matrices(basis, params)
    fixed = symmetry_dofs(basis) if params.symmetry else np.zeros(0, dtype=np.int64)
    T = reduction(basis.N, fixed, footing_dofs(basis, footprints))
    n_foot = len(footprints)
    footing = np.arange(T.shape[1] - n_foot, T.shape[1])
    return SoilModel(params, basis, footprints, T, reduce_matrix(T, M),
                     reduce_matrix(T, K + K_b), reduce_matrix(T, C_b), footing)


def soil_model(params: SoilParams, sleeper_x: np.ndarray) -> SoilModel:
    """Mesh (gmsh), assemble and reduce the soil under sleepers at ``sleeper_x`` [m]."""
    mesh, footprints = soil_mesh(params, sleeper_x)
    return build_model(params, footprints, mesh)


def default_probes(sleeper_x: np.ndarray, sleeper: int = 19) -> list[tuple[str, float, float]]:
    """Under the 20th sleeper (index 19) and at 5, 10, 20 m lateral distance opposite it."""
    x = float(np.asarray(sleeper_x)[min(sleeper, len(sleeper_x) - 1)])
    return [("sleeper20", x, 0.0)] + [(f"lateral{d}m", x, float(d)) for d in (5, 10, 20)]


def write_surface_vtu(path: str, model: SoilModel, q: np.ndarray) -> None:
    """Surface z = 0 (triangles of the mesh vertices) with the displacement u [m] as point data."""
    mesh = model.basis.mesh
    tol = 1e-6 * model.params.radius
    facets = mesh.boundary_facets()
    tri = mesh.facets[:, facets[np.all(np.abs(mesh.p[2, mesh.facets[:, facets]]) <= tol, axis=0)]]
    nodes, tri = np.unique(tri, return_inverse=True)
    u = model.full(q)[model.basis.nodal_dofs[:, nodes]].T
    meshio.write(path, meshio.Mesh(mesh.p[:, nodes].T, [("triangle", tri.reshape(3, -1).T)],
                                   point_data={"displacement": u}))


def write_pvd(path: str, files: list[tuple[float, str]]) -> None:
    """ParaView collection of VTU files (time [s], file name relative to ``path``)."""
    rows = "\n".join(f'    <DataSet timestep="{t:.9g}" file="{f}"/>' for t, f in files)
    with open(path, "w") as fh:
        fh.write('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n'
                 f"  <Collection>\n{rows}\n  </Collection>\n</VTKFile>\n")


class SoilSubsystem(Subsystem):
    """Soil kernel loaded by the ballast forces of ``len(sleeper_x)`` sleepers.

    Parameters
    ----------
    params : SoilParams
    sleeper_x : array (n,)
        Sleeper positions along the track [m] (the hemisphere is centred at x = 0).
    probes : list of (name, x, y) or None
        Surface points [m] whose downward displacement :meth:`probes` returns;
        None: :func:`default_probes`.
    method : "hht" or "explicit"
        HHT-alpha (alpha = -0.05, consistent mass) or central differences (lumped mass).
    dt : float or None
        Own step [s]; None: the macro step H (hht) or the stable step (explicit).  A step that
        does not divide H is reduced to H / ceil(H / dt).
    alpha : float
        HHT-alpha parameter (the paper's -0.05; 0 gives Newmark's average acceleration).
    snapshot_times, snapshot_dir :
        Write the surface (VTU + ``surface.pvd``) at the first step reaching each time [s].
    """

    def __init__(self, params: SoilParams, sleeper_x, probes=None, method: str = "hht",
                 dt: float | None = None, snapshot_times=(), snapshot_dir: str | None = None,
                 name: str = "soil", model: SoilModel | None = None, alpha: float = -0.05):
        if method not in ("hht", "explicit"):
            raise ValueError(f"method must be 'hht' or 'explicit', got {method!r}")
        self.name, self.method, self.dt, self.alpha = name, method, dt, float(alpha)
        self.sleeper_x = np.asarray(sleeper_x, float)
        n = len(self.sleeper_x)
        self.inputs = {"ballast_force": n}
        self.outputs = {"footing_displacement": n, "footing_velocity": n}
        self.model = soil_model(params, self.sleeper_x) if model is None else model
        self.load_factor = params.load_factor
        probes = default_probes(self.sleeper_x) if probes is None else probes
        self.probe_names = [p[0] for p in probes]
        self._P = self.model.probe_matrix(np.array([p[1:] for p in probes], float))
        self._integrators: dict[float, object] = {}
        self._static_solve = None  # factor of K_r + K_b,r, kept while the start iterates
        self._state = np.zeros(1 + 4 * self.model.n_dofs)  # [t, q, q', q'', f]
        self._values, self._rates = np.zeros(n), np.zeros(n)
        self.snapshot_times = sorted(snapshot_times)
        self.snapshot_dir = snapshot_dir
        self._snapshots: list[tuple[float, str]] = []

    # -- integrators ---------------------------------------------------------------------
    def _integrator(self, dt: float | None):
        key = None if dt is None else round(dt, 15)
        if key not in self._integrators:
            m = self.model
            beta = m.params.rayleigh_beta
            if self.method == "hht":
                integ = HHTAlpha(m.M, m.C, m.K, dt, alpha=self.alpha, rayleigh_beta=beta,
                                 name=self.name, limit=m.params.radius)
            else:
                integ = CentralDifference(m.m_lumped, m.C, m.K, dt, rayleigh_beta=beta,
                                          name=self.name, limit=m.params.radius)
            self._integrators[key] = integ
        return self._integrators[key]

    def _part(self, k: int) -> np.ndarray:
        """View of q (k = 0), q' (1), q'' (2) or f (3) in the state."""
        n = self.model.n_dofs
        return self._state[1 + k * n:1 + (k + 1) * n]

    def _load(self, forces: np.ndarray) -> np.ndarray:
        f = np.zeros(self.model.n_dofs)
        f[self.model.footing] = -self.load_factor * np.asarray(forces, float)
        return f

    # -- Subsystem interface ---------------------------------------------------------------
    def initialize(self, t0: float, inputs: dict[str, np.ndarray]) -> None:
        """Static equilibrium (K + K_b) q = f under the given ballast forces, zero velocity
        (K + K_b factorised once for the iterations of the co-simulation start)."""
        self._values = np.asarray(inputs["ballast_force"], float).copy()
        self._rates = np.zeros_like(self._values)
        f = self._load(self._values)
        if self._static_solve is None:
            self._static_solve = factorize(self.model.K)
        q = self._static_solve(f)
        zero = np.zeros_like(q)
        self._state = np.concatenate([[t0], q, zero, zero, f])

    def set_inputs(self, values, rates=None) -> None:
        self._values = np.asarray(values["ballast_force"], float).copy()
        self._rates = (np.zeros_like(self._values) if not rates
                       else np.asarray(rates["ballast_force"], float).copy())

    def do_step(self, t: float, H: float) -> StepReport:
        self._static_solve = None  # the start is over: free the static factor
        own = self.dt if self.dt is not None else (H if self.method == "hht"
                                                   else self._integrator(None).dt)
        n = max(1, int(np.ceil(H / own - 1e-9)))
        integ = self._integrator(H / n)
        integ.restore(self._state)
        integ.t = t
        integ.set_load(self._load(self._values))
        for k in range(1, n + 1):
            integ.step(self._load(self._values + (k * H / n) * self._rates))
            self._snapshot(integ)
        integ.t = t + H
        self._state = integ.state()
        return StepReport(micro_steps=n)

    def get_outputs(self) -> dict[str, np.ndarray]:
        i = self.model.footing
        return {"footing_displacement": -self._part(0)[i], "footing_velocity": -self._part(1)[i]}

    def probes(self) -> dict[str, np.ndarray]:
        w = -(self._P @ self._part(0))
        return {name: np.array([w[k]]) for k, name in enumerate(self.probe_names)}

    def save_state(self) -> np.ndarray:
        return self._state.copy()

    def restore_state(self, state: np.ndarray) -> None:
        if np.shape(state) != self._state.shape:
            raise ValueError(f"state of shape {np.shape(state)}, expected {self._state.shape}")
        self._state = np.array(state, dtype=float)

    def energy(self) -> float:
        """Kinetic + strain energy 1/2 v^T M v + 1/2 x^T (K + K_b) x [J]."""
        x, v, m = self._part(0), self._part(1), self.model
        return 0.5 * (v @ (m.M @ v) + x @ (m.K @ x))

    # -- output ---------------------------------------------------------------------------
    def _snapshot(self, integ) -> None:
        t = integ.t
        while self.snapshot_dir and self.snapshot_times and t >= self.snapshot_times[0] - 1e-12:
            self.snapshot_times.pop(0)
            os.makedirs(self.snapshot_dir, exist_ok=True)
            name = f"surface_{len(self._snapshots):04d}.vtu"
            write_surface_vtu(os.path.join(self.snapshot_dir, name), self.model, integ.x)
            self._snapshots.append((t, name))
            write_pvd(os.path.join(self.snapshot_dir, "surface.pvd"), self._snapshots)
