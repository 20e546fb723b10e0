"""Vehicle/track co-simulated with the 3D soil (sleeper/soil split), and the two-step model.

The upper subsystem is the whole vehicle/track (the ballast elements are held there, role X:
they receive the footing displacement and velocity); the soil receives the ballast forces
(role T) at the footings' reference points and returns their motion (paper §2.2, §4.2).
The two-step model (:class:`~railcosim.cosim.master.OneWay`) runs the same upper subsystem on
footings held at rest — the rigid foundation — and forces the soil with its ballast forces.
"""
from __future__ import annotations

from pathlib import Path

from ..cosim.master import OneWay
from .cosim import drive, make_master
from .monolithic import Progress
from .resume import Resume
from .sides import integration_order, soil_subsystem, start_guess, track_subsystem


def run_soil_cosim(case, out: str | Path, progress: Progress | None = None,
                   resume: Resume | None = None) -> Path:
    """Co-simulate vehicle/track and soil (Jacobi or Gauss–Seidel, X–T)."""
    upper, lower = track_subsystem(case), soil_subsystem(case, out)
    order = integration_order(case, upper, lower)
    guess = start_guess(case)  # [upper's inputs, lower's inputs]
    master = make_master(case, order)
    n_iter = master.initialize(0.0, guess if order[0] is upper else guess[::-1])
    return drive(case, out, master, [upper, lower], progress, resume,
                 static_start_iterations=n_iter)


def run_two_step(case, out: str | Path, progress: Progress | None = None,
                 resume: Resume | None = None) -> Path:
    """Step 1: vehicle/track on the rigid foundation; step 2: the soil under its ballast forces."""
    upper, lower = track_subsystem(case), soil_subsystem(case, out)
    master = OneWay([upper, lower], f"two-step, H = {case.cosim.macro_step:g} s")
    master.initialize(0.0, start_guess(case))
    return drive(case, out, master, [upper, lower], progress, resume)
