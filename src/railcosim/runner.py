"""Run a validated case with the method its ``[solver]`` section names."""
from __future__ import annotations

from pathlib import Path


def simulate(case, out: str | Path, progress=None) -> Path:
    """Monolithic, co-simulated or two-step run of ``case``; returns the result path."""
    if case.solver.method == "monolithic":
        from .reference.monolithic import run_monolithic
        return run_monolithic(case, out, progress)
    if case.solver.method == "cosim":
        if case.foundation.type == "soil":
            from .cosim.soil_run import run_soil_cosim
            return run_soil_cosim(case, out, progress)
        from .cosim.run import run_cosim
        return run_cosim(case, out, progress)
    from .reference.two_step import run_two_step
    return run_two_step(case, out, progress)
