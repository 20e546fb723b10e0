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


def check_outputs(case, out, overwrite: bool = False, protect=(), png: bool = False,
                  resumed: bool = False) -> None:
    """Everything a run of ``case`` into ``out`` will write may be written, else
    :class:`~railcosim.io.results.OutputError` (before any computation): the ``.nc`` result,
    its ``.png`` plot with ``png``, and a soil run's snapshot folder (empty, or ``overwrite``;
    a ``resumed`` run continues its own).  ``protect``: input files never written over."""
    from ..io.results import RESULT_SUFFIX, OutputError, check_folder, check_output, refuse_existing
    out = Path(out)
    check_output(out, RESULT_SUFFIX, overwrite, protect)
    if png:
        check_output(out.with_suffix(".png"), ".png", overwrite, protect)
    if case.foundation.type != "soil":
        return
    from .sides import snapshot_dir
    folder = snapshot_dir(case, out)
    if folder is None or not Path(folder).exists():
        return
    folder = Path(folder)
    if not folder.is_dir():
        raise OutputError(f"{folder} (soil snapshots) is a file; choose another result name")
    if any(folder.iterdir()):
        refuse_existing(folder, overwrite or resumed, "(soil snapshots) holds files")
    check_folder(folder)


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
