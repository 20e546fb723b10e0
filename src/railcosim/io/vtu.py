"""VTU/PVD output of the soil surface (ParaView)."""
from __future__ import annotations

import meshio
import numpy as np


def write_surface_vtu(path: str, model, q: np.ndarray) -> None:
    """Surface z = 0 of a :class:`~railcosim.model.soil.model.SoilModel` (triangles of the mesh
    vertices) with the displacement u = T q [m] as point data."""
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
