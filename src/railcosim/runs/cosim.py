"""Run a co-simulation case: split, subsystems, master, recording."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..integrate.newmark import tolerance_warning
from ..io.results import ResultWriter
from ..model.build import build_system
from ..cosim.master import Master
from ..cosim.split import make_split
from ..errors import CoSimulationDiverged
from .monolithic import Progress, run_attrs
from .recorder import SystemRecorder
from .connect import connect_sides
from .sides import integration_order

FLUSH_SECONDS = 5.0  # buffered rows reach the disk at least this often
GROUP_DIM = {"contact": "contact", "railpad": "sleeper", "ballast": "sleeper"}


def config_label(case) -> str:
    c = case.cosim
    ft = f", feedthrough {c.feedthrough}" if c.coupling != "X-X" else ""
    return (f"scheme {c.scheme}{' (' + c.first + ' first)' if c.scheme == 'gauss_seidel' else ''}, "
            f"split {c.split}, type {c.coupling}{ft}, H = {c.macro_step:g} s")


def run_cosim(case, out: str | Path, progress: Progress | None = None) -> Path:
    """Co-simulate ``case`` (rigid foundation), writing the result file incrementally."""
    c = case.cosim
    system = build_system(case)
    upper, lower = connect_sides(case, out)
    master = Master(integration_order(case, upper, lower), c.scheme, c.feedthrough,
                    config_label(case))
    n_iter = master.initialize(0.0)
    return drive(case, out, system, master, upper, lower, progress, static_start_iterations=n_iter)


def drive(case, out: str | Path, system, master: Master, upper, lower,
          progress: Progress | None = None, soil_probes: list[str] | None = None,
          **attrs) -> Path:
    """Macro-step an initialised ``master`` to ``solver.t_end``, recording as it goes.

    ``upper`` holds the vehicle (and the rail and sleepers unless ``lower`` does);
    ``soil_probes`` names the ``lower.probes()`` recorded as ``soil_displacement``.
    """
    c = case.cosim
    label = master.config
    H, t_end = c.macro_step, case.solver.t_end
    n_full = int(np.floor(t_end / H + 1e-9))
    steps = [H] * n_full + ([t_end - n_full * H] if t_end - n_full * H > 1e-9 * H else [])
    n_macro = len(steps)  # the last one shorter when H does not divide t_end
    every = max(int(round(case.output.dt / H)), 1)
    snap_steps = {min(int(round(ts / H)), n_macro): ts for ts in case.output.snapshot_times}
    group = make_split(c.split, c.coupling).group
    dim = GROUP_DIM[group]
    coupling_names = sorted(master.coupling_values())
    extra = {f"coupling_{k.replace('.', '_')}": ((dim,), "N" if k.endswith("force") else
                                                   ("m/s" if k.endswith(".v") else "m"),
                                                   f"coupling variable {k} (held input)")
             for k in coupling_names}
    for who in [s.name for s in master.subs]:
        extra[f"micro_steps_{who}"] = ((), "1", f"micro-steps of the {who} subsystem in the macro step")
        extra[f"newton_iterations_{who}"] = ((), "1", f"contact Newton iterations ({who})")
    flush_rows = case.output.flush_rows
    attrs = run_attrs(case, method=case.solver.method, cosim=label, **attrs)
    with ResultWriter(out, attrs, flush_rows) as w:
        rec = SystemRecorder(w, system, extra, soil_probes)
        buf: dict[str, list] = {}
        clock = {"flush": time.monotonic(), "progress": 0.0}

        def sample(t: float, reports=None) -> None:
            pr = {**lower.probes(), **upper.probes()}  # upper's contact force wins (X-X)
            row = {"t": t, "contact_force": pr.get("contact_force"),
                   "contact_compression": pr.get("contact_compression"),
                   "vehicle": pr["vehicle"], "sleepers": pr["sleepers"]}
            cv = master.coupling_values()
            for k in coupling_names:
                row[f"coupling_{k.replace('.', '_')}"] = cv[k]
            for who, r in zip([s.name for s in master.subs], reports or [None, None]):
                row[f"micro_steps_{who}"] = r.micro_steps if r else 0
                row[f"newton_iterations_{who}"] = r.newton_iterations if r else 0
            if soil_probes:
                row["soil_displacement"] = np.concatenate([pr[p] for p in soil_probes])
            for k, v in row.items():
                buf.setdefault(k, []).append(v)
            if len(buf["t"]) >= flush_rows or time.monotonic() - clock["flush"] >= FLUSH_SECONDS:
                flush()

        def flush() -> None:
            if not buf.get("t"):
                return
            arr = {k: np.asarray(v, float) for k, v in buf.items()}
            rec.rows(arr.pop("t"), arr.pop("contact_force"), arr.pop("contact_compression"),
                     arr.pop("vehicle"), arr.pop("sleepers"), **arr)
            buf.clear()
            clock["flush"] = time.monotonic()

        def snapshot(t: float) -> None:
            pr = {**lower.probes(), **upper.probes()}
            rec.snapshot(t, pr["rail_w"], pr["sleepers"])

        sample(0.0)
        if 0 in snap_steps:
            snapshot(0.0)
        above_tolerance = 0
        try:
            for k, h in enumerate(steps, start=1):
                step = master.step(h)
                above_tolerance += sum(r.above_tolerance_steps for r in step.reports)
                if k % every == 0 or k == n_macro:
                    sample(master.t, step.reports)
                if k in snap_steps:
                    snapshot(master.t)
                if progress and time.monotonic() - clock["progress"] > 0.2:
                    clock["progress"] = time.monotonic()
                    progress(master.t)
        except CoSimulationDiverged as exc:
            w.set_status("diverged", str(exc))
            raise
        finally:  # whatever stops the run, what was computed reaches the file
            flush()
        w.set_status("completed", f"{label}; {n_macro} macro steps",
                     tolerance_warning(above_tolerance, case.solver.dt, case.solver.levels))
    return Path(out)
