"""Quick-look figures of result files (matplotlib Agg, no pyplot state).

Variables used when present (written by the solvers, all SI):
``contact_force(time, contact)`` [N], ``wheel_displacement(time, contact)`` [m],
``vehicle_displacement(time, vehicle_dof)``, ``sleeper_displacement(time, sleeper)`` [m],
``soil_displacement(time, probe)`` [m], ``rail_deflection(snapshot_time, x)`` [m].
Displacements are positive downward and drawn downward (inverted y axis).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from railcosim.io.results import OutputError, opened_result, written

_SCALE = {
    ("N", "kN"): 1e-3, ("kN", "kN"): 1.0,
    ("m", "mm"): 1e3, ("mm", "mm"): 1.0,
    ("m", "µm"): 1e6, ("mm", "µm"): 1e3, ("µm", "µm"): 1.0,
}
_MAX_LINES = 6

# name, display unit, y label, drawn downward
_HISTORY_PANELS = (
    ("contact_force", "kN", "contact force", False),
    ("wheel_displacement", "mm", "wheel displacement", True),
    ("vehicle_displacement", "mm", "vehicle displacement", True),
    ("sleeper_displacement", "mm", "sleeper displacement", True),
    ("soil_displacement", "µm", "soil displacement", True),
)


def _scaled(da: xr.DataArray, target: str) -> tuple[np.ndarray, str]:
    """Values in ``target`` units if convertible, else in their own units."""
    units = da.attrs.get("units", "")
    factor = _SCALE.get((units, target))
    if factor is None:
        return np.asarray(da.values, dtype=float), units or "?"
    return np.asarray(da.values, dtype=float) * factor, target


def _pick(n: int) -> np.ndarray:
    """At most _MAX_LINES evenly spaced indices of n, including the last."""
    return np.unique(np.linspace(0, n - 1, min(n, _MAX_LINES)).round().astype(int))


def _has_data(ds: xr.Dataset, name: str) -> bool:
    return name in ds.variables and ds[name].size > 0


def _label_axis(ax, label: str, units: str, downward: bool) -> None:
    if downward:
        ax.set_ylabel(f"{label}\n({units}, + down)")
        ax.invert_yaxis()
    else:
        ax.set_ylabel(f"{label}\n({units}, + compression)" if "force" in label else f"{label}\n({units})")
    ax.grid(True, alpha=0.3)


def _plot_history(ax, ds: xr.Dataset, name: str, target: str, label: str, downward: bool) -> None:
    """Lines of ``name(time, item)`` (or ``name(time)``) vs time."""
    da = ds[name]
    values, units = _scaled(da, target)
    t = ds["time"].values
    if da.ndim == 1:
        ax.plot(t, values)
    else:
        dim = da.dims[1]
        items = ds[dim].values if dim in ds.coords else np.arange(da.shape[1])
        for i in _pick(da.shape[1]):
            ax.plot(t, values[:, i], label=f"{dim} {items[i]}")
        ax.legend(fontsize="small", loc="best")
    ax.set_xlabel("time (s)")
    _label_axis(ax, label, units, downward)


def _plot_snapshots(ax, ds: xr.Dataset) -> None:
    """Rail deflection along x at up to _MAX_LINES snapshot times."""
    values, units = _scaled(ds["rail_deflection"], "mm")
    times = ds["snapshot_time"].values
    for k in _pick(len(times)):
        ax.plot(ds["x"].values, values[k], label=f"t = {times[k]:.4g} s")
    ax.legend(fontsize="small", loc="best")
    ax.set_xlabel("x (m)")
    _label_axis(ax, "rail deflection", units, True)


def _title(ds: xr.Dataset, fallback: str) -> str:
    status = ds.attrs.get("status", "?")
    until = ds.attrs.get("completed_until", np.nan)
    title = f"{ds.attrs.get('title', fallback)} — status: {status}, until {until:.4g} s"
    message = ds.attrs.get("status_message", "")
    return f"{title}\n{message[:120]}" if message else title


def save_figure(fig: Figure, out_png, overwrite: bool = False) -> Path:
    """Write ``fig`` to ``out_png`` atomically (:func:`~railcosim.io.results.written`); an
    existing file is an :class:`~railcosim.io.results.OutputError` unless ``overwrite``."""
    out_png = Path(out_png)
    if out_png.exists() and not overwrite:
        raise OutputError(f"{out_png} exists; use --overwrite to replace it")
    out_png.parent.mkdir(parents=True, exist_ok=True)
    with written(out_png, overwrite) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    return out_png


def _fallback_name(ds_or_path) -> str:
    return Path(ds_or_path).name if not isinstance(ds_or_path, xr.Dataset) else "result"


def plot_result(ds_or_path, out_png, overwrite: bool = False) -> Path:
    """Overview figure: one panel per available history, plus rail deflection snapshots."""
    with opened_result(ds_or_path) as ds:
        panels = [p for p in _HISTORY_PANELS if _has_data(ds, p[0])]
        with_snapshots = _has_data(ds, "rail_deflection")
        n = max(1, len(panels) + with_snapshots)
        fig = Figure(figsize=(9, 2.6 * n + 0.6), layout="constrained")
        axes = np.atleast_1d(fig.subplots(n, 1, squeeze=False)[:, 0])
        for ax, (name, target, label, downward) in zip(axes, panels):
            _plot_history(ax, ds, name, target, label, downward)
        if with_snapshots:
            _plot_snapshots(axes[len(panels)], ds)
        if not panels and not with_snapshots:
            axes[0].text(0.5, 0.5, "no data written yet", ha="center", va="center",
                         transform=axes[0].transAxes)
            axes[0].set_axis_off()
        fig.suptitle(_title(ds, _fallback_name(ds_or_path)))
        return save_figure(fig, out_png, overwrite)


def plot_soil_probes(ds_or_path, out_png, overwrite: bool = False) -> Path | None:
    """``soil_displacement(time, probe)`` vs time, one panel per probe; None if absent."""
    with opened_result(ds_or_path) as ds:
        if not _has_data(ds, "soil_displacement"):
            return None
        da = ds["soil_displacement"]
        values, units = _scaled(da, "µm")
        values = values.reshape(len(ds["time"]), -1)
        probes = ds["probe"].values if "probe" in ds.coords else np.arange(values.shape[1])
        n = values.shape[1]
        fig = Figure(figsize=(9, 1.8 * n + 0.8), layout="constrained")
        axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
        for i, ax in enumerate(axes):
            ax.plot(ds["time"].values, values[:, i])
            _label_axis(ax, f"probe {probes[i]}", units, True)
        axes[-1].set_xlabel("time (s)")
        fig.suptitle(_title(ds, _fallback_name(ds_or_path)))
        return save_figure(fig, out_png, overwrite)
