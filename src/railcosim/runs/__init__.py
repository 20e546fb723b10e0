"""Run drivers: monolithic, co-simulated and two-step runs of a validated case, and the recorder."""
from __future__ import annotations

from pathlib import Path

from ..errors import CaseError


def check_runnable(case) -> None:
    """What a run checks beyond the case file: its FMU sides opened, their variable maps
    checked, one instance made and freed (:func:`~railcosim.runs.sides.fmu_errors`); raises
    :class:`CaseError` with one line per problem."""
    if case.cosim.upper.fmu or case.cosim.lower.fmu:
        from .sides import fmu_errors
        errors = fmu_errors(case)
        if errors:
            raise CaseError(errors)


def simulate(case, out: str | Path, progress=None, overwrite: bool = False,
             resume=None) -> Path:
    """Monolithic, co-simulated or two-step run of ``case``; returns the result path.

    An existing ``out`` is replaced only with ``overwrite`` (see :mod:`railcosim.io.results`
    for where a run that does not complete leaves its rows).  ``resume``: a
    :class:`~railcosim.runs.resume.Resume` of ``case`` (co-simulations only).
    """
    if case.solver.method == "monolithic":
        if resume is not None:
            raise ValueError("monolithic runs have no checkpoints to resume from")
        from .monolithic import run_monolithic
        return run_monolithic(case, out, progress, overwrite)
    if case.solver.method == "cosim":
        if case.foundation.type == "soil":
            from .soil import run_soil_cosim
            return run_soil_cosim(case, out, progress, overwrite, resume)
        from .cosim import run_cosim
        return run_cosim(case, out, progress, overwrite, resume)
    from .soil import run_two_step
    return run_two_step(case, out, progress, overwrite, resume)
