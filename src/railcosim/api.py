"""The Python API: load a case, run it, read results.

Example
-------
>>> import railcosim
>>> case = railcosim.load_case("paper/wheel_rigid_cosim_WR_XT_GS",
...                            set={"solver.t_end": 0.01, "output.snapshot_times": []})
>>> ds = railcosim.simulate(case)                     # an in-memory xarray.Dataset
>>> float(ds.contact_force.max()) > 0
True
"""
from __future__ import annotations

import math
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path

import xarray as xr

from .io.case import Case, resolve_case
from .io.case import load_case as _load_case
from .io.results import open_result as _open_result

__all__ = ["load_case", "open_result", "simulate"]


def _toml_value(value) -> str:
    """``value`` (bool, number, string, list, dict) as a TOML literal for ``--set``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        if isinstance(value, float) and not math.isfinite(value):
            return {math.inf: "inf", -math.inf: "-inf"}.get(value, "nan")
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot express {type(value).__name__} {value!r} in a case file")


def load_case(name_or_path: str | Path | None = None,
              set: Mapping[str, object] | None = None) -> Case:  # noqa: A002 - the CLI's name
    """Read and validate a case.

    Parameters
    ----------
    name_or_path : str or Path, optional
        A case file, or the name of a shipped case (``"paper/wheel_soft_GS"``, with or without
        ``.toml``; ``railcosim cases`` lists them).  None: the default case of ``railcosim run``.
    set : mapping, optional
        Field overrides, ``{"solver.t_end": 0.1, "cosim.scheme": "jacobi"}`` (as ``--set``).

    Returns
    -------
    Case
        The validated case (pydantic model; SI units).

    Raises
    ------
    railcosim.errors.CaseError
        With one line per problem in ``errors``, naming the field and the allowed range.
    """
    from .runs import check_runnable
    overrides = [f"{k}={_toml_value(v)}" for k, v in (set or {}).items()]
    case = _load_case(resolve_case(name_or_path), overrides)
    check_runnable(case)
    return case


def simulate(case: Case, out: str | Path | None = None,
             progress: Callable[[float], None] | None = None,
             overwrite: bool = False) -> xr.Dataset:
    """Run ``case`` (monolithic, co-simulated or two-step, as its ``[solver]`` says).

    Parameters
    ----------
    case : Case
        From :func:`load_case`.
    out : str or Path, optional
        Result file (netCDF, ``.nc``) to write, atomically (under a temporary name until the
        run ends).  None: the result is only returned (written to a temporary file, loaded
        into memory, removed).
    progress : callable, optional
        Called with the simulated time [s] now and then.
    overwrite : bool
        Replace an existing ``out`` (and a soil run's snapshot folder next to it).

    Returns
    -------
    xarray.Dataset
        The result (loaded into memory); variables, units and the sign convention (positive
        downward) are in its attributes.

    Raises
    ------
    railcosim.io.results.OutputError
        Before any computation, when ``out`` may not be written: not ``.nc`` (so never a case
        file), a folder, an existing file without ``overwrite``, an unwritable folder.
    railcosim.errors.SubsystemDiverged
        When the run diverged (the partial result is in ``out`` when given).
    """
    from .runs import check_outputs
    from .runs import simulate as _simulate
    if out is not None:
        check_outputs(case, out, overwrite)
        return open_result(_simulate(case, Path(out), progress, overwrite))
    with tempfile.TemporaryDirectory(prefix="railcosim-") as tmp:
        return open_result(_simulate(case, Path(tmp) / "result.nc", progress))


def open_result(path: str | Path) -> xr.Dataset:
    """Read a result file (also a partial one) into memory, attributes decoded.

    Parameters
    ----------
    path : str or Path
        A railcosim netCDF result.

    Returns
    -------
    xarray.Dataset
        ``status`` and ``completed_until`` attributes say how far the run got.
    """
    with _open_result(path) as ds:
        return ds.load()
