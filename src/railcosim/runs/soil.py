"""Vehicle/track co-simulated with the 3D soil (sleeper/soil split), and the two-step model.

The upper subsystem is the whole vehicle/track (the ballast elements are held there, role X:
they receive the footing displacement and velocity); the soil receives the ballast forces
(role T) at the footings' reference points and returns their motion (paper §2.2, §4.2).
The two-step model (:class:`~railcosim.cosim.master.OneWay`) runs the same upper subsystem on
footings held at rest — the rigid foundation — and forces the soil with its ballast forces.
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from ..model.build import build_system
from ..cosim.master import Master, OneWay
from ..cosim.rename import Renamed
from ..cosim.soil import SoilSubsystem
from ..cosim.structural import StructuralSubsystem
from ..model.soil import soil_model
from .cosim import config_label, drive, integration_order
from .monolithic import Progress, monolithic_static

SOIL_NAMES = {"ballast_force": "ballast.force", "footing_displacement": "ballast.b.x",
              "footing_velocity": "ballast.b.v"}


@functools.lru_cache(maxsize=1)
def _soil_model(params, sleeper_x: tuple[float, ...]):
    """The meshed and assembled soil of the last run, reused by a next run on the same soil in
    this process (the runs of a ``reproduce`` soil figure share three meshes; 8-10 s each)."""
    return soil_model(params, np.array(sleeper_x))


def soil_subsystem(case, out: str | Path) -> tuple[Renamed, list[str]]:
    """The soil subsystem of ``case`` (names of its probes, :meth:`Case.soil_probes`);
    snapshots next to ``out``."""
    f = case.foundation
    x = case.track.centred_sleeper_x
    probes = case.soil_probes()
    snap_dir = snapshot_dir(case, out)
    params = f.soil_params()
    soil = SoilSubsystem(params, x, probes, method=f.method, dt=f.dt,
                         snapshot_times=f.snapshot_times, snapshot_dir=snap_dir,
                         model=_soil_model(params, tuple(x)), alpha=f.hht_alpha)
    return Renamed(soil, SOIL_NAMES), [p[0] for p in probes]


def snapshot_dir(case, out: str | Path) -> str | None:
    """The folder of the soil surface VTU snapshots of a run writing ``out`` (None: none)."""
    return str(Path(out).with_suffix("")) + "_soil" if case.foundation.snapshot_times else None


def track_subsystem(case, system) -> StructuralSubsystem:
    return StructuralSubsystem("upper", system, ("vehicle", "rail", "sleepers"), "ballast", "X",
                               "T", **case.integrator_options(case.cosim.upper))


def _start(case) -> list[dict[str, np.ndarray]]:
    """Inputs of the rigid-foundation static state: footings at rest, its ballast forces."""
    s, x, _ = monolithic_static(build_system(case))
    n = case.track.n_sleepers
    forces = case.track.ballast_stiffness * x[s.dofs("sleepers")]
    return [{"ballast.b.x": np.zeros(n), "ballast.b.v": np.zeros(n)}, {"ballast.force": forces}]


def run_soil_cosim(case, out: str | Path, progress: Progress | None = None,
                   overwrite: bool = False) -> Path:
    """Co-simulate vehicle/track and soil (Jacobi or Gauss–Seidel, X–T)."""
    c = case.cosim
    system = build_system(case, foundation="soil")
    upper = track_subsystem(case, system)
    lower, probes = soil_subsystem(case, out)
    order = integration_order(case, upper, lower)
    guess = _start(case)  # [upper's inputs, lower's inputs]
    master = Master(order, c.scheme, c.feedthrough, config_label(case))
    n_iter = master.initialize(0.0, guess if order[0] is upper else guess[::-1])
    return drive(case, out, system, master, upper, lower, progress, probes, overwrite,
                 static_start_iterations=n_iter, soil_dofs=lower.sub.model.n_dofs)


def run_two_step(case, out: str | Path, progress: Progress | None = None,
                 overwrite: bool = False) -> Path:
    """Step 1: vehicle/track on the rigid foundation; step 2: the soil under its ballast forces."""
    system = build_system(case, foundation="soil")
    upper = track_subsystem(case, system)
    lower, probes = soil_subsystem(case, out)
    master = OneWay([upper, lower], f"two-step, H = {case.cosim.macro_step:g} s")
    master.initialize(0.0, _start(case))
    return drive(case, out, system, master, upper, lower, progress, probes, overwrite,
                 soil_dofs=lower.sub.model.n_dofs)
