"""The monolithic reference: the whole vehicle/track system in one Newmark integration."""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..cosim.structural import StructureRecording
from ..errors import SubsystemDiverged
from ..integrate.newmark import (
    IntegrationError,
    Newmark,
    Record,
    static_equilibrium,
    tolerance_warning,
)
from ..io.results import ResultWriter
from ..model.assembly import Structure, assemble
from ..model.build import build_system
from .interrupt import DeferredInterrupt
from .recorder import Recorder

Progress = Callable[[float], None]  # progress(t): simulated time reached [s]


def stage(progress, name: str) -> None:
    """Announce a set-up stage (``progress.stage(name)``) if ``progress`` has that method."""
    report = getattr(progress, "stage", None)
    if report is not None:
        report(name)


def run_attrs(case, **extra) -> dict:
    return {"title": case.title, "case": case.model_dump(mode="json"), **extra}


def monolithic_static(system, t: float = 0.0, s: Structure | None = None
                      ) -> tuple[Structure, np.ndarray, np.ndarray]:
    """The assembled whole ``system`` (``s`` if given), its static displacements and contact
    forces with the contacts where they are at time ``t``."""
    s = s or assemble(system, list(system.parts))
    x0, f0 = static_equilibrium(s, s.load, np.zeros(len(s.contacts)), t)
    return s, x0, f0


def output_steps(case) -> int:
    """The output interval in solver steps: rows at multiples of it, whatever the snapshots."""
    return max(round(case.output.dt / case.solver.dt), 1)


def on_grid(t, dt: float, t_end: float):
    """Times ``t`` (s) snapped to the nearest multiple of ``dt`` (or ``t_end``) within 1e-6 dt,
    to 12 significant digits (``0.25``, not ``0.24999999999999997``)."""
    t = np.asarray(t, float)
    k = np.round(t / dt)
    snapped = np.where(np.abs(t - k * dt) <= 1e-6 * dt, k * dt, t)
    snapped = np.where(np.abs(t - t_end) <= 1e-6 * dt, t_end, snapped)
    digits = 12 - int(np.floor(np.log10(max(t_end, 1e-300))))
    out = np.round(snapped, digits)
    return float(out) if out.ndim == 0 else out


def output_segments(snaps, n_end: float, k: int) -> list[tuple[float, float, float]]:
    """Integration segments ``(a, b, record_every)`` in steps, from 0 to ``n_end``.

    Segments end at the snapshot steps ``snaps`` and record on one global grid, the
    multiples of ``k``: every ``k`` from a grid point; once at the end (``b - a``) from a
    snapshot to the next grid point; nothing (0) between two off-grid points.
    """
    inner = {n for n in snaps if 0 < n < n_end - 1e-9}
    inner |= {g for g in (-(-n // k) * k for n in inner) if g < n_end - 1e-9}
    points = [0, *sorted(inner), n_end]
    out = []
    for a, b in zip(points, points[1:], strict=False):
        every = k if a % k == 0 else (b - a if b % k == 0 else 0)
        out.append((a, b, every))
    return out


def run_monolithic(case, out: str | Path, progress: Progress | None = None,
                   overwrite: bool = False) -> Path:
    """Integrate ``case`` monolithically, writing results to ``out`` incrementally."""
    stage(progress, "assembly and static equilibrium")
    system = build_system(case)
    s, x0, f0 = monolithic_static(system)
    m = len(s.contacts)
    integ = Newmark(s, **case.integrator_options())
    integ.start_static(x0, f0)
    sr = StructureRecording(system, s, contacts=True, **case.recording_options())
    rec = Record.allocate(sr.dofs, m, case.output.flush_rows)
    e_limit = s.energy_limit
    dt, t_end = case.solver.dt, case.solver.t_end
    n_end = t_end / dt  # in steps; an integer when dt divides t_end
    n_end = round(n_end) if abs(n_end - round(n_end)) < 1e-9 else n_end
    # snapshots on the step grid, in steps of dt (a segment ends at each), at most t_end
    snaps = {min(round(t / dt), n_end) for t in case.output.snapshot_times}
    grid = output_steps(case) * dt
    with ResultWriter(out, run_attrs(case, method="monolithic"), len(rec.t),  # bounded
                      overwrite=overwrite,
                      significant_digits=case.output.significant_digits) as w:
        recorder = Recorder(w, [sr.declaration])
        # the t = 0 row opens the record buffer: the writes then fill whole file chunks
        rec.t[0], rec.f[0], rec.delta[0] = 0.0, f0, integ.c_delta
        rec.x[0] = integ.stacked(sr.dofs)
        rec.count[0] = 1
        if 0 in snaps:
            recorder.snapshot(0.0, sr.snapshot(x0))

        def flush() -> None:
            k = int(rec.count[0])
            if k:
                t = on_grid(rec.t[:k], grid, t_end)
                recorder.rows(t, sr.series(t, rec.x[:k], rec.f[:k], rec.delta[:k]))
                rec.count[0] = 0
            if progress:
                progress(integ.t)

        stage(progress, "time stepping")
        # a signal is acted on between two calls of the kernel, in Python (an exception raised
        # by a handler inside library code could be lost: 1 SIGTERM in about 20 was)
        with DeferredInterrupt() as signals:
            try:
                for _a, b, every in output_segments(snaps, n_end, output_steps(case)):
                    te = t_end if b == n_end else b * dt
                    while integ.t < te - 1e-12:
                        integ.advance(te - integ.t, rec if every else None, every * dt)
                        flush()
                        if signals.pending is not None:
                            signals.deliver()
                        ke = s.kinetic_energy(integ.v)
                        if not ke <= e_limit:
                            raise SubsystemDiverged("monolithic", integ.t,
                                                    "kinetic energy [J]", ke)
                    if b in snaps:
                        recorder.snapshot(on_grid(te, dt, t_end), sr.snapshot(integ.x))
            except IntegrationError as exc:
                w.set_status("diverged", f"monolithic: {exc}")
                raise SubsystemDiverged("monolithic", exc.time, exc.quantity) from exc
            except SubsystemDiverged as exc:
                w.set_status("diverged", str(exc))
                raise
            finally:  # whatever stops the run, what was computed reaches the file
                flush()
        newton, rejected, accepted, above = integ.clock.tolist()
        w.set_status("completed", f"t_end = {t_end} s; accepted steps {accepted}, "
                     f"rejected {rejected}, Newton iterations {newton}",
                     tolerance_warning(above, integ.dt_max, integ.n_levels))
    return w.final_path
