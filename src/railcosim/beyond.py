"""``railcosim reproduce beyond``: the coupling beyond the paper (issue 10), PNG + netCDF.

* (a) ``beyond_a.png`` — W/R X–T Jacobi ``held`` at H = 1e-4 s (the paper's unstable Fig. 8
  case): error with extrapolation 0, 1, 2 and with IQN-ILS iterations, and their mean passes
  per macro step;
* (b) ``beyond_b.png`` — error against H for extrapolation orders 0, 1, 2 and IQN-ILS
  iterations, Jacobi X–T ``held``, W/R and R/S splits;
* (c) ``beyond_c.png`` — adaptive macro step (Gauss–Seidel W/R X–T ``held``, extrapolation 1,
  ``rtol`` swept, :mod:`railcosim.cosim.adaptive`) against fixed H: macro steps needed for an
  error; and the adaptive runs' error and steps against ``rtol``;
* (d) ``beyond_d.png`` — the soft-soil Fig. 12 case on a small mesh (:data:`SOIL_SMALL`:
  21 sleepers, soil radius 12 m, about 12k DOFs, 0.1 s, Newmark everywhere at dt = 1e-4 s,
  H = 1e-3 s): Jacobi and Gauss–Seidel, explicit and with IQN-ILS, against the two-step
  model and the monolithic vehicle/track/soil solution (:mod:`railcosim.reference.monolithic_soil`);
* (e) ``beyond_map.png`` / ``beyond_map.nc`` — the stability map of the default case,
  extrapolation orders 0, 1, 2 (:mod:`railcosim.runs.stability`).

Errors: max |rail deflection - monolithic| / max |monolithic| at t = 0.2 s (as Fig. 10);
soil: max |probe displacement - reference| / max |reference| over the run.  Every number drawn
is in ``beyond.nc`` (written to a temporary name, then renamed).  The runs go through the job
runner of :mod:`railcosim.reproduce` (reused when done).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .io.results import written
from .mapcheck import run_verdicts
from .reproduce import WATCHED, Job, Log, _base, _cosim, _error, _figure, _save, run_jobs

VARIANTS = {"extrapolation 0": (), "extrapolation 1": ("cosim.extrapolation=1",),
            "extrapolation 2": ("cosim.extrapolation=2",),
            "IQN-ILS": ("cosim.iterations.max=30", "cosim.iterations.acceleration='iqn-ils'")}
SOIL_SMALL = ("track.n_sleepers=21", "motion.reference_time=0", "motion.reference_position=2.0",
              "output.snapshot_times=[]", "output.dt=1e-3", "foundation.radius=12",
              "foundation.target_frequency=4", "foundation.hht_alpha=0",
              "foundation.probes=[{name='mid', x=6.3}]", "cosim.macro_step=1e-3")
SOIL_METHODS = {"J": ("J", ()), "GS": ("GS", ()), "J IQN-ILS": ("J", VARIANTS["IQN-ILS"]),
                "GS IQN-ILS": ("GS", VARIANTS["IQN-ILS"]), "two-step": ("two_step", ())}


@dataclass(frozen=True)
class Setup:
    """What ``beyond`` runs (:func:`setup`; tests shrink it)."""

    quick: bool
    H_b: tuple[float, ...]       # (b) macro steps
    H_c: tuple[float, ...]       # (c) fixed macro steps
    rtol: tuple[float, ...]      # (c) adaptive tolerances
    soil_t_end: float = 0.1      # (d)
    soil_dt: float = 1e-4        # (d) every step of the track, the soil and the reference
    map_H: tuple[float, ...] = ()
    map_positions: int = 4
    map_orders: tuple[int, ...] = (0, 1, 2)
    t_end: float = 0.2           # rigid-foundation runs; their error is that of the snapshot then

    def base(self) -> tuple[str, ...]:
        """Overrides of every rigid-foundation run."""
        return _base(self.quick) + (f"solver.t_end={self.t_end}",
                                    f"output.snapshot_times=[{self.t_end}]")

    def error(self, ref: str, path: str) -> float:
        return _error(ref, path, t=self.t_end)


def setup(quick: bool) -> Setup:
    lo = 1e-5 if quick else 1e-6
    Hs = tuple(h for h in (1e-6, 2e-6, 5e-6, 1e-5, 2e-5, 5e-5, 1e-4, 2e-4, 5e-4, 1e-3) if h >= lo)
    return Setup(quick, Hs, tuple(h for h in (5e-6, 1e-5, 2e-5, 5e-5, 1e-4, 2e-4) if h >= lo),
                 (1e-2, 3e-3, 1e-3, 3e-4, 1e-4),
                 map_H=tuple(np.geomspace(lo, 1e-3, 7 if quick else 30)))


def _jxt(s: Setup, split: str, H: float, more=()) -> tuple:
    return s.base() + _cosim(split, "X-T", "jacobi", H) + tuple(more)


def _key(label: str) -> str:
    """A file-name part of a label (``extrapolation 1`` -> ``extrapolation1``)."""
    return label.replace(" ", "")


def _mean_iterations(path: str) -> float:
    import xarray as xr
    with xr.open_dataset(path) as ds:
        return float(ds["coupling_iterations"].values[1:].mean()) if (
            "coupling_iterations" in ds) else 1.0


def part_a(s: Setup, out: Path, log: Log) -> tuple[dict, list[str]]:
    H = 1e-4
    jobs = [Job("monolithic", s.base())] + [
        Job(f"a_{_key(k)}", _jxt(s, "wheel_rail", H, v), needs=WATCHED)
        for k, v in VARIANTS.items()]
    res = run_jobs(jobs, out, log)
    names = list(VARIANTS)
    paths = [res[f"a_{_key(k)}"][0] for k in names]
    err = np.array([s.error(res["monolithic"][0], p) for p in paths])
    its = np.array([_mean_iterations(p) for p in paths])
    verdict, why, _, _ = run_verdicts(paths)
    fig, ax = _figure(1, 1, size=(7, 4))
    a = ax[0, 0]
    a.bar(names, np.where(np.isfinite(err), err, np.nan),
          color=["firebrick" if v == -1 else "seagreen" for v in verdict])
    for i, (e, n) in enumerate(zip(err, its, strict=True)):
        if np.isfinite(e):
            a.text(i, e, f"{e:.1e}\n{n:.2f} passes", ha="center", va="bottom", fontsize=8)
        else:
            a.text(i, 0.5, "diverged", ha="center", transform=a.get_xaxis_transform())
    top = float(np.max(err[np.isfinite(err)], initial=0.1))
    a.set(yscale="log", ylabel="max error / max deflection", ylim=(None, 10 * top),
          title=f"W/R X-T Jacobi 'held', H = {H:g} s (red: unstable run)")
    _save(fig, out / "beyond_a.png", s.quick)
    lines = [f"beyond (a) {k}: error {e:.3e}, {n:.2f} passes per macro step, "
             f"{'unstable: ' + w if v == -1 else 'stable'}"
             for k, e, n, v, w in zip(names, err, its, verdict, why, strict=True)]
    return {"a_error": (("a_variant",), err), "a_passes": (("a_variant",), its),
            "a_verdict": (("a_variant",), verdict)}, lines


def part_b(s: Setup, out: Path, log: Log) -> tuple[dict, list[str]]:
    splits = ("wheel_rail", "rail_sleeper")
    jobs = [Job("monolithic", s.base())] + [
        Job(f"b_{sp}_{_key(k)}_H{H:.0e}", _jxt(s, sp, H, v), needs=WATCHED)
        for sp in splits for k, v in VARIANTS.items() for H in s.H_b]
    res = run_jobs(jobs, out, log)
    shape = (len(splits), len(VARIANTS), len(s.H_b))
    err, verdict = np.full(shape, np.nan), np.zeros(shape, int)
    fig, ax = _figure(1, 2)
    lines = []
    for i, sp in enumerate(splits):
        for j, k in enumerate(VARIANTS):
            paths = [res[f"b_{sp}_{_key(k)}_H{H:.0e}"][0] for H in s.H_b]
            err[i, j] = [s.error(res["monolithic"][0], p) for p in paths]
            verdict[i, j] = run_verdicts(paths)[0]
            e = np.where(np.isfinite(err[i, j]) & (err[i, j] <= 1), err[i, j], np.nan)
            line, = ax[0, i].loglog(s.H_b, e, "o-", label=k)
            bad = verdict[i, j] == -1
            ax[0, i].loglog(np.array(s.H_b)[bad], e[bad], "o", mfc="white",
                            color=line.get_color(), ms=8)
            lines.append(f"beyond (b) {sp} {k}: " + " ".join(
                ("div" if not np.isfinite(x) else f"{x:.1e}") + ("U" if v == -1 else "")
                for x, v in zip(err[i, j], verdict[i, j], strict=True)))
        ax[0, i].set(title=f"Jacobi X-T 'held', {sp.replace('_', '/')} split", xlabel="H (s)",
                     ylabel="max error / max deflection")
        ax[0, i].grid(True, which="both", alpha=0.3)
        ax[0, i].legend(fontsize=8)
    fig.suptitle("Error against H: extrapolation orders and iterations (open marker: unstable "
                 "run; missing: error > 1 or diverged)")
    _save(fig, out / "beyond_b.png", s.quick)
    dims = ("b_split", "b_variant", "b_H")
    return {"b_error": (dims, err), "b_verdict": (dims, verdict)}, [
        "beyond (b) H = " + " ".join(f"{h:.0e}" for h in s.H_b) + " (U: unstable)"] + lines


def _gs(s: Setup, H: float, more=()) -> tuple:
    return (s.base() + _cosim("wheel_rail", "X-T", "gauss_seidel", H)
            + ("cosim.extrapolation=1", "output.dt=1e-3") + tuple(more))


def part_c(s: Setup, out: Path, log: Log) -> tuple[dict, list[str]]:
    lo = 1e-5 if s.quick else 1e-6
    jobs = [Job("monolithic", s.base())] + [
        Job(f"c_fixed_H{H:.0e}", _gs(s, H), needs=WATCHED) for H in s.H_c] + [
        Job(f"c_adaptive_rtol{r:.0e}", _gs(s, lo, ("cosim.adaptive=true", f"cosim.rtol={r}",
                                                  f"cosim.H_min={lo}", "cosim.H_max=1e-3")),
            needs=(*WATCHED, "macro_steps_rejected")) for r in s.rtol]  # not from before it
    res = run_jobs(jobs, out, log)

    def measure(names):
        paths = [res[n][0] for n in names]
        from .io.results import open_result
        steps, rejected = [], []
        for p in paths:
            with open_result(p) as ds:
                steps.append(ds.attrs.get("watch_macro_steps", 0))
                rejected.append(int(ds.attrs.get("macro_steps_rejected", 0)))
        return (np.array([s.error(res["monolithic"][0], p) for p in paths]),
                np.array(steps, float), run_verdicts(paths)[0], np.array(rejected))

    e_f, n_f, v_f, _ = measure([f"c_fixed_H{H:.0e}" for H in s.H_c])
    e_a, n_a, v_a, rej = measure([f"c_adaptive_rtol{r:.0e}" for r in s.rtol])
    fig, ax = _figure(1, 2, size=(12, 4.5))
    a = ax[0, 0]
    a.loglog(n_f, e_f, "o-", label="fixed H")
    for h, n, e in zip(s.H_c, n_f, e_f, strict=True):
        a.annotate(f"{h:g} s", (n, e), fontsize=7, textcoords="offset points", xytext=(4, 4))
    a.loglog(n_a, e_a, "s--", label="adaptive (accepted steps)")
    a.loglog(n_a + rej, e_a, "^:", label="adaptive (accepted + rejected)")
    for r, n, e in zip(s.rtol, n_a, e_a, strict=True):
        a.annotate(f"rtol {r:g}", (n, e), fontsize=7, textcoords="offset points", xytext=(4, -10))
    a.set(xlabel=f"macro steps over {s.t_end:g} s", ylabel="max error / max deflection",
          title="adaptive vs fixed macro step")
    b = ax[0, 1]
    b.loglog(s.rtol, e_a, "s--", color="C1")
    b.set(xlabel="rtol", ylabel="max error / max deflection (squares)",
          title="adaptive: error and macro steps against the tolerance")
    b.twinx().loglog(s.rtol, n_a, "o:", color="C2")[0].axes.set_ylabel(
        "accepted macro steps (circles)")
    for x in (a, b):
        x.grid(True, which="both", alpha=0.3)
    a.legend(fontsize=8)
    fig.suptitle("GS W/R X-T 'held', extrapolation 1")
    _save(fig, out / "beyond_c.png", s.quick)
    lines = [f"beyond (c) fixed H = {h:.0e} s: {n:.0f} macro steps, error {e:.2e}"
             + (" (unstable)" if v == -1 else "")
             for h, n, e, v in zip(s.H_c, n_f, e_f, v_f, strict=True)]
    ok = np.isfinite(e_f) & (v_f == 1)
    order = np.argsort(e_f[ok])
    for r, n, e, v, nr in zip(s.rtol, n_a, e_a, v_a, rej, strict=True):
        inside = ok.sum() > 1 and np.min(e_f[ok]) <= e <= np.max(e_f[ok])  # no extrapolation
        same = (np.exp(np.interp(np.log(e), np.log(e_f[ok][order]), np.log(n_f[ok][order])))
                if inside else np.nan)
        lines.append(f"beyond (c) adaptive rtol = {r:g}: {n:.0f} macro steps (+{nr} rejected), "
                     f"error {e:.2e}"
                     f"{' (unstable)' if v == -1 else ''}; fixed H of equal error: "
                     f"{same:.0f} macro steps (interpolated)")
    return {"c_fixed_error": (("c_H",), e_f), "c_fixed_steps": (("c_H",), n_f),
            "c_adaptive_error": (("c_rtol",), e_a), "c_adaptive_steps": (("c_rtol",), n_a),
            "c_adaptive_rejected": (("c_rtol",), rej)}, lines


def _soil_reference(case, dt: float, t_end: float, every: int, path: Path) -> np.ndarray:
    """The monolithic vehicle/track/soil probe displacement every ``every`` steps (cached in
    ``path`` for the same case, dt and t_end)."""
    import json

    import xarray as xr

    from .model.soil import soil_model
    from .reference.monolithic_soil import run_track_soil
    key = json.dumps({"case": case.model_dump(mode="json"), "dt": dt, "t_end": t_end,
                      "every": every})
    if path.exists():
        with xr.open_dataset(path) as ds:
            if ds.attrs.get("key") == key:
                return ds["soil_displacement"].values
    model = soil_model(case.foundation.soil_params(), case.track.centred_sleeper_x)
    w = run_track_soil(case, model, case.soil_probes(), dt, t_end, every)["soil_displacement"]
    with written(path, overwrite=True) as tmp:
        xr.Dataset({"soil_displacement": (("time", "probe"), w)},
                   attrs={"key": key}).to_netcdf(tmp)
    return w


def part_d(s: Setup, out: Path, log: Log) -> tuple[dict, list[str]]:
    import xarray as xr

    from .io.case import load_case, shipped_case
    res_o = SOIL_SMALL + (f"solver.t_end={s.soil_t_end}", f"solver.dt={s.soil_dt}",
                          f"foundation.dt={s.soil_dt}")
    jobs = [Job(f"d_{_key(k)}", res_o + more, f"paper/wheel_soft_{m}.toml")
            for k, (m, more) in SOIL_METHODS.items()]
    res = run_jobs(jobs, out, log, workers=1)
    case = load_case(shipped_case(jobs[0].case), list(jobs[0].overrides))
    H = case.cosim.macro_step
    ref = _soil_reference(case, s.soil_dt, s.soil_t_end, int(round(H / s.soil_dt)),
                          out / "d_monolithic.nc")[:, 0]
    series = {}
    for k in SOIL_METHODS:
        with xr.open_dataset(res[f"d_{_key(k)}"][0]) as ds:
            series[k] = ds["soil_displacement"].values[:, 0]
            t = ds["time"].values
    n = min(len(ref), *(len(v) for v in series.values()))

    def diff(a, b):
        return float(np.max(np.abs(a[:n] - b[:n])) / np.max(np.abs(b[:n])))

    names = [k for k in SOIL_METHODS if k != "two-step"]
    d_mono = np.array([diff(series[k], ref) for k in [*names, "two-step"]])
    d_two = np.array([diff(series[k], series["two-step"]) for k in names])
    fig, ax = _figure(1, 2, size=(11, 4))
    ax[0, 0].plot(t[:n], ref[:n] * 1e6, "k-", lw=2, label="monolithic")
    for k in [*names, "two-step"]:
        ax[0, 0].plot(t[:n], series[k][:n] * 1e6, "--" if "IQN" in k else "-", label=k)
    ax[0, 0].set(xlabel="time (s)", ylabel="soil displacement, mid sleeper [µm, + down]",
                 title="soft soil, small mesh, H = 1e-3 s")
    ax[0, 0].invert_yaxis()
    ax[0, 0].legend(fontsize=8)
    x = np.arange(len(names))
    ax[0, 1].bar(x - 0.2, d_mono[:-1], 0.4, label="against the monolithic")
    ax[0, 1].bar(x + 0.2, d_two, 0.4, label="against the two-step model")
    ax[0, 1].axhline(d_mono[-1], color="k", lw=1, ls=":", label="two-step against the monolithic")
    ax[0, 1].set(xticks=x, xticklabels=names, ylabel="max |difference| / peak",
                 title="discrepancy of the co-simulations")
    ax[0, 1].legend(fontsize=8)
    _save(fig, out / "beyond_d.png", False)
    lines = [f"beyond (d) {k}: {dm:.3f} of the peak from the monolithic, {d2:.3f} from the "
             "two-step" for k, dm, d2 in zip(names, d_mono, d_two, strict=False)]
    lines.append(f"beyond (d) two-step: {d_mono[-1]:.3f} of the peak from the monolithic")
    return {"d_from_monolithic": (("d_method",), d_mono),
            "d_from_two_step": (("d_cosim",), d_two)}, lines


def part_e(s: Setup, out: Path, log: Log) -> tuple[dict, list[str]]:
    from .io.case import load_case
    from .mapcheck import mapped
    case = load_case(None, ["solver.dt=1e-5"] if s.quick else [])
    m = mapped(case, s.map_H, out, "beyond_map", log, orders=s.map_orders,
               positions=s.map_positions)
    lines = []
    for lab, v in zip(m["labels"], m["verdict"], strict=True):
        v = np.array(v)
        n = len(v) if (v == 1).all() else int(np.argmin(v == 1))
        lines.append(f"beyond (e) {lab}: largest stable H "
                     + (f"{s.map_H[n - 1]:.3g} s" if n else "none"))
    return {"e_verdict": (("e_config", "e_H"), np.array(m["verdict"])),
            "e_config": (("e_config",), m["labels"])}, lines


PARTS = (part_a, part_b, part_c, part_d, part_e)


def beyond(out: Path, quick: bool, log: Log, s: Setup | None = None) -> list[str]:
    """Every part (module docstring), its numbers in ``out/beyond.nc``."""
    import xarray as xr
    s = s or setup(quick)
    data, lines = {}, []
    for part in PARTS:
        d, text = part(s, out, log)
        data.update(d)
        lines += text
    coords = {"a_variant": list(VARIANTS), "b_split": ["W/R", "R/S"], "b_variant": list(VARIANTS),
              "b_H": np.array(s.H_b), "c_H": np.array(s.H_c), "c_rtol": np.array(s.rtol),
              "d_method": [k for k in SOIL_METHODS if k != "two-step"] + ["two-step"],
              "d_cosim": [k for k in SOIL_METHODS if k != "two-step"], "e_H": np.array(s.map_H)}
    ds = xr.Dataset(data, coords=coords, attrs={"quick": int(quick), "doc": __doc__})
    with written(out / "beyond.nc", overwrite=True) as tmp:
        ds.to_netcdf(tmp)
    return lines + [f"wrote {out}/beyond_a.png .. beyond_d.png, beyond_map.png, beyond.nc"]

