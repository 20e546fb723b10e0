"""``railcosim reproduce figN``: regenerate the figures of the paper (PNG + netCDF data).

§4.1 (rigid foundation, single wheel, 81 sleepers, rail snapshot at t = 0.2 s):

* fig8  — rail deflection, H = 1e-4 s, W/R split, Jacobi vs Gauss–Seidel, X–X and X–T;
* fig9  — error vs monolithic along the track, H = 1e-6 s, Jacobi, W/R vs R/S, X–X vs X–T;
* fig10 — error vs macro step H (1e-6 .. 1e-3 s), splits x types, Jacobi and Gauss–Seidel;
  each run judged by :func:`railcosim.runs.watch.verdict` and set against the stability map
  (:mod:`railcosim.mapcheck`); also writes ``conclusions.md``, the paper's conclusions checked
  on these results and the table of the map against the runs;
* fig11 — rail vs sleeper deflection error, R/S split, Jacobi, H = 1e-4 s, X–X vs X–T.

§4.2 (3D soil, H = 1e-3 s; the runs are shared, under ``out/soil``):

* fig12 — soil displacement under sleeper 20, soft / medium / stiff, Jacobi vs Gauss–Seidel vs
  two-step;
* fig13 — the same point, single wheel vs half-car, Gauss–Seidel vs two-step;
* fig14 — the wheel motion of both vehicles, Gauss–Seidel vs two-step on the rigid and on the
  equivalent foundation (``solver.two_step_foundation``; the rigid two-step model's
  wheel rides on the rigid foundation: its displacement lacks the soil's).

Paper runs use the micro-step 1e-6 s of the paper's monolithic reference; ``--quick`` uses
1e-5 s (and the macro steps from 1e-5 s), enough to show the same trends in a minute or two.
X–T runs use ``feedthrough = "held"`` (the reading of the paper's Fig. 5 that reproduces its
Jacobi instability); Fig. 8 and Fig. 10 also show ``"exchange"`` for comparison.
"""
from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .io.results import written

CASE = "paper/wheel_rigid_monolithic.toml"
Log = Callable[[str], None]


@dataclass(frozen=True)
class Job:
    name: str
    overrides: tuple[str, ...]
    case: str = CASE
    needs: tuple[str, ...] = ()  # attributes an earlier run's file must have to be reused


def _done(path: Path, case, needs: tuple[str, ...] = ()) -> str | None:
    """Status of an earlier run of the same case at ``path`` with the attributes ``needs``
    (None: run it)."""
    if not path.exists():
        return None
    from .io.results import open_result
    try:
        with open_result(path) as ds:
            same = ds.attrs.get("case") == case.model_dump(mode="json")
            status, msg = ds.attrs.get("status"), ds.attrs.get("status_message", "")
            same &= all(k in ds.attrs for k in needs)  # e.g. from before they were recorded
    except (OSError, ValueError):
        return None
    if same and status == "completed":
        return "completed (earlier run)"
    if same and status == "diverged":
        return f"diverged (earlier run): {msg}"
    return None


def _run(job: Job, out_dir: str) -> tuple[str, str, str]:
    """Run one case in a worker (or reuse a finished run of the same case)."""
    from .errors import SubsystemDiverged
    from .io.case import load_case, shipped_case
    from .runs import simulate

    path = Path(out_dir) / f"{job.name}.nc"
    case = load_case(shipped_case(job.case), list(job.overrides))
    earlier = _done(path, case, job.needs)
    if earlier:
        return job.name, str(path), earlier
    path.unlink(missing_ok=True)  # an earlier run of another case or unfinished: its own file
    try:
        simulate(case, path)
        return job.name, str(path), "completed"
    except SubsystemDiverged as exc:
        return job.name, str(path), f"diverged: {exc}"


def run_jobs(jobs: list[Job], out: Path, log: Log, workers: int | None = None) -> dict:
    """Run jobs on the machine's cores; ``{name: (path, status)}``.  Interrupted (Ctrl-C,
    SIGTERM: the workers stop too, :class:`~railcosim.runs.pool.WorkerPool`), the
    ``KeyboardInterrupt`` is re-raised with ``summary``: the runs kept for the next
    invocation, those to redo."""
    from .runs.pool import WorkerPool
    out.mkdir(parents=True, exist_ok=True)
    workers = workers or min(os.cpu_count() or 1, 2, len(jobs))
    results, ended, futures, pool = {}, {}, [], None

    def record(name, path, status):
        results[name] = (path, status)
        log(f"  {name}: {status}")

    try:
        if workers == 1:
            for j in jobs:
                try:
                    record(*_run(j, str(out)))
                except KeyboardInterrupt as exc:
                    ended[j.name] = exc
                    raise
        else:
            with WorkerPool(workers) as pool:
                futures = [pool.submit(_run, j, str(out)) for j in jobs]
                for f in futures:
                    record(*f.result())
    except KeyboardInterrupt as exc:
        if workers > 1:  # the pool has stopped: what its workers ended with
            for j, f in zip(jobs, futures, strict=False):
                if j.name in results or not f.done() or f.cancelled():
                    continue
                if f.exception() is None:
                    record(*f.result())
                else:
                    ended[j.name] = f.exception()
        exc.summary = _interrupted(jobs, results, ended, out, pool)
        raise
    return results


def _interrupted(jobs: list[Job], results: dict, ended: dict, out: Path, pool) -> str:
    """What an interrupted :func:`run_jobs` kept (reused next time) and left to redo, and
    the workers ``pool`` killed (None: none)."""
    kept = [j.name for j in jobs if j.name in results]
    cut = [n + (f" (interrupted: {Path(e.result_path).name})" if getattr(e, "result_path", None)
                else " (stopped before writing)" if isinstance(e, KeyboardInterrupt)
                else f" ({type(e).__name__})") for n, e in ended.items()
           if not (isinstance(e, KeyboardInterrupt) and str(e) == "not started")]
    rest = len(jobs) - len(kept) - len(cut)
    return (f"{len(kept)} of {len(jobs)} runs complete in {out}, reused by the next reproduce "
            "into it"
            + (f" ({', '.join(kept)})" if kept else "") + "; redone: "
            + ", ".join(cut + ([f"{rest} not started"] if rest else []))
            + (f"; {len(pool.killed)} worker(s) killed after {pool.grace:g} s: a partial file "
               "of theirs says running" if pool is not None and pool.killed else ""))


LEAN = ("output.sleepers=[20, 40]", "output.coupling=false")  # the figures use the snapshots


def _base(quick: bool) -> tuple[str, ...]:
    dt = 1e-5 if quick else 1e-6
    return (f"solver.dt={dt}", "solver.t_end=0.2", "output.snapshot_times=[0.2]",
            f"output.dt={max(dt, 1e-5)}", *LEAN)


def _cosim(split: str, coupling: str, scheme: str, H: float, feedthrough: str = "held") -> tuple:
    return ("solver.method='cosim'", f"cosim.split='{split}'", f"cosim.coupling='{coupling}'",
            f"cosim.scheme='{scheme}'", f"cosim.macro_step={H}",
            f"cosim.feedthrough='{feedthrough}'")


def _tag(split, coupling, scheme, H, feedthrough="held") -> str:
    s = {"wheel_rail": "WR", "rail_sleeper": "RS"}[split]
    sch = {"jacobi": "J", "gauss_seidel": "GS"}[scheme]
    ft = "" if coupling == "X-X" or feedthrough == "held" else "_exch"
    return f"{sch}_{s}_{coupling.replace('-', '')}{ft}_H{H:.0e}"


def _snapshot(path: str, var: str = "rail_deflection", t: float = 0.2):
    import xarray as xr
    with xr.open_dataset(path) as ds:
        if var not in ds or ds.sizes.get("snapshot_time", 0) == 0:
            return None, None
        k = int(np.argmin(np.abs(ds["snapshot_time"].values - t)))
        if abs(ds["snapshot_time"].values[k] - t) > 1e-9:
            return None, None
        coord = "x" if var == "rail_deflection" else "sleeper"
        return ds[coord].values.astype(float), ds[var].values[k]


def _error(ref_path: str, path: str, var: str = "rail_deflection", t: float = 0.2) -> float:
    """max |B - A| / max |A| of a snapshot at ``t`` (inf when B has none: diverged)."""
    _, a = _snapshot(ref_path, var, t)
    _, b = _snapshot(path, var, t)
    if b is None or not np.all(np.isfinite(b)):
        return float("inf")
    return float(np.max(np.abs(b - a)) / np.max(np.abs(a)))


def _figure(rows: int, cols: int, size=(11, 4.2)):
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    fig = Figure(figsize=(size[0], size[1] * rows), constrained_layout=True)
    return fig, fig.subplots(rows, cols, squeeze=False)


QUICK_MARK = "--quick: coarser steps than the paper (micro-step 1e-5 s), trends only"


def _save(fig, path: Path, quick: bool) -> None:
    """Write ``fig`` atomically (a figure of an earlier ``reproduce`` is replaced only once the
    new one is complete); a ``--quick`` figure says so at its top (red)."""
    if quick:
        title = fig.get_suptitle()
        fig.suptitle(f"{title}\n{QUICK_MARK}" if title else QUICK_MARK, color="firebrick")
    with written(path, overwrite=True) as tmp:
        fig.savefig(tmp, dpi=120, format="png")


# -- figures ---------------------------------------------------------------------------------
def fig8(out: Path, quick: bool, log: Log) -> list[str]:
    H = 1e-4
    jobs = [Job("monolithic", _base(quick))]
    for coupling in ("X-X", "X-T"):
        for scheme in ("jacobi", "gauss_seidel"):
            jobs.append(Job(_tag("wheel_rail", coupling, scheme, H),
                            _base(quick) + _cosim("wheel_rail", coupling, scheme, H)))
    jobs.append(Job(_tag("wheel_rail", "X-T", "jacobi", H, "exchange"),
                    _base(quick) + _cosim("wheel_rail", "X-T", "jacobi", H, "exchange")))
    res = run_jobs(jobs, out, log)
    x, mono = _snapshot(res["monolithic"][0])
    fig, ax = _figure(1, 2)
    lines = []
    for a, coupling in zip(ax[0], ("X-X", "X-T"), strict=False):
        a.plot(x, mono * 1e3, "k-", lw=2, label="monolithic")
        for name, (path, status) in res.items():
            if f"_{coupling.replace('-', '')}" not in name:
                continue
            xs, w = _snapshot(path)
            err = _error(res["monolithic"][0], path)
            lab = name.split("_H")[0].replace("_", " ")
            lines.append(f"fig8 {name}: max error {err:.3e} of max deflection ({status})")
            if w is not None:
                a.plot(xs, w * 1e3, "--" if "GS" in name else "-", label=f"{lab} (err {err:.1%})")
        a.set(title=f"W/R split, {coupling}, H = {H:g} s, t = 0.2 s", xlabel="x (m)",
              ylabel="rail deflection (mm, + down)", xlim=(14, 34))
        a.invert_yaxis()
        a.legend(fontsize=8)
    _save(fig, out / "fig8.png", quick)
    return lines + [f"wrote {out / 'fig8.png'}"]


def fig9(out: Path, quick: bool, log: Log) -> list[str]:
    H = 1e-5 if quick else 1e-6
    configs = [(s, c) for s in ("wheel_rail", "rail_sleeper") for c in ("X-X", "X-T")]
    jobs = [Job("monolithic", _base(quick))] + [
        Job(_tag(s, c, "jacobi", H), _base(quick) + _cosim(s, c, "jacobi", H)) for s, c in configs]
    res = run_jobs(jobs, out, log)
    x, mono = _snapshot(res["monolithic"][0])
    fig, ax = _figure(1, 1)
    lines = []
    for s, c in configs:
        name = _tag(s, c, "jacobi", H)
        xs, w = _snapshot(res[name][0])
        if w is None:
            lines.append(f"fig9 {name}: {res[name][1]}")
            continue
        ax[0, 0].plot(xs, (w - mono) * 1e6, label=f"J {s} {c}")
        lines.append(f"fig9 {name}: max |error| {np.max(np.abs(w - mono)) * 1e6:.3f} um "
                     f"({np.max(np.abs(w - mono)) / np.max(np.abs(mono)):.2e} relative)")
    ax[0, 0].set(title=f"Rail deflection error vs monolithic, t = 0.2 s, Jacobi, H = {H:g} s",
                 xlabel="x (m)", ylabel="error (um)", xlim=(14, 34))
    ax[0, 0].legend()
    _save(fig, out / "fig9.png", quick)
    return lines + [f"wrote {out / 'fig9.png'}"]


WATCHED = ("watch_macro_steps", "watch_energy")  # run-end quantities of runs.watch (verdicts)
FIG10_H = (1e-6, 2e-6, 5e-6, 1e-5, 2e-5, 5e-5, 1e-4, 2e-4, 5e-4, 1e-3)
FIG10_CONFIGS = [(s, c, sch, ft) for s in ("wheel_rail", "rail_sleeper") for c in ("X-X", "X-T")
                 for sch in ("jacobi", "gauss_seidel") for ft in ("held",)] + [
    ("wheel_rail", "X-T", "jacobi", "exchange"), ("rail_sleeper", "X-T", "jacobi", "exchange")]


def _fig10_maps(quick: bool, Hs, out: Path, log: Log) -> tuple[np.ndarray, ...]:
    """Map verdicts, worst spectral radii and predicted errors of :data:`FIG10_CONFIGS` over
    ``Hs``: the case of
    the runs with ``feedthrough = "held"`` for the paper's configurations, ``"exchange"`` for the
    others (:func:`railcosim.mapcheck.mapped`)."""
    from .io.case import load_case, shipped_case
    from .mapcheck import mapped
    from .runs.stability import PAPER
    maps = {ft: mapped(load_case(shipped_case(CASE), [*_base(quick), f"cosim.feedthrough='{ft}'"]),
                       Hs, out, f"map_{ft}", log) for ft in ("held", "exchange")}
    rows = [(maps[ft], PAPER.index((s, c, sch))) for s, c, sch, ft in FIG10_CONFIGS]
    return tuple(np.array([m[key][i] for m, i in rows]) for key in ("verdict", "rho", "accuracy"))


def fig10(out: Path, quick: bool, log: Log) -> list[str]:
    import xarray as xr

    from .mapcheck import predicted, run_verdicts, table
    Hs = tuple(h for h in FIG10_H if h >= (1e-5 if quick else 0))
    jobs = [Job("monolithic", _base(quick))]
    for s, c, sch, ft in FIG10_CONFIGS:
        jobs += [Job(_tag(s, c, sch, H, ft), _base(quick) + _cosim(s, c, sch, H, ft),
                     needs=WATCHED) for H in Hs]
    res = run_jobs(jobs, out, log)
    ref = res["monolithic"][0]
    labels = [f"{'J' if sch == 'jacobi' else 'GS'} {'W/R' if s == 'wheel_rail' else 'R/S'} {c}"
              + (" exchange" if ft == "exchange" else "") for s, c, sch, ft in FIG10_CONFIGS]
    paths = [[res[_tag(s, c, sch, H, ft)][0] for H in Hs] for s, c, sch, ft in FIG10_CONFIGS]
    err = np.array([[_error(ref, p) for p in row] for row in paths])
    runs = [run_verdicts(row) for row in paths]
    run_v = np.array([r[0] for r in runs])
    why = [r[1] for r in runs]
    map_v, rho, acc = _fig10_maps(quick, Hs, out, log)
    dims = ("config", "H")
    ds = xr.Dataset({
        "error": (dims, err, {"units": "1", "long_name": "max |rail deflection error| / max "
                              "|monolithic| at t = 0.2 s (inf: diverged)"}),
        "run_verdict": (dims, run_v.astype(np.int8), {"flag_values": "1 stable, -1 unstable "
                        "(diverged, contact opened, growing contact-force swing, coupling "
                        "residual or power created at the cut), 0 unknown"}),
        "contact_opened_fraction": (dims, np.array([r[2] for r in runs]), {"units": "1"}),
        "swing_growth": (dims, np.array([r[3] for r in runs]), {"units": "1", "long_name":
                         "peak |F - F0| over the 2nd half / over the 2nd quarter of the run"}),
        "map_verdict": (dims, map_v.astype(np.int8),
                        {"flag_values": "1 stable, -1 unstable, 0 undetermined, 2 no growth found "
                         "but predicted error above the bound (not stable)"}),
        "map_predicted_error": (dims, acc, {"units": "1", "long_name": "the map's predicted "
                                "error (railcosim.runs.stability.window_error; -1: unknown)"}),
        "map_spectral_radius": (dims, rho, {"long_name": "worst over the bay (-1: unknown)"})},
        coords={"config": labels, "H": ("H", np.array(Hs), {"units": "s"})})
    with written(out / "fig10.nc", overwrite=True) as tmp:
        ds.to_netcdf(tmp)
    fig, ax = _figure(1, 2)
    rows = {0: 0, 1: 0}  # curves with markers so far, per panel
    for k, lab in enumerate(labels):
        col = 0 if lab.startswith("J") else 1
        a = ax[0, col]
        e = np.where(np.isfinite(err[k]) & (err[k] <= 1), err[k], np.nan)
        line, = a.loglog(Hs, e, "o-" if "exchange" not in lab else "s:", label=lab)
        unstable = run_v[k] == -1
        if unstable.any():  # the runs the criterion calls unstable: open markers
            a.loglog(np.array(Hs)[unstable], np.where(unstable, e, np.nan)[unstable], "o",
                     mfc="white", color=line.get_color(), ms=8)
        bad = ~np.isfinite(err[k]) | (err[k] > 1)
        if bad.any():  # its own row above 1, in its colour, joined to its last good point
            y = 1.5 * 1.35 ** rows[col]
            rows[col] += 1
            hb = np.array(Hs)[bad]
            a.loglog(hb, np.full(hb.size, y), "x", color=line.get_color(), ms=9, mew=2)
            good = np.flatnonzero(~bad & (np.array(Hs) < hb[0]))
            if good.size:
                a.loglog([Hs[good[-1]], hb[0]], [err[k][good[-1]], y], ":",
                         color=line.get_color())
    for a, t in zip(ax[0], ("Jacobi", "Gauss-Seidel"), strict=False):
        a.axhline(1.0, color="0.5", lw=0.8)
        a.set(title=t,
              xlabel="H (s)", ylabel="max error / max deflection")
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=7)
    fig.suptitle("Rail deflection error at t = 0.2 s against the macro step\nopen marker: "
                 "unstable run (contact opened, growing swing, residual or energy); x above the "
                 "line at 1, in the curve's colour: error > 1 or diverged")
    _save(fig, out / "fig10.png", quick)
    text = conclusions(labels, np.array(Hs), err, run_v == -1)
    text += ("\n## The stability map against the runs\n\n"
             + table(labels, Hs, map_v, rho, run_v, why, err)
             + "\n## The map's predicted error against the runs' error\n\n"
             + predicted(labels, Hs, map_v, acc, run_v, err))
    with written(out / "conclusions.md", overwrite=True) as tmp:
        tmp.write_text(text)
    rows = [f"fig10 {lab}: " + " ".join(("div" if not np.isfinite(e) else f"{e:.1e}")
                                        + ("U" if v == -1 else "") for e, v in zip(
                                            err[k], run_v[k], strict=True))
            for k, lab in enumerate(labels)]
    return ["fig10 H = " + " ".join(f"{h:.0e}" for h in Hs) + " (U: unstable run)"] + rows + [
        f"wrote {out / 'fig10.png'}, {out / 'fig10.nc'}, {out / 'conclusions.md'}"]


def fig11(out: Path, quick: bool, log: Log) -> list[str]:
    H = 1e-4
    jobs = [Job("monolithic", _base(quick))] + [
        Job(_tag("rail_sleeper", c, "jacobi", H),
            _base(quick) + _cosim("rail_sleeper", c, "jacobi", H))
        for c in ("X-X", "X-T")]
    res = run_jobs(jobs, out, log)
    ref = res["monolithic"][0]
    x, mono_r = _snapshot(ref)
    _, mono_s = _snapshot(ref, "sleeper_deflection")
    fig, ax = _figure(1, 2)
    lines = []
    for a, c in zip(ax[0], ("X-X", "X-T"), strict=False):
        name = _tag("rail_sleeper", c, "jacobi", H)
        path = res[name][0]
        _, w = _snapshot(path)
        _, sl = _snapshot(path, "sleeper_deflection")
        if w is None:
            lines.append(f"fig11 {name}: {res[name][1]}")
            continue
        xs = x[:: len(x) // (len(sl) - 1)]
        a.plot(x, (w - mono_r) * 1e6, label="R-S1 rail")
        a.plot(xs, (sl - mono_s) * 1e6, "o-", ms=3, label="S-S2 sleepers")
        er = np.max(np.abs(w - mono_r)) / np.max(np.abs(mono_r))
        es = np.max(np.abs(sl - mono_s)) / np.max(np.abs(mono_s))
        lines.append(f"fig11 {name}: rail error {er:.3e}, sleeper error {es:.3e} (relative to max)")
        a.set(title=f"R/S split, Jacobi, {c}, H = {H:g} s, t = 0.2 s", xlabel="x (m)",
              ylabel="deflection error (um)", xlim=(14, 34))
        a.legend()
    _save(fig, out / "fig11.png", quick)
    return lines + [f"wrote {out / 'fig11.png'}"]


ABNORMAL = 0.05  # an error above 5 % of the deflection: the "abnormal amplification" of Fig. 8
CRITERION = ("Unstable: the run diverged, its wheel/rail contact opened in a macro step, its "
             "contact-force swing grew (over the second half above 1.5x its peak over the second "
             "quarter, and above 5 % of the static wheel load), its coupling residual grew (above "
             "2x and 5 % of the static value) or the power created at the cut grew (above 4x and "
             "10 % of the cut's static strain energy; `railcosim.runs.watch.verdict`)")


def conclusions(labels: list[str], Hs: np.ndarray, err: np.ndarray, unstable: np.ndarray) -> str:
    """The paper's conclusions (§5, 1–4) checked on the Fig. 10 errors and the runs' verdicts
    (``unstable``: (config, H) booleans); markdown table."""
    row = {lab: err[k] for k, lab in enumerate(labels)}
    bad = {lab: unstable[k] for k, lab in enumerate(labels)}

    def max_stable(lab: str) -> float:
        n = int(np.argmax(bad[lab])) if bad[lab].any() else len(Hs)
        return float(Hs[n - 1]) if n else 0.0

    def fmt(v: float) -> str:
        return "diverged" if not np.isfinite(v) else f"{v:.1e}"

    paper = [lab for lab in labels if "exchange" not in lab]
    n_j = sum(int(bad[lab].sum()) for lab in paper if lab.startswith("J "))
    n_gs = sum(int(bad[lab].sum()) for lab in paper if lab.startswith("GS "))
    abn = {lab: ~np.isfinite(v) | (v > ABNORMAL) for lab, v in row.items()}
    a_j = sum(int(abn[lab].sum()) for lab in paper if lab.startswith("J "))
    a_gs = sum(int(abn[lab].sum()) for lab in paper if lab.startswith("GS "))
    h0 = f"{Hs[0]:.0e} s"
    pairs = [(f"{sch} {sp}", row[f"{sch} {sp} X-X"][0], row[f"{sch} {sp} X-T"][0])
             for sch in ("J", "GS") for sp in ("W/R", "R/S")]
    xt_better = all(b < a for _, a, b in pairs)
    xt_less_stable = all(max_stable(f"{sch} {sp} X-T") <= max_stable(f"{sch} {sp} X-X")
                         for sch in ("J", "GS") for sp in ("W/R", "R/S"))
    wr_pairs = [(f"{sch} {c}", row[f"{sch} W/R {c}"][0], row[f"{sch} R/S {c}"][0])
                for sch in ("J", "GS") for c in ("X-X", "X-T")]
    wr_better = all(a < b for _, a, b in wr_pairs)
    wr_only_unstable = [f"{sch} {c} H = {h:.0e}" for sch in ("J", "GS") for c in ("X-X", "X-T")
                        for h, bw, br in zip(Hs, bad[f"{sch} W/R {c}"], bad[f"{sch} R/S {c}"],
                                             strict=True)
                        if bw and not br]
    growth = {lab: (v[-1] if np.isfinite(v[-1]) else np.inf) / v[0] for lab, v in row.items()}
    rows = [
        ("1. Gauss–Seidel gives more stable results than Jacobi",
         f"(config, H) pairs over H = {Hs[0]:.0e}..{Hs[-1]:.0e} s with an error above "
         f"{ABNORMAL:.0%} or diverged: Jacobi {a_j}, Gauss–Seidel {a_gs}; unstable: Jacobi {n_j}, "
         f"Gauss–Seidel {n_gs}; largest stable H, W/R X–T: J "
         f"{max_stable('J W/R X-T'):.0e} s, GS {max_stable('GS W/R X-T'):.0e} s",
         "yes" if a_gs < a_j and n_gs <= n_j else ("partly" if a_gs < a_j or n_gs < n_j else "no")),
        ("2. X–T more accurate than X–X, but with more oscillations and sometimes unstable",
         f"error at H = {h0}: " + "; ".join(f"{n}: X–X {fmt(a)}, X–T {fmt(b)}" for n, a, b in pairs)
         + f"; largest stable H J W/R: X–X {max_stable('J W/R X-X'):.0e} s, X–T "
         f"{max_stable('J W/R X-T'):.0e} s",
         "yes" if xt_better and xt_less_stable else ("accuracy only" if xt_better else "no")),
        ("3. R/S split less accurate than W/R; W/R sometimes unstable where R/S is not",
         f"error at H = {h0}: "
         + "; ".join(f"{n}: W/R {fmt(a)}, R/S {fmt(b)}" for n, a, b in wr_pairs)
         + "; W/R unstable where R/S is stable: " + (", ".join(wr_only_unstable) or "never"),
         "yes" if wr_better and wr_only_unstable else ("accuracy only" if wr_better else "no")),
        ("4. The error grows with the macro step, whatever the configuration",
         "error(H max) / error(H min): " + ", ".join(
             f"{lab} {'diverged' if not np.isfinite(g) else f'{g:.0f}x'}"
             for lab, g in growth.items()),
         "yes" if all(g > 1 for g in growth.values()) else "no"),
    ]
    out = ["| paper's conclusion (§5) | measured here | shown |", "|---|---|---|"]
    out += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    out.append(f"\n{CRITERION}. Largest stable H: the largest H of the sweep whose run and every "
               "smaller H's are stable. Conclusion 5 (soft soil less accurate) is checked by "
               "`railcosim reproduce fig12`.")
    out.append("\nData: " + json.dumps({lab: [None if not np.isfinite(v) else v for v in err[k]]
                                        for k, lab in enumerate(labels)}))
    return "\n".join(out) + "\n"


# -- §4.2: soil ----------------------------------------------------------------------------
SOILS = ("soft", "medium", "stiff")


def _soil_jobs(vehicle: str, methods: tuple[str, ...], quick: bool, fine: bool) -> list[Job]:
    """Runs of the shipped soil cases; resolution: far-field element size 0.95 m (default,
    about 107k DOFs), 0.6 m (``fine``), 2.5 m and 0.2 s simulated (``quick``)."""
    h = 2.5 if quick else (0.6 if fine else 0.95)
    from .model.soil import SOIL_PRESETS
    jobs = []
    for soil in SOILS:
        cs = SOIL_PRESETS[soil].shear_wave_speed
        res = (f"foundation.target_frequency={cs / (6 * h):.4g}",) + (
            ("solver.t_end=0.2", "solver.dt=1e-5") if quick else ())
        for m in methods:
            jobs.append(Job(f"{vehicle}_{soil}_{m}", res, f"paper/{vehicle}_{soil}_{m}.toml"))
    return jobs


def _series(path: str, var: str, index: int = 0):
    import xarray as xr
    with xr.open_dataset(path) as ds:
        if var not in ds:
            return None, None
        return ds["time"].values, ds[var].values[:, index]


def _soil_figure(out: Path, res: dict, names: list[list[str]], var: str, scale: float,
                 ylabel: str, title: str, png: str, quick: bool) -> list[str]:
    """One panel per soil; the last name of each row is the reference of the differences."""
    fig, ax = _figure(1, len(names), size=(5.5 * len(names) / 3 + 5, 4))
    lines = []
    for a, row in zip(ax[0], names, strict=False):
        ref_t, ref = _series(res[row[-1]][0], var)
        for name in row:
            t, y = _series(res[name][0], var)
            if y is None:
                continue
            a.plot(t, y * scale, label=name.split("_", 2)[-1].replace("_", "-"))
            if name != row[-1] and ref is not None:
                n = min(len(y), len(ref))
                diff = np.max(np.abs(y[:n] - ref[:n]))
                lines.append(f"{png[:-4]} {name}: max |difference| to {row[-1]} = "
                             f"{diff * scale:.4g} ({ylabel.split('(')[1].split(',')[0]}), "
                             f"{diff / np.max(np.abs(ref[:n])):.3f} of its peak")
        a.set(title=row[0].split("_")[1] + f" soil ({row[0].split('_')[0]})", xlabel="time (s)",
              ylabel=ylabel)
        a.invert_yaxis()
        a.legend()
    fig.suptitle(title)
    _save(fig, out / png, quick)
    return lines + [f"wrote {out / png}"]


def fig12(out: Path, quick: bool, log: Log, fine: bool = False) -> list[str]:
    res = run_jobs(_soil_jobs("wheel", ("J", "GS", "two_step"), quick, fine), out, log, workers=1)
    names = [[f"wheel_{s}_{m}" for m in ("J", "GS", "two_step")] for s in SOILS]
    lines = _soil_figure(out, res, names, "soil_displacement", 1e6,
                         "soil displacement (um, + down)",
                         "Soil surface under sleeper 20: Jacobi, Gauss-Seidel, two-step",
                         "fig12.png", quick)
    return lines + [f"  {n}: {st}" for n, (_, st) in res.items() if "diverged" in st]


EQUIVALENT = "solver.two_step_foundation='equivalent'"


def _vehicle_jobs(quick: bool, log: Log, out: Path, fine: bool, equivalent: bool = False) -> dict:
    """GS and two-step runs of both vehicles; with ``equivalent`` also the two-step model on the
    equivalent (spring–dashpot) foundation (``*_two_step_eq``)."""
    jobs = []
    for vehicle in ("wheel", "halfcar"):
        jobs += _soil_jobs(vehicle, ("GS", "two_step"), quick, fine)
        if equivalent:
            jobs += [Job(j.name + "_eq", (*j.overrides, EQUIVALENT), j.case)
                     for j in _soil_jobs(vehicle, ("two_step",), quick, fine)]
    jobs.sort(key=lambda j: SOILS.index(j.name.split("_")[1]))  # consecutive runs share a mesh
    return run_jobs(jobs, out, log, workers=1)


def fig13(out: Path, quick: bool, log: Log, fine: bool = False) -> list[str]:
    res = _vehicle_jobs(quick, log, out, fine)
    names = [[f"{v}_{s}_{m}" for v in ("wheel", "halfcar") for m in ("GS", "two_step")]
             for s in SOILS]
    return _soil_figure(out, res, [r[:2] for r in names], "soil_displacement", 1e6,
                        "soil displacement (um, + down)", "Wheel: GS vs two-step", "fig13a.png",
                        quick) + \
        _soil_figure(out, res, [r[2:] for r in names], "soil_displacement", 1e6,
                     "soil displacement (um, + down)", "Half-car: GS vs two-step", "fig13b.png",
                     quick)


def fig14(out: Path, quick: bool, log: Log, fine: bool = False) -> list[str]:
    """Wheel motion: the two-step model on the rigid and on the equivalent foundation against
    the Gauss–Seidel co-simulation (the reference of the differences)."""
    res = _vehicle_jobs(quick, log, out, fine, equivalent=True)
    methods = ("two_step", "two_step_eq", "GS")
    label = "wheel displacement (mm, + down)"
    return [line for v, title, png in (
        ("wheel", "Wheel motion: single wheel", "fig14a.png"),
        ("halfcar", "Wheel motion: half-car (front wheel)", "fig14b.png"))
        for line in _soil_figure(out, res, [[f"{v}_{s}_{m}" for m in methods] for s in SOILS],
                                 "wheel_displacement", 1e3, label, title, png, quick)]


def beyond(out: Path, quick: bool, log: Log) -> list[str]:
    """The figures beyond the paper (:mod:`railcosim.beyond`, which builds on this module)."""
    from .beyond import beyond
    return beyond(out, quick, log)


FIGURES = {"fig8": fig8, "fig9": fig9, "fig10": fig10, "fig11": fig11, "fig12": fig12,
           "fig13": fig13, "fig14": fig14, "beyond": beyond}
SOIL_FIGURES = ("fig12", "fig13", "fig14")


def reproduce_figure(name: str, out: Path, quick: bool = False, log: Log = print,
                     fine: bool = False) -> list[str]:
    """Run (or reuse) the runs of figure ``name`` under ``out/<name>`` and draw it."""
    out = Path(out) / (name if name not in SOIL_FIGURES else "soil")
    out.mkdir(parents=True, exist_ok=True)
    if name in SOIL_FIGURES:
        return FIGURES[name](out, quick, log, fine)
    return FIGURES[name](out, quick, log)
