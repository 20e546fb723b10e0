"""Run a co-simulation case: split, subsystems, master, recording."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..cosim.acceleration import make_acceleration
from ..cosim.adaptive import MacroStepControl
from ..cosim.master import Master
from ..cosim.subsystem import Recording, Variable
from ..errors import CoSimulationDiverged
from ..integrate.newmark import tolerance_warning
from ..io.results import ResultWriter
from .checkpoint import case_digest, checkpoint_path, write_checkpoint
from .connect import connect_sides
from .interrupt import DeferredInterrupt
from .monolithic import Progress, on_grid, run_attrs, stage
from .recorder import Recorder
from .resume import Resume
from .sides import integration_order
from .watch import Watch

FLUSH_SECONDS = 5.0  # buffered rows reach the disk at least this often
PROGRESS_EVERY = 0.2  # s of wall time between progress reports
GROUP_DIM = {"contact": "contact", "railpad": "sleeper", "ballast": "sleeper",
             "foundation": "sleeper"}  # the coupling arrays of each cut group, by name


def config_label(case) -> str:
    c = case.cosim
    ft = f", feedthrough {c.feedthrough}" if c.coupling != "X-X" else ""
    more = (f", extrapolation {c.extrapolation}" if c.extrapolation else "") + (
        f", interpolation {c.interpolation}" if c.interpolation else "") + (
        f", {c.iterations.acceleration} iterations <= {c.iterations.max}"
        if c.iterations.max > 1 else "")
    H = (f"adaptive H in [{c.H_min:g}, {c.H_max:g}] s from {c.macro_step:g} s" if c.adaptive
         else f"H = {c.macro_step:g} s")
    return (f"scheme {c.scheme}{' (' + c.first + ' first)' if c.scheme == 'gauss_seidel' else ''}, "
            f"split {c.split}, type {c.coupling}{ft}{more}, {H}")


def make_master(case, subs: list) -> Master:
    """The master of ``case`` over ``subs`` (scheme, feed-through, predictor, iterations)."""
    c, it = case.cosim, case.cosim.iterations
    return Master(subs, c.scheme, c.feedthrough, config_label(case),
                  extrapolation=c.extrapolation, interpolation=c.interpolation,
                  max_iterations=it.max, tolerance=it.tolerance,
                  acceleration=make_acceleration(it.acceleration, it.relaxation, it.reuse))


def run_cosim(case, out: str | Path, progress: Progress | None = None,
              overwrite: bool = False, resume: Resume | None = None) -> Path:
    """Co-simulate ``case`` (rigid foundation), writing the result file incrementally."""
    stage(progress, "assembly and static equilibrium of the subsystems")
    upper, lower = connect_sides(case, out)
    master = make_master(case, integration_order(case, upper, lower))
    stage(progress, "static start (coupling fixed point)")
    n_iter = master.initialize(0.0)
    return drive(case, out, master, [upper, lower], progress, overwrite, resume,
                 static_start_iterations=n_iter)


def coupling_recording(case, master: Master) -> tuple[Recording, dict[str, int]]:
    """The master's own series: the coupling variables it holds (``coupling_contact_force``,
    ...; unless ``output.coupling = false``), each subsystem's micro-steps and Newton
    iterations per macro step, and with iterations their passes and final residual per macro
    step; the lengths of the coupling dimensions."""
    every = master.coupling_values()
    dims = {GROUP_DIM[k.split(".")[0]]: len(v) for k, v in every.items()}
    values = every if case.output.coupling else {}
    series = [Variable(f"coupling_{k.replace('.', '_')}", (GROUP_DIM[k.split(".")[0]],),
                       "N" if k.endswith("force") else ("m/s" if k.endswith(".v") else "m"),
                       f"coupling variable {k} (held input)") for k in sorted(values)]
    for who in [s.name for s in master.subs]:
        series += [Variable(f"micro_steps_{who}", (), "1",
                            f"micro-steps of the {who} subsystem in the macro step", dtype="i4"),
                   Variable(f"newton_iterations_{who}", (), "1",
                            f"contact Newton iterations ({who})", dtype="i4")]
    if master.max_iterations > 1:
        series += [Variable("coupling_iterations", (), "1",
                            "coupling passes in the macro step", dtype="i4"),
                   Variable("coupling_residual", (), "1",
                            "relative coupling residual at the end of the macro step")]
    if case.cosim.adaptive:
        series += [Variable("macro_step", (), "s", "adaptive: the macro step H that ended the "
                            "row (0: none)"),
                   Variable("rejected_macro_steps", (), "1", "adaptive: macro steps rejected "
                            "and retried since the start (cumulative)", dtype="i4")]
    return Recording(series=tuple(series)), dims


def adaptive_attrs(case, counters: dict, k: int, t: float) -> dict:
    """Totals of an adaptive run after ``k`` accepted macro steps to ``t``: the attributes
    ``macro_steps_accepted``, ``_rejected`` and the accepted H's ``macro_step_min``, ``_mean``,
    ``_max`` [s] (empty without the adaptive step)."""
    if not case.cosim.adaptive:
        return {}
    tick = case.cosim.H_min
    return {"macro_steps_accepted": k, "macro_steps_rejected": counters.get("rejected", 0),
            "macro_step_min": counters.get("H_ticks_min", 0) * tick,
            "macro_step_mean": t / k if k else 0.0,
            "macro_step_max": counters.get("H_ticks_max", 0) * tick}


def h_summary(attrs: dict) -> str:
    """``H = min / mean / max`` of :func:`adaptive_attrs`."""
    return "H min/mean/max = " + " / ".join(f"{attrs[f'macro_step_{x}']:.3g}"
                                            for x in ("min", "mean", "max")) + " s"


def fixed_steps(master, steps: list[float], k0: int, every: int, snap_steps):
    """Macro steps ``steps[k0:]``: ``(k, report, sample?, snapshot?)`` after each."""
    n_macro = len(steps)
    for k, h in enumerate(steps[k0:], start=k0 + 1):
        yield k, master.step(h), k % every == 0 or k == n_macro, k in snap_steps


def adaptive_steps(case, master, k0: int, counters: dict):
    """Adaptive macro steps (:mod:`railcosim.cosim.adaptive`) from the master's time: rejected
    ones restored and retried (and the step after a retry does not grow); every step ends on the
    tick grid and on the output and snapshot
    times; ``counters`` keep the next step (``H_ticks``), the rejections, the last accepted
    step and the smallest and largest (``H_ticks_last``, ``_min``, ``_max``)."""
    c = case.cosim
    ctl = MacroStepControl(c.H_min, c.H_max, c.rtol, c.atol, master, master.interpolation)
    end, every = ctl.ticks(case.solver.t_end), max(ctl.ticks(case.output.dt), 1)
    snaps = sorted({ctl.ticks(ts) for ts in case.output.snapshot_times})
    ticks, k = ctl.ticks(master.t), k0
    n = counters.setdefault("H_ticks", ctl.clamp(ctl.ticks(c.macro_step)))
    for key in ("rejected", "H_ticks_last", "H_ticks_min", "H_ticks_max"):
        counters.setdefault(key, 0)
    retried, v = False, ctl.consistent()
    while ticks < end:
        h = min(n, end - ticks, every - ticks % every, *[s - ticks for s in snaps if s > ticks])
        saved = master.save_state()
        reference = ctl.reference(ticks + h, v)
        step = master.step(h * ctl.tick)
        v_end = ctl.consistent()
        err = ctl.error(master.u, reference, v_end)
        if err.max() > 1 and h > 1:
            master.restore_state(saved)
            counters["rejected"] += 1
            n, retried = min(ctl.propose(h, err), h - 1), True
            continue
        ticks, k, v = ticks + h, k + 1, v_end
        counters.update(H_ticks_last=h, H_ticks_max=max(counters["H_ticks_max"], h),
                        H_ticks_min=min(counters["H_ticks_min"] or h, h))
        n = ctl.propose(h, err) if h == n else max(n, ctl.propose(h, err))
        if retried:  # no growth right after a rejection
            n, retried = min(n, h), False
        counters["H_ticks"] = n
        yield k, step, ticks % every == 0 or ticks == end, ticks in snaps


def drive(case, out: str | Path, master: Master, subs: list, progress: Progress | None = None,
          overwrite: bool = False, resume: Resume | None = None, **attrs) -> Path:
    """Macro-step an initialised ``master`` to ``solver.t_end``, recording as it goes.

    ``subs`` are the master's subsystems in recording priority (the first one's declaration of
    a variable wins: the upper side's contact force in X–X); every recorded value comes through
    :meth:`~railcosim.cosim.subsystem.Subsystem.record` and ``snapshot``.  Every
    ``output.checkpoint_interval`` s of wall time, after the rows reach the disk, a checkpoint
    (:mod:`.checkpoint`) is written beside ``out``; ``resume`` continues from one.
    """
    try:
        return _drive(case, out, master, subs, progress, overwrite, resume, attrs)
    finally:  # the run owns its subsystems: servers and worker processes end with it
        for sub in subs:
            sub.terminate()


def _drive(case, out, master: Master, subs: list, progress, overwrite: bool,
           resume: Resume | None, attrs: dict) -> Path:
    c = case.cosim
    label = master.config
    H, t_end = c.macro_step, case.solver.t_end
    grid = c.H_min if c.adaptive else H  # the times are multiples of this
    n_full = int(np.floor(t_end / H + 1e-9))
    steps = [H] * n_full + ([t_end - n_full * H] if t_end - n_full * H > 1e-9 * H else [])
    n_macro = len(steps)  # the last one shorter when H does not divide t_end
    every = max(int(round(case.output.dt / H)), 1)
    snap_steps = {min(int(round(ts / H)), n_macro): ts for ts in case.output.snapshot_times}
    coupling, dims = coupling_recording(case, master)
    recordings = [sub.recording() for sub in subs]
    for r in recordings:
        attrs.update(r.attrs)
    names = [s.name for s in master.subs]
    flush_rows = case.output.flush_rows
    attrs = run_attrs(case, method=case.solver.method, cosim=label,
                      checkpoint=checkpoint_path(out).name, target=Path(out).name, **attrs)
    with ResultWriter(out, attrs, flush_rows, overwrite=overwrite,
                      significant_digits=case.output.significant_digits) as w:
        rec = Recorder(w, [*recordings, coupling], dims)
        buf: dict[str, list] = {}
        clock = {"flush": time.monotonic(), "progress": 0.0}

        iterating = master.max_iterations > 1

        def sample(t: float, step=None, k: int = 0) -> None:
            reports = step.reports if step else None
            row = {"t": on_grid(t, grid, t_end)}
            for sub in reversed(subs):  # the first subsystem's value wins
                row.update(sub.record())
            for name, v in (master.coupling_values() if case.output.coupling else {}).items():
                row[f"coupling_{name.replace('.', '_')}"] = v
            for who, r in zip(names, reports or [None] * len(names), strict=False):
                row[f"micro_steps_{who}"] = r.micro_steps if r else 0
                row[f"newton_iterations_{who}"] = r.newton_iterations if r else 0
            if iterating:
                row["coupling_iterations"] = step.iterations if step else 0
                row["coupling_residual"] = step.residual if step else 0.0
            if c.adaptive:
                row["macro_step"] = counters["H_ticks_last"] * c.H_min if step else 0.0
                row["rejected_macro_steps"] = counters.get("rejected", 0)
            if step:
                watch.row(k, row)
            for key, v in row.items():
                buf.setdefault(key, []).append(v)
            if len(buf["t"]) >= flush_rows or time.monotonic() - clock["flush"] >= FLUSH_SECONDS:
                flush()

        def flush() -> None:
            if not buf.get("t"):
                return
            arr = {k: np.asarray(v, float) for k, v in buf.items()}
            rec.rows(arr.pop("t"), arr)
            buf.clear()
            clock["flush"] = time.monotonic()

        def snapshot(t: float) -> None:
            values = {}
            for sub in reversed(subs):
                values.update(sub.snapshot())
            rec.snapshot(on_grid(t, grid, t_end), values)

        counters = {"above_tolerance": 0, "passes": 0}  # passes: of the accepted macro steps
        watch = Watch(master, counters, case)
        k0, ckpt, passes_known = 0, checkpoint_path(out), True
        if resume is None:
            sample(0.0)
            if 0 in snap_steps:
                snapshot(0.0)
        else:
            k0 = resume.restore(master, rec, counters)
            passes_known = "passes" in resume.counters  # not in an older checkpoint
        watch.start()
        interval, digest = case.output.checkpoint_interval, case_digest(case)
        stage(progress, "time stepping")
        clock["checkpoint"] = time.monotonic()
        with DeferredInterrupt() as signals:  # a signal waits for the end of the macro step
            try:
                k = k0
                stepper = (adaptive_steps(case, master, k0, counters) if c.adaptive
                           else fixed_steps(master, steps, k0, every, snap_steps))
                for k, step, sample_now, snapshot_now in stepper:
                    counters["above_tolerance"] += sum(r.above_tolerance_steps
                                                       for r in step.reports)
                    counters["passes"] += step.iterations
                    watch.check(k, step)
                    if sample_now:
                        sample(master.t, step, k)
                    if snapshot_now:
                        snapshot(master.t)
                    if interval and (signals.pending is not None
                                     or time.monotonic() - clock["checkpoint"] >= interval):
                        flush()
                        watch.sync()
                        write_checkpoint(ckpt, master.save_state(), k, counters, digest)
                        clock["checkpoint"] = time.monotonic()
                    if signals.pending is not None:  # interrupted: resumable from the checkpoint
                        signals.deliver()
                    if progress and time.monotonic() - clock["progress"] >= PROGRESS_EVERY:
                        clock["progress"] = time.monotonic()
                        progress(master.t)
            except CoSimulationDiverged as exc:
                w.set_status("diverged", str(exc),
                             extra=watch.attrs() | adaptive_attrs(case, counters, k, master.t))
                raise
            finally:  # whatever stops the run, what was computed reaches the file
                flush()
        warnings = (tolerance_warning(counters["above_tolerance"], case.solver.dt,
                                      case.solver.levels), watch.warning())
        totals = adaptive_attrs(case, counters, k, master.t)
        done = (f"{k} macro steps ({counters['rejected']} rejected), {h_summary(totals)}"
                if c.adaptive else f"{n_macro} macro steps")
        if iterating and k and passes_known:
            totals["coupling_passes_mean"] = counters["passes"] / k
            done += f", {totals['coupling_passes_mean']:.2f} coupling passes per macro step"
        w.set_status("completed", f"{label}; {done}",
                     "; ".join(m for m in warnings if m), extra=watch.attrs() | totals)
    ckpt.unlink(missing_ok=True)  # the run is complete: nothing left to resume
    return w.final_path
