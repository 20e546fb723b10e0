"""Quick-look figures of result files (matplotlib Agg, no pyplot state).

Variables used when present (written by the solvers, all SI):
``contact_force(time, contact)`` [N], ``wheel_displacement(time, contact)`` [m],
``wheel_position(time, contact)`` [m], ``vehicle_displacement(time, vehicle_dof)`` [m, rad],
``sleeper_displacement(time, recorded_sleeper)`` [m],
``soil_displacement(time, probe)`` [m], ``rail_deflection(snapshot_time, x)`` [m].
Displacements are positive downward and drawn downward (inverted y axis).
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from railcosim.io.results import opened_result, refuse_existing, written

_SCALE = {
    ("N", "kN"): 1e-3, ("kN", "kN"): 1.0,
    ("m", "mm"): 1e3, ("mm", "mm"): 1.0,
    ("m", "µm"): 1e6, ("mm", "µm"): 1e3, ("µm", "µm"): 1.0,
    ("rad", "mrad"): 1e3,
}
_MAX_LINES = 6

# name, display unit, y label, drawn downward
_HISTORY_PANELS = (
    ("contact_force", "kN", "contact force", False),
    ("wheel_displacement", "mm", "wheel displacement", True),
    ("sleeper_displacement", "mm", "sleeper displacement", True),
    ("soil_displacement", "mm", "soil displacement", True),
)
_TITLE_WIDTH = 95  # characters per title line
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
    ax.ticklabel_format(axis="y", useOffset=False)  # 338.18 mm, not +3.381e2 and 0.075
    if downward:
        ax.set_ylabel(f"{label}\n({units}, + down)")
        ax.invert_yaxis()
    else:
        sense = ", + compression" if "force" in label else ""
        ax.set_ylabel(f"{label}\n({units}{sense})")
    ax.grid(True, alpha=0.3)


def _item_labels(ds: xr.Dataset, dim: str, n: int) -> list[str]:
    """Legend labels of the items of ``dim``: front / rear wheel, sleeper 16, probe names."""
    if dim == "contact":
        if n == 1:
            return ["wheel"]
        if n == 2:
            x = ds["wheel_position"].values[0] if "wheel_position" in ds else np.array([1, 0])
            return ["front wheel" if x[i] >= x[1 - i] else "rear wheel" for i in range(2)]
        return [f"wheel {i + 1}" for i in range(n)]
    items = ds[dim].values if dim in ds.coords else np.arange(n)
    noun = {"recorded_sleeper": "sleeper", "sleeper": "sleeper"}.get(dim, "")
    return [f"{noun} {v}".strip() for v in items]


def _plot_history(ax, ds: xr.Dataset, name: str, target: str, label: str, downward: bool) -> None:
    """Lines of ``name(time, item)`` (or ``name(time)``) vs time."""
    da = ds[name]
    values, units = _scaled(da, target)
    t = ds["time"].values
    if da.ndim == 1:
        ax.plot(t, values)
    else:
        labels = _item_labels(ds, da.dims[1], da.shape[1])
        for i in _pick(da.shape[1]):
            ax.plot(t, values[:, i], label=labels[i])
        if da.shape[1] > 1:
            ax.legend(fontsize="small", loc="best")
    ax.set_xlabel("time (s)")
    _label_axis(ax, label, units, downward)


def _vehicle_body_dofs(ds: xr.Dataset) -> list[int]:
    """Vehicle DOFs other than the wheels (car, bogie, pitch): each gets its own panel."""
    if not _has_data(ds, "vehicle_displacement"):
        return []
    labels = [str(v) for v in ds["vehicle_dof"].values]
    return [i for i, lab in enumerate(labels) if not lab.startswith("wheel")]


def _plot_vehicle_dof(ax, ds: xr.Dataset, i: int) -> None:
    """One vehicle DOF vs time: mm, or mrad for a rotation (pitch)."""
    label = str(ds["vehicle_dof"].values[i])
    rotation = "pitch" in label
    factor, units = (1e3, "mrad") if rotation else (1e3, "mm")
    ax.plot(ds["time"].values, np.asarray(ds["vehicle_displacement"].values[:, i]) * factor)
    ax.set_xlabel("time (s)")
    name = label.replace("_", " ")
    if rotation:
        ax.set_ylabel(f"{name}\n({units}, + nose down)")
        ax.grid(True, alpha=0.3)
    else:
        _label_axis(ax, f"{name} displacement", units, True)


def _sleeper_x(ds: xr.Dataset) -> np.ndarray:
    """Sleeper positions along the rail (m), from the case: ``k * track.sleeper_spacing``."""
    track = ds.attrs.get("case", {}).get("track", {}) if isinstance(ds.attrs.get("case"), dict) \
        else {}
    if "n_sleepers" not in track:
        return np.zeros(0)
    return np.arange(track["n_sleepers"]) * track["sleeper_spacing"]


def _plot_force_along(ax, ds: xr.Dataset) -> None:
    """Contact force against the wheel position, sleepers marked (dotted lines)."""
    force = np.asarray(ds["contact_force"].values, float) * 1e-3
    x = np.asarray(ds["wheel_position"].values, float)
    labels = _item_labels(ds, "contact", force.shape[1])
    for i in range(force.shape[1]):
        ax.plot(x[:, i], force[:, i], label=labels[i])
    finite = x[np.isfinite(x)]
    for xs in _sleeper_x(ds):
        if finite.size and finite.min() <= xs <= finite.max():
            ax.axvline(xs, color="0.6", lw=0.6, ls=":")
    ax.set_xlabel("wheel position along the rail (m); dotted: sleepers")
    if force.shape[1] > 1:
        ax.legend(fontsize="small", loc="best")
    _label_axis(ax, "contact force", "kN", False)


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
    """Case title, status and message, wrapped to fit the figure."""
    status = ds.attrs.get("status", "?")
    until = ds.attrs.get("completed_until", np.nan)
    lines = [f"{ds.attrs.get('title', fallback)} — status: {status}, until {until:.4g} s"]
    message = ds.attrs.get("status_message", "")
    if message:
        lines.append(message if len(message) <= 3 * _TITLE_WIDTH else message[:3 * _TITLE_WIDTH]
                     + " ...")
    return "\n".join(textwrap.fill(line, _TITLE_WIDTH) for line in lines)


def save_figure(fig: Figure, out_png, overwrite: bool = False) -> Path:
    """Write ``fig`` to ``out_png`` atomically (:func:`~railcosim.io.results.written`); an
    existing file is an :class:`~railcosim.io.results.OutputError` unless ``overwrite``."""
    out_png = Path(out_png)
    refuse_existing(out_png, overwrite)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    with written(out_png, overwrite) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    return out_png


def _fallback_name(ds_or_path) -> str:
    return Path(ds_or_path).name if not isinstance(ds_or_path, xr.Dataset) else "result"


def plot_result(ds_or_path, out_png, overwrite: bool = False) -> Path:
    """:func:`result_figure` of a result (path or dataset) written to ``out_png``."""
    with opened_result(ds_or_path) as ds:
        return save_figure(result_figure(ds, _fallback_name(ds_or_path)), out_png, overwrite)


def result_figure(ds: xr.Dataset, fallback_title: str = "result") -> Figure:
    """Overview figure: contact force against time and against the wheel position (sleepers
    marked), the wheels, one panel per other vehicle DOF (mm, mrad for the pitch), sleepers,
    soil, and the rail deflection snapshots."""
    panels = [(_plot_history, p) for p in _HISTORY_PANELS if _has_data(ds, p[0])]
    if _has_data(ds, "contact_force") and _has_data(ds, "wheel_position"):
        panels.insert(1, (_plot_force_along, ()))
    wheels = next((k for k, (_, p) in enumerate(panels) if p[:1] == ("wheel_displacement",)),
                  len(panels) - 1)
    panels[wheels + 1:wheels + 1] = [(_plot_vehicle_dof, (i,)) for i in _vehicle_body_dofs(ds)]
    if _has_data(ds, "rail_deflection"):
        panels.append((_plot_snapshots, ()))
    n = max(1, len(panels))
    fig = Figure(figsize=(9, 2.4 * n + 1.0), layout="constrained")
    axes = np.atleast_1d(fig.subplots(n, 1, squeeze=False)[:, 0])
    for ax, (draw, args) in zip(axes, panels, strict=False):
        draw(ax, ds, *args)
    if not panels:
        axes[0].text(0.5, 0.5, "no data written yet", ha="center", va="center",
                     transform=axes[0].transAxes)
        axes[0].set_axis_off()
    fig.suptitle(_title(ds, fallback_title), fontsize="medium")
    return fig


def plot_soil_probes(ds_or_path, out_png, overwrite: bool = False) -> Path | None:
    """``soil_displacement(time, probe)`` vs time, one panel per probe; None if absent."""
    with opened_result(ds_or_path) as ds:
        if not _has_data(ds, "soil_displacement"):
            return None
        da = ds["soil_displacement"]
        values, units = _scaled(da, "mm")
        values = values.reshape(len(ds["time"]), -1)
        probes = _item_labels(ds, "probe", values.shape[1])
        n = values.shape[1]
        fig = Figure(figsize=(9, 1.8 * n + 0.8), layout="constrained")
        axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
        for i, ax in enumerate(axes):
            ax.plot(ds["time"].values, values[:, i])
            _label_axis(ax, f"soil at {probes[i]}", units, True)
        axes[-1].set_xlabel("time (s)")
        fig.suptitle(_title(ds, _fallback_name(ds_or_path)), fontsize="medium")
        return save_figure(fig, out_png, overwrite)
