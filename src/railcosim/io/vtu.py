"""VTU/PVD output of the soil surface (ParaView)."""
from __future__ import annotations

import os
import re

import numpy as np


class SurfaceSeries:
    """The soil surface written to ``folder`` as ``surface_NNNN.vtu`` files and the ParaView
    collection ``surface.pvd`` (rewritten after each file): a soil subsystem's snapshots.  The
    entries of an existing ``surface.pvd`` (a resumed run) are kept and numbered on from."""

    def __init__(self, folder: str):
        self.folder = folder
        pvd = os.path.join(folder, "surface.pvd")
        text = open(pvd).read() if os.path.isfile(pvd) else ""
        self.files = [(float(t), f) for t, f in
                      re.findall(r'timestep="([^"]+)" file="([^"]+)"', text)]

    def write(self, t: float, model, q: np.ndarray) -> None:
        os.makedirs(self.folder, exist_ok=True)
        name = f"surface_{len(self.files):04d}.vtu"
        write_surface_vtu(os.path.join(self.folder, name), model, q)
        self.files.append((t, name))
        write_pvd(os.path.join(self.folder, "surface.pvd"), self.files)


def write_surface_vtu(path: str, model, q: np.ndarray) -> None:
    """Surface z = 0 of a :class:`~railcosim.model.soil.model.SoilModel` (triangles of the mesh
    vertices) with the displacement u = T q [m] as point data."""
    import meshio  # only here: 0.2 s to import, for runs with snapshots

    mesh = model.mesh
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
