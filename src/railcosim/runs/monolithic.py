"""The monolithic reference: the whole vehicle/track system in one Newmark integration."""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..errors import SubsystemDiverged
from ..integrate.newmark import (IntegrationError, Newmark, Record, static_equilibrium,
                                 tolerance_warning)
from ..cosim.structural import StructureRecording
from .recorder import Recorder
from ..io.results import ResultWriter
from ..model.assembly import Structure, assemble
from ..model.build import build_system

Progress = Callable[[float], None]


def run_attrs(case, **extra) -> dict:
    return {"title": case.title, "case": case.model_dump(mode="json"), **extra}


def monolithic_static(system) -> tuple[Structure, np.ndarray, np.ndarray]:
    """The assembled whole ``system``, its static displacements and contact forces at t = 0."""
    s = assemble(system, list(system.parts))
    x0, f0 = static_equilibrium(s, s.load, np.zeros(len(s.contacts)), 0.0)
    return s, x0, f0


def run_monolithic(case, out: str | Path, progress: Progress | None = None) -> Path:
    """Integrate ``case`` monolithically, writing results to ``out`` incrementally."""
    system = build_system(case)
    s, x0, f0 = monolithic_static(system)
    m = len(s.contacts)
    integ = Newmark(s, **case.integrator_options())
    integ.set_state(0.0, x0, np.zeros(s.n), np.zeros(s.n), f0)
    integ.c_delta[:] = (f0 / integ.c_K) ** (2 / 3)
    sr = StructureRecording(system, s, contacts=True)
    rec = Record.allocate(sr.dofs, m, case.output.flush_rows)
    e_limit = s.energy_limit
    dt = case.solver.dt  # snapshots on the step grid (a segment per snapshot keeps dt)
    snapshots = sorted({round(t / dt) * dt for t in case.output.snapshot_times})
    t_end = case.solver.t_end
    with ResultWriter(out, run_attrs(case, method="monolithic"), len(rec.t)) as w:  # bounded
        recorder = Recorder(w, [sr.declaration])
        recorder.rows(np.zeros(1), sr.series(x0[sr.dofs][None], f0[None],
                                             integ.c_delta[None].copy()))
        if 0.0 in snapshots:
            recorder.snapshot(0.0, sr.snapshot(x0))

        def flush() -> None:
            k = int(rec.count[0])
            if k:
                recorder.rows(rec.t[:k], sr.series(rec.x[:k], rec.f[:k], rec.delta[:k]))
                rec.count[0] = 0
            if progress:
                progress(integ.t)

        try:
            for te in [t for t in snapshots if t > 0] + [t_end]:
                while integ.t < te - 1e-12:
                    integ.advance(te - integ.t, rec, case.output.dt)
                    flush()
                    ke = s.kinetic_energy(integ.v)
                    if not ke <= e_limit:
                        raise SubsystemDiverged("monolithic", integ.t, "kinetic energy [J]", ke)
                if te in snapshots:
                    recorder.snapshot(te, sr.snapshot(integ.x))
        except IntegrationError as exc:
            w.set_status("diverged", f"monolithic: {exc}")
            raise SubsystemDiverged("monolithic", exc.time, exc.quantity) from exc
        except SubsystemDiverged as exc:
            w.set_status("diverged", str(exc))
            raise
        finally:  # whatever stops the run, what was computed reaches the file
            flush()
        w.set_status("completed", f"t_end = {t_end} s; accepted steps {int(integ.clock[2])}, "
                     f"rejected {int(integ.clock[1])}, Newton iterations {int(integ.clock[0])}",
                     tolerance_warning(integ.clock[3], integ.dt_max, integ.n_levels))
    return Path(out)
