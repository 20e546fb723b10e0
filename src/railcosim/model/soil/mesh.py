"""Hemispherical tetrahedral soil kernel meshed with gmsh (paper §2.1, Fig. 4).

Coordinates: x along the track, y lateral, z up; the free surface is z = 0 and the hemisphere
of radius R is centred at the origin.  With ``symmetry`` only the quarter sphere y >= 0 is meshed.
Footing footprints are embedded in the surface (conforming edges) so that rigid footings are
represented exactly.  The element size grows linearly with the distance d from the track region,
h(d) = min(h_far, h_near + g d).
"""
from __future__ import annotations

import ctypes
import itertools
import math
import os
from contextlib import contextmanager
from dataclasses import dataclass

import gmsh
import numpy as np
from skfem import MeshTet1

from .params import SoilParams


@dataclass(frozen=True)
class Footprint:
    """Rigid footing area on the surface z = 0: a rectangle [x0, x1] x [y0, y1] [m], or the disk
    of centre ((x0 + x1) / 2, (y0 + y1) / 2) inscribed in it when ``disk``."""

    x0: float
    x1: float
    y0: float
    y1: float
    disk: bool = False

    @property
    def centre(self) -> tuple[float, float]:
        return 0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1)

    @property
    def area(self) -> float:
        a = (self.x1 - self.x0) * (self.y1 - self.y0)
        return math.pi * a / 4.0 if self.disk else a

    def contains(self, x: np.ndarray, tol: float) -> np.ndarray:
        """Points ``x`` (3, n) of the surface z = 0 inside the footprint (boundary included)."""
        on_surface = np.abs(x[2]) <= tol
        if self.disk:
            (cx, cy), r = self.centre, 0.5 * (self.x1 - self.x0)
            inside = np.hypot(x[0] - cx, x[1] - cy) <= r + tol
        else:
            inside = ((x[0] >= self.x0 - tol) & (x[0] <= self.x1 + tol)
                      & (x[1] >= self.y0 - tol) & (x[1] <= self.y1 + tol))
        return on_surface & inside

    def _add_occ(self) -> int:
        occ = gmsh.model.occ
        if self.disk:
            (cx, cy), r = self.centre, 0.5 * (self.x1 - self.x0)
            return occ.addDisk(cx, cy, 0.0, r, r)
        return occ.addRectangle(self.x0, self.y0, 0.0, self.x1 - self.x0, self.y1 - self.y0)


def sleeper_footprints(params: SoilParams, sleeper_x: np.ndarray) -> list[Footprint]:
    """Footings of width ``footing_width`` (x) and length ``footing_length`` (y) centred at
    ``sleeper_x``; the half sleeper y in [0, L/2] when ``params.symmetry``."""
    half_w, half_l = 0.5 * params.footing_width, 0.5 * params.footing_length
    y0 = 0.0 if params.symmetry else -half_l
    return [Footprint(x - half_w, x + half_w, y0, half_l) for x in np.asarray(sleeper_x, float)]


def _size_field(size_far: float, size_near: float, growth: float,
                box: tuple[float, float, float]) -> None:
    """Background size h = min(h_far, h_near + g d), d = distance to [x0, x1] x [-yw, yw] x {0}."""
    x0, x1, yw = box
    d = (f"Sqrt(Max(Max(x - ({x1}), ({x0}) - x), 0)^2 + Max(Abs(y) - ({yw}), 0)^2 + z^2)")
    field = gmsh.model.mesh.field
    fid = field.add("MathEval")
    field.setString(fid, "F", f"Min({size_far}, {size_near} + {growth} * {d})")
    field.setAsBackgroundMesh(fid)
    for option in ("Mesh.MeshSizeExtendFromBoundary", "Mesh.MeshSizeFromPoints",
                   "Mesh.MeshSizeFromCurvature"):
        gmsh.option.setNumber(option, 0)


def _openmp_runtimes() -> list[ctypes.CDLL]:
    """The OpenMP runtimes loaded in this process (GNU libgomp, Intel libiomp5, LLVM libomp;
    libgomp is loaded with gmsh itself)."""
    try:
        with open("/proc/self/maps") as fh:
            paths = {line.split()[-1] for line in fh if ".so" in line}
    except OSError:
        return []
    names = ("libgomp", "libiomp5", "libomp")
    return [ctypes.CDLL(p) for p in sorted(paths)
            if os.path.basename(p).startswith(names) and os.path.isfile(p)]


@contextmanager
def _openmp_threads_kept():
    """Restore the OpenMP thread counts after gmsh: meshing sets the process-wide count to
    gmsh's General.NumThreads (1, for reproducible HXT meshes), which would otherwise leave MKL
    (PARDISO, sparse products) single-threaded for the rest of the run (2.5x slower K x)."""
    before = [(lib, lib.omp_get_max_threads()) for lib in _openmp_runtimes()]
    try:
        yield
    finally:
        for lib, n in before:
            lib.omp_set_num_threads(n)


def _gmsh_hemisphere(radius, size_far, size_near, growth, box, footprints, symmetry, points):
    """gmsh session of :func:`hemisphere_mesh`: node tags, coordinates and tetrahedra."""
    gmsh.initialize(["", "-nt", "1"], readConfigFiles=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        occ = gmsh.model.occ
        volume = occ.addSphere(0.0, 0.0, 0.0, radius, angle1=-math.pi / 2, angle2=0.0,
                               angle3=math.pi if symmetry else 2 * math.pi)
        tools = ([(2, f._add_occ()) for f in footprints]
                 + [(0, occ.addPoint(x, y, 0.0)) for x, y in points])
        if tools:
            occ.fragment([(3, volume)], tools)
        occ.synchronize()
        _size_field(size_far, size_near, growth, box)
        gmsh.option.setNumber("Mesh.Algorithm3D", 10)  # HXT
        gmsh.model.mesh.generate(3)
        tags, xyz, _ = gmsh.model.mesh.getNodes()
        _, _, conn = gmsh.model.mesh.getElements(3)
        return tags, xyz, conn
    finally:
        gmsh.finalize()


def hemisphere_mesh(radius: float, size_far: float, size_near: float, growth: float,
                    box: tuple[float, float, float], footprints: list[Footprint] = (),
                    symmetry: bool = True, points: list[tuple[float, float]] = ()) -> MeshTet1:
    """Linear tetrahedral mesh of the hemisphere z <= 0, |x| <= R (quarter sphere y >= 0 with
    ``symmetry``), refined around the track box ``(x0, x1, half_width)`` on the surface, with
    the surface ``points`` (x, y) as mesh nodes (point loads)."""
    with _openmp_threads_kept():
        tags, xyz, conn = _gmsh_hemisphere(radius, size_far, size_near, growth, box, footprints,
                                           symmetry, points)
    index = np.zeros(int(tags.max()) + 1, dtype=np.int64)
    index[tags.astype(np.int64)] = np.arange(len(tags))
    t = np.ascontiguousarray(index[np.asarray(conn[0], dtype=np.int64)].reshape(-1, 4).T)
    mesh = MeshTet1(xyz.reshape(-1, 3).T.copy(), t)
    return mesh.remove_unused_nodes()


def soil_mesh(params: SoilParams, sleeper_x: np.ndarray) -> tuple[MeshTet1, list[Footprint]]:
    """Mesh of the soil kernel with the sleeper footings of ``params`` at ``sleeper_x`` [m]."""
    footprints = sleeper_footprints(params, sleeper_x)
    x = np.asarray(sleeper_x, float)
    params.check_sleepers(x)
    box = (x.min(), x.max(), 0.5 * params.footing_length)
    mesh = hemisphere_mesh(params.radius, params.far_element_size, params.near_element_size,
                           params.size_growth, box, footprints, params.symmetry)
    return mesh, footprints


# reduced DOFs ~ a V3 + b S2 (V3, S2: integrals of 1/h^3 over the kernel and 1/h^2 over its
# free surface and outer boundary), fitted on ten P1 meshes of 3k-410k DOFs (the benchmark,
# figure and test meshes: within -17 % .. +8 %); P2 about 7.4 times (two meshes: 6.7, 8.2)
VOLUME_DOFS, SURFACE_DOFS = 1.54, 7.35
P2_FACTOR = 7.4


_GAUSS = np.polynomial.legendre.leggauss(64)


def _gauss(f, a: float, b: float) -> float:
    """Integral of the smooth (vectorised) ``f`` over [a, b]: 64-point Gauss–Legendre."""
    x, w = _GAUSS
    return 0.5 * (b - a) * float(w @ f(0.5 * (b - a) * x + 0.5 * (a + b)))


def _bisect(f, a: float, b: float) -> float:
    """Root of the increasing ``f`` on [a, b] (f(a) < 0 < f(b)), to the last bits."""
    for _ in range(200):
        m = 0.5 * (a + b)
        if m in (a, b):
            break
        a, b = (m, b) if f(m) < 0 else (a, m)
    return 0.5 * (a + b)


def estimated_dofs(params: SoilParams, sleeper_x: np.ndarray) -> int:
    """Number of reduced DOFs of :func:`soil_mesh`, estimated without meshing (to about 20 %).

    The element size h(d) depends on the distance d to the track box, a rectangle of area A and
    perimeter P on the surface; within d lie the volume V(d) = A d + (pi/4) P d^2 + (2/3) pi d^3
    (the lower half of the box's Steiner parallel body) and the surface A + P d + pi d^2 (both
    halved by the symmetry plane), cut off where they reach the kernel's volume and surface.
    """
    x = np.asarray(sleeper_x, float)
    length, width = float(np.ptp(x)), params.footing_length
    area, perimeter = length * width, 2.0 * (length + width)
    frac = 0.5 if params.symmetry else 1.0
    h_far, h_near, g, R = (params.far_element_size, params.near_element_size,
                           params.size_growth, params.radius)

    def h(d):
        return np.minimum(h_far, h_near + g * d)

    def integral(density, measure, total, power):
        d_max = _bisect(lambda d: measure(d) - total, 0.0, 2.0 * R)
        knee = (h_far - h_near) / g
        pieces = [0.0, knee, d_max] if 0 < knee < d_max else [0.0, d_max]
        return sum(_gauss(lambda d: density(d) / h(d) ** power, a, b)
                   for a, b in itertools.pairwise(pieces))

    v3 = integral(lambda d: frac * (area + math.pi / 2 * perimeter * d + 2 * math.pi * d * d),
                  lambda d: frac * (area * d + math.pi / 4 * perimeter * d * d
                                    + 2 / 3 * math.pi * d ** 3),
                  frac * 2 / 3 * math.pi * R ** 3, 3)
    s2 = integral(lambda d: frac * (perimeter + 2 * math.pi * d),
                  lambda d: frac * (area + perimeter * d + math.pi * d * d),
                  frac * math.pi * R * R, 2) + frac * 2 * math.pi * R * R / h_far ** 2
    n = VOLUME_DOFS * v3 + SURFACE_DOFS * s2
    return int(round(n * (P2_FACTOR if params.element_order == 2 else 1.0)))
