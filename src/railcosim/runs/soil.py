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
from ..cosim.split import THREE
from ..io.soil_cache import reporting
from .connect import connect_sides
from .cosim import drive, make_master
from .monolithic import Progress, stage
from .resume import Resume
from .sides import ordered_start, snapshot_dir, start_guess, three_subsystems

__all__ = ["run_soil_cosim", "run_two_step", "snapshot_dir"]

SOIL_STAGE = "subsystems (vehicle/track assembly, soil model)"


def soil_sides(case, out: str | Path, progress: Progress | None = None, build=connect_sides):
    """The subsystems of a soil run (``build(case, out)``: ``[upper, lower]``, or the split in
    three); a soil built in this process says where it comes from (a stage line: the on-disk
    cache's hit or miss and the entry's path)."""
    stage(progress, SOIL_STAGE)
    with reporting(lambda line: stage(progress, line)):
        return build(case, out)


def run_soil_cosim(case, out: str | Path, progress: Progress | None = None,
                   overwrite: bool = False, resume: Resume | None = None) -> Path:
    """Co-simulate vehicle/track and soil (Jacobi or Gauss–Seidel, X–T), or vehicle, track and
    soil (the split in three, Gauss–Seidel in the order vehicle, track, soil or, with
    ``cosim.first = "lower"``, the reverse)."""
    build = three_subsystems if case.cosim.split == THREE else connect_sides
    subs = soil_sides(case, out, progress, build)
    order, guess = ordered_start(case, subs)
    master = make_master(case, order)
    stage(progress, "static start (coupling fixed point)")
    n_iter = master.initialize(0.0, guess)
    return drive(case, out, master, subs, progress, overwrite, resume,
                 static_start_iterations=n_iter)


def run_two_step(case, out: str | Path, progress: Progress | None = None,
                 overwrite: bool = False, resume: Resume | None = None) -> Path:
    """Step 1: vehicle/track on the rigid (or ``"equivalent"`` spring–dashpot) foundation;
    step 2: the soil under the forces step 1 gives it."""
    upper, lower = soil_sides(case, out, progress)
    master = OneWay([upper, lower], f"two-step ({case.solver.two_step_foundation} foundation), "
                    f"H = {case.cosim.macro_step:g} s")
    stage(progress, "static start")
    master.initialize(0.0, start_guess(case))
    return drive(case, out, master, [upper, lower], progress, overwrite, resume)
