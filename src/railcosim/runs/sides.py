"""The two sides of a case's split as subsystems: what a master couples and a server serves.

A side is built from the whole case alone (``build_side(case, "upper")``), so a server started
with the same case builds exactly the subsystem the master would have built in-process.

* Rigid foundation: the split (``cosim.split``, ``cosim.coupling``) cuts one element group; each
  side starts from its part of the monolithic static equilibrium (consistent coupling inputs
  follow from the master's static fixed point in one or two passes).
* Soil: the upper side is the whole vehicle/track holding the ballast (role X), the lower the FE
  soil receiving the ballast forces; the start is the static fixed point from the
  rigid-foundation ballast forces (:func:`start_guess`).
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from ..cosim.rename import Renamed
from ..cosim.soil import SoilSubsystem
from ..cosim.split import make_split
from ..cosim.structural import StructuralSubsystem
from ..cosim.subsystem import Subsystem
from ..io.soil_cache import cached_soil_model
from ..model.build import build_system
from ..model.soil import soil_model
from .monolithic import monolithic_static

SIDES = ("upper", "lower")
SOIL_NAMES = {"ballast_force": "ballast.force", "footing_displacement": "ballast.b.x",
              "footing_velocity": "ballast.b.v"}


@functools.lru_cache(maxsize=1)
def _soil_model(params, sleeper_x: tuple[float, ...]):
    """The meshed and assembled soil: the last one of this process when the soil is the same
    (the runs of a ``reproduce`` soil figure share three meshes), else from the on-disk cache
    (:mod:`railcosim.io.soil_cache`), else built (and cached)."""
    return cached_soil_model(params, np.array(sleeper_x), soil_model)[0]


def soil_subsystem(case, out: str | Path | None = None) -> Renamed:
    """The soil side of ``case`` (probes :meth:`Case.soil_probes`; VTU snapshots next to
    ``out``)."""
    f = case.foundation
    x = case.track.centred_sleeper_x
    snap_dir = (str(Path(out).with_suffix("")) + "_soil"
                if f.snapshot_times and out is not None else None)
    params = f.soil_params()
    soil = SoilSubsystem(params, x, case.soil_probes(), method=f.method, dt=f.dt,
                         snapshot_times=f.snapshot_times, snapshot_dir=snap_dir,
                         model=_soil_model(params, tuple(x)), alpha=f.hht_alpha)
    return Renamed(soil, SOIL_NAMES)


def track_subsystem(case, system=None) -> StructuralSubsystem:
    """The vehicle/track side over the soil: every part, the ballast held (role X)."""
    system = system or build_system(case, foundation="soil")
    return StructuralSubsystem("upper", system, ("vehicle", "rail", "sleepers"), "ballast", "X",
                               "T", **case.integrator_options(case.cosim.upper))


def structural_side(case, side: str, system=None) -> StructuralSubsystem:
    """One side of a rigid-foundation split, starting from its part of the monolithic statics."""
    c = case.cosim
    system = system or build_system(case)
    split = make_split(c.split, c.coupling)
    upper = side == "upper"
    sub = StructuralSubsystem(side, system, split.upper_parts if upper else split.lower_parts,
                              split.group, split.upper_role if upper else split.lower_role,
                              split.lower_role if upper else split.upper_role,
                              **case.integrator_options(c.upper if upper else c.lower))
    s, x, _ = monolithic_static(system)
    index = {lab: i for i, lab in enumerate(s.labels)}
    sub.start = x[[index[lab] for lab in sub.labels()]]
    return sub


def build_side(case, side: str, out: str | Path | None = None) -> Subsystem:
    """The subsystem of ``side`` ("upper" | "lower") of ``case``'s split."""
    if side not in SIDES:
        raise ValueError(f"side: unknown {side!r}; one of {SIDES}")
    if case.foundation.type == "soil":
        return track_subsystem(case) if side == "upper" else soil_subsystem(case, out)
    return structural_side(case, side)


def build_sides(case, out: str | Path | None = None) -> list[Subsystem]:
    """``[upper, lower]`` of ``case`` (:func:`build_side`)."""
    return [build_side(case, side, out) for side in SIDES]


def start_guess(case) -> list[dict[str, np.ndarray]] | None:
    """Start inputs ``[upper's, lower's]`` of the master's static fixed point (None: zeros).

    Over the soil: the footings at rest and the ballast forces of the rigid-foundation statics.
    """
    if case.foundation.type != "soil":
        return None
    s, x, _ = monolithic_static(build_system(case))
    n = case.track.n_sleepers
    forces = case.track.ballast_stiffness * x[s.dofs("sleepers")]
    return [{"ballast.b.x": np.zeros(n), "ballast.b.v": np.zeros(n)}, {"ballast.force": forces}]


def integration_order(case, upper, lower) -> list:
    """The two subsystems in the master's order: Gauss–Seidel may integrate the lower first."""
    c = case.cosim
    return [lower, upper] if c.scheme == "gauss_seidel" and c.first == "lower" else [upper, lower]
