"""Error metrics of a result B against a reference result A.

Histories ``name(time[, item])`` are compared on A's time grid (B linearly
interpolated, restricted to the time span both cover) and on the common items
(``contact`` / ``sleeper`` labels). Snapshots are compared at the snapshot
times common to A and B (within ``time_tol``); along ``x`` B is interpolated
onto A's grid where the grids differ. Relative metrics are divided by max|A|
over the compared values.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from railcosim.io.plots import save_figure
from railcosim.io.results import opened_result

HISTORIES = ("contact_force", "wheel_displacement", "sleeper_displacement")
SNAPSHOTS = {"rail_deflection": "x", "sleeper_deflection": "sleeper"}
# case fields that make two results incomparable: the track geometry, where and how fast
# the vehicle runs, which vehicle, which foundation
INCOMPARABLE = ("track.n_sleepers", "track.sleeper_spacing", "motion.", "vehicle.type",
                "foundation.type")


def _flat(tree, prefix="") -> dict:
    """``{"a.b.c": leaf}`` of nested dicts (lists and scalars are leaves)."""
    if not isinstance(tree, dict):
        return {prefix: tree}
    out = {}
    for key, value in tree.items():
        out.update(_flat(value, f"{prefix}{key}." if isinstance(value, dict) else prefix + key))
    return out


def case_differences(a, b) -> list[tuple[str, object, object]]:
    """``(field, value in A, value in B)`` of the case fields (the ``case`` attribute) that
    differ, but the title; a field missing in one case is None there."""
    with opened_result(a) as da, opened_result(b) as db:
        fa, fb = _flat(da.attrs.get("case", {})), _flat(db.attrs.get("case", {}))
    return [(k, fa.get(k), fb.get(k)) for k in sorted((fa.keys() | fb.keys()) - {"title"})
            if fa.get(k) != fb.get(k)]


def incomparable(differences) -> list[str]:
    """The fields of :func:`case_differences` listed in :data:`INCOMPARABLE` (by prefix)."""
    return [k for k, _, _ in differences if k.startswith(INCOMPARABLE)]


def _metrics(ref: np.ndarray, err: np.ndarray) -> dict:
    """max/RMS of |err|, absolute and relative to max|ref|."""
    if err.size == 0:
        return dict.fromkeys(("max_abs", "rms_abs", "ref_max", "max_rel", "rms_rel"), np.nan)
    max_abs = float(np.max(np.abs(err)))
    rms_abs = float(np.sqrt(np.mean(err**2)))
    ref_max = float(np.max(np.abs(ref)))
    scale = ref_max if ref_max > 0 else np.nan
    return {"max_abs": max_abs, "rms_abs": rms_abs, "ref_max": ref_max,
            "max_rel": max_abs / scale, "rms_rel": rms_abs / scale}


def _common_items(a: xr.DataArray, b: xr.DataArray, dim: str):
    """(a, b) restricted to the labels of ``dim`` present in both."""
    if dim not in a.coords or dim not in b.coords:
        n = min(a.sizes[dim], b.sizes[dim])
        return a.isel({dim: slice(n)}), b.isel({dim: slice(n)})
    in_b = set(b[dim].values.tolist())
    common = [v for v in a[dim].values.tolist() if v in in_b]
    return a.sel({dim: common}), b.sel({dim: common})


def _interp_columns(x_new: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Linear interpolation of each column of ``y(x)`` at ``x_new``."""
    y = y.reshape(len(x), -1)
    out = np.column_stack([np.interp(x_new, x, y[:, j]) for j in range(y.shape[1])])
    return out.reshape(len(x_new), *y.shape[1:])


def aligned_history(a: xr.DataArray, b: xr.DataArray):
    """``(t, a_values, b_values, items)`` of histories on A's time grid and common items."""
    if a.ndim > 1:
        a, b = _common_items(a, b, a.dims[1])
        items = a[a.dims[1]].values if a.dims[1] in a.coords else np.arange(a.shape[1])
    else:
        items = np.array([""])
    ta, tb = a["time"].values, b["time"].values
    av = np.asarray(a.values, dtype=float).reshape(len(ta), -1)
    bv = np.asarray(b.values, dtype=float).reshape(len(tb), -1)
    if len(tb) == 0 or av.shape[1] == 0:
        return ta[:0], av[:0], av[:0], items
    keep = (ta >= tb[0]) & (ta <= tb[-1])
    if np.array_equal(ta, tb):
        return ta, av, bv, items
    return ta[keep], av[keep], _interp_columns(ta[keep], tb, bv), items


def aligned_snapshots(a: xr.DataArray, b: xr.DataArray, time_tol: float = 1e-6):
    """List of ``(t, coord, a_values, b_values)`` at the snapshot times common to A and B."""
    dim = a.dims[1]
    if dim == "x":
        xa, xb = a["x"].values, b["x"].values
        same_grid = np.array_equal(xa, xb)
        keep = (xa >= xb.min()) & (xa <= xb.max()) if len(xb) else np.zeros(len(xa), bool)
    else:
        a, b = _common_items(a, b, dim)
    coord = a[dim].values if dim in a.coords else np.arange(a.shape[1])
    tb = b["snapshot_time"].values
    pairs = []
    for i, t in enumerate(a["snapshot_time"].values):
        if len(tb) == 0:
            break
        j = int(np.argmin(np.abs(tb - t)))
        if abs(tb[j] - t) > time_tol:
            continue
        av = np.asarray(a.isel(snapshot_time=i).values, dtype=float)
        bv = np.asarray(b.isel(snapshot_time=j).values, dtype=float)
        if dim == "x" and not same_grid:
            pairs.append((float(t), coord[keep], av[keep], np.interp(xa[keep], xb, bv)))
        else:
            pairs.append((float(t), coord, av, bv))
    return pairs


def _label(obj, ds: xr.Dataset) -> str:
    return str(obj) if not isinstance(obj, xr.Dataset) else ds.attrs.get("title", "dataset")


def compare_results(a, b, time_tol: float = 1e-6) -> dict:
    """Error metrics of B against reference A (paths or datasets).

    Returns ``{"reference", "candidate", <history name>: {units, max_abs, rms_abs,
    ref_max, max_rel, rms_rel, t_start, t_end, n_times}, <snapshot name>: {units,
    snapshots: [{time, n_points, max_abs, ...}, ...]}}`` for the variables of
    :data:`HISTORIES` and :data:`SNAPSHOTS` present in both results.
    """
    with opened_result(a) as da, opened_result(b) as db:
        out: dict = {"reference": _label(a, da), "candidate": _label(b, db)}
        for name in HISTORIES:
            if name in da and name in db:
                t, av, bv, _ = aligned_history(da[name], db[name])
                out[name] = {"units": da[name].attrs.get("units", ""), **_metrics(av, bv - av),
                             "t_start": float(t[0]) if len(t) else np.nan,
                             "t_end": float(t[-1]) if len(t) else np.nan, "n_times": len(t)}
        for name in SNAPSHOTS:
            if name in da and name in db:
                rows = [{"time": t, "n_points": len(c), **_metrics(av, bv - av)}
                        for t, c, av, bv in aligned_snapshots(da[name], db[name], time_tol)]
                out[name] = {"units": da[name].attrs.get("units", ""), "snapshots": rows}
        return out


def _pct(x: float) -> str:
    return f"{100 * x:8.3f} %" if np.isfinite(x) else f"{'-':>10}"


def format_comparison(metrics: dict) -> str:
    """Compact terminal table of :func:`compare_results` output."""
    lines = [f"B = {metrics.get('candidate', '?')}  vs  reference A = "
             f"{metrics.get('reference', '?')}",
             f"{'quantity':<22}{'time [s]':>12}{'units':>7}{'max|err|':>12}{'rms err':>12}"
             f"{'max rel':>12}{'rms rel':>12}"]

    def row(name, when, units, m):
        lines.append(f"{name:<22}{when:>12}{units:>7}{m['max_abs']:12.4e}{m['rms_abs']:12.4e}"
                     f"{_pct(m['max_rel']):>12}{_pct(m['rms_rel']):>12}")

    for name, m in metrics.items():
        if not isinstance(m, dict):
            continue
        if "snapshots" in m:
            if not m["snapshots"]:
                lines.append(f"{name:<22}{'no common snapshot time':>30}")
            for s in m["snapshots"]:
                row(name, f"{s['time']:.6g}", m["units"], s)
        else:
            row(name, "history", m["units"], m)
    return "\n".join(lines)


def plot_comparison(a, b, out_png, labels=("A (reference)", "B"),
                    overwrite: bool = False) -> Path:
    """Overlay of A and B and error B - A: contact force, sleeper displacement, rail deflection."""
    with opened_result(a) as da, opened_result(b) as db:
        rows = []
        for name, scale, unit in (("contact_force", 1e-3, "kN"),
                                  ("sleeper_displacement", 1e3, "mm")):
            if name in da and name in db:
                t, av, bv, items = aligned_history(da[name], db[name])
                if len(t):
                    k = int(np.argmax(np.max(np.abs(av), axis=0)))  # most loaded item
                    rows.append((f"{name} [{items[k]}]", "time (s)", t, av[:, k] * scale,
                                 bv[:, k] * scale, unit))
        if "rail_deflection" in da and "rail_deflection" in db:
            pairs = aligned_snapshots(da["rail_deflection"], db["rail_deflection"])
            if pairs:
                t, x, av, bv = pairs[-1]
                rows.append((f"rail_deflection at t = {t:.4g} s", "x (m)", x, av * 1e3, bv * 1e3,
                             "mm"))
        fig = Figure(figsize=(11, 2.8 * max(1, len(rows)) + 0.6), layout="constrained")
        axes = fig.subplots(max(1, len(rows)), 2, squeeze=False)
        for (title, xlabel, x, av, bv, unit), (ax, ax_err) in zip(rows, axes, strict=False):
            ax.plot(x, av, label=labels[0])
            ax.plot(x, bv, "--", label=labels[1])
            ax.set(title=title, xlabel=xlabel, ylabel=f"({unit})")
            if unit == "mm":
                ax.set_ylabel("(mm, + down)")
                ax.invert_yaxis()
            ax.legend(fontsize="small")
            ax_err.plot(x, bv - av, color="C3")
            ax_err.set(title=f"error {labels[1]} - {labels[0]}", xlabel=xlabel, ylabel=f"({unit})")
            for axis in (ax, ax_err):
                axis.grid(True, alpha=0.3)
        if not rows:
            axes[0, 0].text(0.5, 0.5, "nothing to compare", ha="center", va="center",
                            transform=axes[0, 0].transAxes)
        return save_figure(fig, out_png, overwrite)
