"""Vehicle/track co-simulated with the 3D soil (sleeper/soil split), and the two-step model.

The upper subsystem is the whole vehicle/track (the ballast elements are held there, role X:
they receive the footing displacement and velocity); the soil receives the ballast forces
(role T) at the footings' reference points and returns their motion (paper §2.2, §4.2).
The two-step model (:class:`~railcosim.cosim.master.OneWay`) runs the same upper subsystem on
footings held at rest — the rigid foundation — and forces the soil with its ballast forces.
"""
from __future__ import annotations

from pathlib import Path

from ..cosim.master import Master, OneWay
from ..model.build import build_system
from .cosim import config_label, drive
from .monolithic import Progress
from .connect import connect_sides
from .sides import integration_order, start_guess


def run_soil_cosim(case, out: str | Path, progress: Progress | None = None) -> Path:
    """Co-simulate vehicle/track and soil (Jacobi or Gauss–Seidel, X–T)."""
    c = case.cosim
    system = build_system(case, foundation="soil")
    upper, lower = connect_sides(case, out)
    probes = [p[0] for p in case.soil_probes()]
    order = integration_order(case, upper, lower)
    guess = start_guess(case)  # [upper's inputs, lower's inputs]
    master = Master(order, c.scheme, c.feedthrough, config_label(case))
    n_iter = master.initialize(0.0, guess if order[0] is upper else guess[::-1])
    return drive(case, out, system, master, upper, lower, progress, probes,
                 static_start_iterations=n_iter, soil_dofs=lower.sub.model.n_dofs)


def run_two_step(case, out: str | Path, progress: Progress | None = None) -> Path:
    """Step 1: vehicle/track on the rigid foundation; step 2: the soil under its ballast forces."""
    system = build_system(case, foundation="soil")
    upper, lower = connect_sides(case, out)
    probes = [p[0] for p in case.soil_probes()]
    master = OneWay([upper, lower], f"two-step, H = {case.cosim.macro_step:g} s")
    master.initialize(0.0, start_guess(case))
    return drive(case, out, system, master, upper, lower, progress, probes,
                 soil_dofs=lower.sub.model.n_dofs)
