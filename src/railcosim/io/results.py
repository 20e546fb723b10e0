"""Incremental, crash-safe netCDF result files.

A :class:`ResultWriter` appends time rows along an unlimited ``time`` dimension.
Rows are buffered in a preallocated numpy buffer of ``flush_rows`` rows (memory
does not grow with the run length) and flushed to disk every ``flush_rows`` rows
or ``flush_seconds`` seconds, followed by ``Dataset.sync()``: a crash (even
``kill -9``) keeps every flushed row and the file still opens with xarray.
Fixed-size snapshots (e.g. the rail deflection along x) go along a second
unlimited dimension ``snapshot_time``.

The global attribute ``completed_until`` is the last time flushed to disk (NaN
before the first flush) and ``completed_rows`` the number of rows written completely
(:func:`open_result` drops any row after them, left by a failed write such as a full disk);
``status`` is one of :data:`STATUSES`.
Non-scalar attribute values (dict, list, bool, None) are stored as JSON strings
and decoded back by :func:`open_result`.

Variables are compressed per chunk (zlib with byte shuffle, which every netCDF-4 reader
decodes); series chunks hold ``flush_rows`` rows (at most 4 MB), snapshot chunks one row.
``significant_digits`` (optional) rounds the float variables to that many significant decimal
digits before compression (netCDF-4.9 granular bit rounding: the values stay plain float64,
the relative error is below ``10**(1 - digits)``); the time axes are never rounded.

Output files are never overwritten unless asked (``overwrite=True``) and are written
atomically (:func:`check_output`, :func:`partial_path`, :func:`commit`): the data goes to
``STEM.partial-PID.SUFFIX`` in the target folder, renamed onto the target when closed.  A
run that does not complete (diverged, interrupted, failed) is also renamed onto the target
if the target does not exist; if it exists, the old file is kept and the partial result
stays under its ``STEM.partial-PID.SUFFIX`` name.  A killed process leaves its rows in the
partial file, never a half-written target.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import itertools
import json
import math
import os
import shutil
import tempfile
import time as _time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

# A reader (plot, monitor) must be able to open a file that a running simulation
# is writing: HDF5 file locking would forbid it. Only effective if HDF5 is not
# loaded yet; an explicit user setting is kept.
os.environ.setdefault("HDF5_USE_FILE_LOCKING", "FALSE")

import netCDF4  # noqa: E402
import numpy as np  # noqa: E402

from railcosim import __version__  # noqa: E402

if TYPE_CHECKING:
    import xarray as xr

STATUSES = ("running", "completed", "diverged", "interrupted", "failed")
SIGN_CONVENTION = (
    "vertical displacements, velocities and forces positive downward; "
    "contact force positive in compression; "
    "displacements measured from the unloaded geometry"
)
_RESERVED_ATTRS = (
    "Conventions", "status", "status_message", "completed_until", "completed_rows",
    "sign_convention",
    "railcosim_version", "date_created", "json_attrs",
)
_JSON_LIST_ATTR = "json_attrs"
RESULT_SUFFIX = ".nc"
_MAX_CHUNK_BYTES = 4 * 2**20
_COMPRESSION = {"zlib": True, "complevel": 4, "shuffle": True}
CONVENTIONS = "CF-1.10"
_DISK_MARGIN = 64 * 1024  # free bytes kept beyond a write's chunks (HDF5 metadata)


class OutputError(ValueError):
    """An output path that cannot be used; the message is one line naming the path."""


def partial_path(path) -> Path:
    """Where a file for ``path`` is written before :func:`commit`: ``STEM.partial-PID.SUFFIX``
    (``-2``, ``-3``, ... appended to PID if that exists)."""
    path = Path(path)
    name = f"{path.stem}.partial-{os.getpid()}"
    for k in itertools.count(1):  # -2, -3, ...: the same process wrote an earlier partial
        candidate = path.with_name(f"{name}{'' if k == 1 else f'-{k}'}{path.suffix}")
        if not candidate.exists():
            return candidate


def check_output(path, suffix: str, overwrite: bool = False, protect=()) -> Path:
    """``path`` if a file with extension ``suffix`` may be written there, else :class:`OutputError`.

    Refused: a folder, another extension, a file in ``protect`` (e.g. the case file), an
    existing file without ``overwrite``, a missing or unwritable folder (a probe file is
    created and removed in it).
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path} is a folder; give a file name ending in {suffix}")
    if path.suffix.lower() != suffix:
        raise OutputError(f"{path}: the file name must end in {suffix}")
    for other in protect:
        if other is not None and path.resolve() == Path(other).resolve():
            raise OutputError(f"{path} is an input file of the run; choose another name")
    refuse_existing(path, overwrite)
    check_folder(path.parent)
    return path


def refuse_existing(path, overwrite: bool, what: str = "") -> None:
    """:class:`OutputError` if ``path`` exists and not ``overwrite``."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise OutputError(f"{path} {what or 'exists'}; use --overwrite to replace it, or choose "
                          "another name")


def check_folder(folder) -> None:
    """:class:`OutputError` unless files can be created in the existing ``folder``."""
    folder = Path(folder)
    if not folder.is_dir():
        raise OutputError(f"{folder}: no such folder")
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".railcosim-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"{folder}: cannot write there ({exc.strerror or exc})") from None


def commit(partial, path, keep_existing: bool, overwrite: bool) -> Path:
    """Move ``partial`` onto ``path`` atomically and return where it ends.

    With ``keep_existing`` (a run that did not complete) an existing ``path`` is kept and the
    partial file stays where it is; without ``overwrite`` an existing ``path`` is never replaced
    (hard link, then unlink: atomic and no-clobber; a plain rename where links are unsupported).
    """
    partial, path = Path(partial), Path(path)
    if path.exists() and (keep_existing or not overwrite):
        return partial
    if overwrite:
        os.replace(partial, path)
        return path
    try:
        os.link(partial, path)
    except FileExistsError:
        return partial
    except OSError:  # no hard links on this file system
        os.replace(partial, path)
        return path
    os.unlink(partial)
    return path


@contextlib.contextmanager
def written(path, overwrite: bool = False) -> Iterator[Path]:
    """Yield the partial name to write ``path`` to; committed if the block succeeds, removed
    if it raises (for whole-file writers such as a PNG)."""
    path = Path(path)
    tmp = partial_path(path)
    try:
        yield tmp
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    final = commit(tmp, path, keep_existing=False, overwrite=overwrite)
    if final != path:  # the target appeared during the write: never replaced
        raise OutputError(f"{path} appeared meanwhile; the new file is {final}")


def _encode_attrs(attrs: Mapping) -> dict:
    """Attributes storable in netCDF; JSON-encoded names listed under ``json_attrs``."""
    out, encoded = {}, []
    for key, value in attrs.items():
        if isinstance(value, np.ndarray) and value.ndim <= 1 and value.dtype.kind in "iuf":
            out[key] = value
        elif isinstance(value, str | int | float | np.integer | np.floating) and not isinstance(
            value, bool | np.bool_
        ):
            out[key] = value
        else:
            out[key] = json.dumps(value.tolist() if isinstance(value, np.ndarray) else value)
            encoded.append(key)
    if encoded:
        out[_JSON_LIST_ATTR] = json.dumps(encoded)
    return out


def _decode_attrs(attrs: dict) -> dict:
    """Inverse of :func:`_encode_attrs` (in place, also returned)."""
    names = json.loads(attrs.pop(_JSON_LIST_ATTR, "[]"))
    for key in names:
        if key in attrs:
            attrs[key] = json.loads(attrs[key])
    return attrs


class ResultWriter:
    """Append-only netCDF result file, see the module docstring.

    Declare coordinates, series and snapshots first, then call :meth:`append`
    once per output time. Used as a context manager, an exception sets the
    status ``"failed"`` (``"interrupted"`` for KeyboardInterrupt) with the
    exception message, flushes, closes and re-raises; the exception gets the attribute
    ``result_path``, where the file ended.

    The rows go to :attr:`partial` (:func:`partial_path`); :meth:`close` moves it onto
    ``path`` (:func:`commit`) and sets :attr:`final_path`.  An existing ``path`` is an
    :class:`OutputError` unless ``overwrite``.
    """

    def __init__(self, path, attrs: dict, flush_rows: int = 2000, flush_seconds: float = 5.0,
                 overwrite: bool = False, significant_digits: int | None = None):
        if flush_rows < 1:
            raise ValueError("flush_rows must be >= 1")
        clash = set(attrs) & set(_RESERVED_ATTRS)
        if clash:
            raise ValueError(f"reserved attribute names: {sorted(clash)}")
        self.path = Path(path)
        refuse_existing(self.path, overwrite)
        self.overwrite = bool(overwrite)
        self.partial = partial_path(self.path)
        self.final_path: Path | None = None
        self.flush_rows = int(flush_rows)
        self.flush_seconds = float(flush_seconds)
        self._quantize = ({} if significant_digits is None else
                          {"significant_digits": int(significant_digits),
                           "quantize_mode": "GranularBitRound"})
        self._time_buf = np.empty(self.flush_rows)
        self._buffers: dict[str, np.ndarray] = {}
        self._snapshots: dict[str, tuple[int, ...]] = {}
        self._n_buffered = 0
        self._n_written = 0
        self._row_chunk_bytes = 8 * 1024  # a chunk of every series (and of time), see _create
        self._snapshot_bytes = 0
        self._last_t = -math.inf
        self._status, self._message = "running", ""
        try:
            with self._io():
                self._nc = netCDF4.Dataset(self.partial, "w", format="NETCDF4", clobber=False)
                self._start(attrs)
        except BaseException:  # e.g. disk full, Ctrl-C: an empty file, nothing worth keeping
            with contextlib.suppress(AttributeError, RuntimeError, OSError):
                self._nc.close()
            self.partial.unlink(missing_ok=True)
            raise
        self._last_flush = _time.monotonic()

    def _start(self, attrs: dict) -> None:
        """The time axes and the global attributes of a new file."""
        self._nc.createDimension("time", None)
        self._nc.createDimension("snapshot_time", None)
        for dim, name in (("time", "time"), ("snapshot_time", "snapshot time")):
            var = self._nc.createVariable(dim, "f8", (dim,), chunksizes=(
                self.flush_rows if dim == "time" else 64,), **_COMPRESSION)
            var.units, var.long_name, var.axis = "s", name, "T"
        self._nc.setncatts(_encode_attrs(attrs))
        self._nc.setncatts({
            "Conventions": CONVENTIONS,
            "sign_convention": SIGN_CONVENTION,
            "railcosim_version": __version__,
            "date_created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "completed_until": math.nan, "completed_rows": 0,
        })
        self._nc.setncatts({"status": "running", "status_message": ""})
        self._nc.sync()

    # -- declarations -------------------------------------------------------
    def add_coordinate(self, name, values, units, long_name, dim: str | None = None) -> None:
        """Fixed dimension ``name`` with coordinate values (numbers or string labels); with
        ``dim`` (an existing dimension), an auxiliary coordinate along it (e.g. ``probe_x``
        along ``probe``: name it in the data variable's ``coordinates`` attribute)."""
        values = np.asarray(values)
        if values.ndim != 1:
            raise ValueError(f"coordinate {name!r} must be 1-D")
        dim = dim or name
        with self._io():
            if dim == name:
                self._nc.createDimension(name, values.size)
            elif len(self._nc.dimensions[dim]) != values.size:
                raise ValueError(f"coordinate {name!r}: {values.size} values along {dim!r} of "
                                 f"length {len(self._nc.dimensions[dim])}")
            if values.dtype.kind in "USO":
                var = self._nc.createVariable(name, str, (dim,))
                var[:] = values.astype(str).astype(object)
            else:
                kind = values.dtype if values.dtype.kind in "iu" else "f8"
                var = self._nc.createVariable(name, kind, (dim,))
                var[:] = values
            var.units, var.long_name = units, long_name

    def _dims_shape(self, name, dims) -> tuple[int, ...]:
        if name in self._nc.variables:
            raise ValueError(f"variable {name!r} already defined")
        for d in dims:
            if d in ("time", "snapshot_time"):
                raise ValueError(f"{name!r}: {d!r} is implicit, give only the fixed dimensions")
            if d not in self._nc.dimensions:
                raise KeyError(f"{name!r}: dimension {d!r} undefined, call add_coordinate first")
        return tuple(len(self._nc.dimensions[d]) for d in dims)

    def _check_space(self, need: int) -> None:
        """OSError ENOSPC before a write that might not fit: HDF5 leaves a file inconsistent
        when the disk fills during a write, so the run stops while the file is whole."""
        free = shutil.disk_usage(self.partial.parent).free
        if free < need + _DISK_MARGIN:
            raise OSError(errno.ENOSPC, f"disk full: {free // 1024} kB free in "
                          f"{self.partial.parent}, a write needs up to "
                          f"{(need + _DISK_MARGIN) // 1024} kB")

    @contextlib.contextmanager
    def _io(self):
        """HDF5 errors (netCDF4 raises RuntimeError) as OSError, naming the file."""
        try:
            yield
        except RuntimeError as exc:
            raise OSError(f"writing {self.partial}: {exc}") from exc

    def _create(self, name, dims, shape, units, long_name, attrs, chunk_rows: int,
                dtype: str = "f8") -> int:
        """Create the compressed variable (float64 with NaN fill, or an integer type without
        fill value); returns its uncompressed chunk size in bytes (the most a write adds)."""
        size = np.dtype(dtype).itemsize
        chunk_rows = max(1, min(chunk_rows, _MAX_CHUNK_BYTES // (size * math.prod(shape))))
        floats = np.dtype(dtype).kind == "f"
        with self._io():
            var = self._nc.createVariable(name, dtype, dims, fill_value=np.nan if floats else None,
                                          chunksizes=(chunk_rows, *shape), **_COMPRESSION,
                                          **(self._quantize if floats else {}))
            var.units, var.long_name = units, long_name
            var.setncatts(_encode_attrs(attrs))
        return size * chunk_rows * math.prod(shape)

    def add_series(self, name, dims: tuple[str, ...], units, long_name, dtype: str = "f8",
                   **attrs) -> None:
        """Variable ``(time, *dims)`` of ``dtype`` (float64, or an integer type such as
        ``"i4"`` for counters); must be declared before the first append."""
        if self._n_written or self._n_buffered:
            raise RuntimeError("series must be declared before the first append")
        dims = tuple(dims)
        shape = self._dims_shape(name, dims)
        self._row_chunk_bytes += self._create(name, ("time", *dims), shape, units, long_name,
                                              attrs, self.flush_rows, dtype)
        self._buffers[name] = np.full((self.flush_rows, *shape), np.nan)

    def add_snapshot(self, name, dims: tuple[str, ...], units, long_name, **attrs) -> None:
        """Float64 variable ``(snapshot_time, *dims)``, written by :meth:`write_snapshot`."""
        dims = tuple(dims)
        shape = self._dims_shape(name, dims)
        self._snapshot_bytes += self._create(name, ("snapshot_time", *dims), shape, units,
                                             long_name, attrs, 1)
        self._snapshots[name] = shape

    # -- data ---------------------------------------------------------------
    def append(self, t: float, values: dict) -> None:
        """Buffer one time row; series absent from ``values`` are NaN; ``t`` non-decreasing."""
        if t < self._last_t:
            raise ValueError(f"time {t} s is before the previous row ({self._last_t} s)")
        unknown = values.keys() - self._buffers.keys()
        if unknown:
            raise KeyError(f"undeclared series: {sorted(unknown)}")
        i = self._n_buffered
        for name, buf in self._buffers.items():
            value = values.get(name)
            if value is None:
                buf[i] = np.nan
            elif np.shape(value) != buf.shape[1:]:
                raise ValueError(f"{name!r}: shape {np.shape(value)}, expected {buf.shape[1:]}")
            else:
                buf[i] = value
        self._time_buf[i] = t
        self._last_t = t
        self._n_buffered = i + 1
        if (self._n_buffered == self.flush_rows
                or _time.monotonic() - self._last_flush >= self.flush_seconds):
            self.flush()

    def append_block(self, times: np.ndarray, values: dict) -> None:
        """Write many rows at once (``values[name]`` has shape ``(len(times), *dims)``), synced."""
        times = np.asarray(times, dtype=float)
        if not len(times):
            return
        if times[0] < self._last_t or np.any(np.diff(times) < 0):
            raise ValueError("times must be non-decreasing and after the previous row")
        unknown = values.keys() - self._buffers.keys()
        if unknown:
            raise KeyError(f"undeclared series: {sorted(unknown)}")
        n = len(times)
        for name, value in values.items():
            if value is not None and np.shape(value) != (n, *self._buffers[name].shape[1:]):
                raise ValueError(f"{name!r}: shape {np.shape(value)}, expected "
                                 f"{(n, *self._buffers[name].shape[1:])}")
        if self._n_buffered:  # rows appended one by one first
            self.flush()
        self._write(times, {k: v for k, v in values.items() if v is not None})

    def write_snapshot(self, t: float, values: dict) -> None:
        """Write one snapshot row now (snapshots absent from ``values`` are NaN)."""
        unknown = values.keys() - self._snapshots.keys()
        if unknown:
            raise KeyError(f"undeclared snapshots: {sorted(unknown)}")
        k = len(self._nc.dimensions["snapshot_time"])
        rows = {}
        for name, shape in self._snapshots.items():
            rows[name] = np.asarray(values.get(name, np.full(shape, np.nan)), dtype=float)
            if rows[name].shape != shape:
                raise ValueError(f"{name!r}: shape {rows[name].shape}, expected {shape}")
        self._check_space(self._snapshot_bytes)
        with self._io():
            for name, value in rows.items():
                self._nc.variables[name][k] = value
            self._nc.variables["snapshot_time"][k] = t
            self._nc.sync()

    def flush(self) -> None:
        """Write the buffered rows, update ``completed_until`` and sync to disk."""
        n = self._n_buffered
        self._write(self._time_buf[:n], {name: buf[:n] for name, buf in self._buffers.items()})
        self._n_buffered = 0

    def _write(self, times: np.ndarray, values: dict) -> None:
        """Rows ``times`` of the series in ``values`` (the others keep the fill value) to disk;
        an HDF5 write error is raised as OSError."""
        with self._io():
            self._write_rows(times, values)

    def _write_rows(self, times: np.ndarray, values: dict) -> None:
        k, n = self._n_written, len(times)
        if n:
            self._check_space(self._row_chunk_bytes)
            for name, value in values.items():
                var = self._nc.variables[name]
                if var.dtype.kind in "iu":  # a missing count: the type's fill value
                    value = np.where(np.isnan(value), netCDF4.default_fillvals[var.dtype.str[1:]],
                                     value)
                var[k:k + n] = value
            self._nc.variables["time"][k:k + n] = times
            self._nc.sync()  # the rows first, then the attributes that vouch for them
            self._nc.setncatts({"completed_until": float(times[-1]), "completed_rows": k + n})
            self._n_written = k + n
            self._last_t = max(self._last_t, float(times[-1]))
        self._nc.sync()
        self._last_flush = _time.monotonic()

    # -- status -------------------------------------------------------------
    @property
    def status(self) -> str:
        return self._status

    @property
    def closed(self) -> bool:
        return not self._nc.isopen()

    def set_status(self, status: str, message: str = "", warning: str = "",
                   extra: Mapping | None = None) -> None:
        """Set the ``status`` / ``status_message`` attributes (synced to disk); a ``warning`` is
        also its own ``warning`` attribute and ends the message; ``extra``: more attributes,
        numbers or strings (not reserved names)."""
        if status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {status!r}")
        extra = dict(extra or {})
        clash = set(extra) & set(_RESERVED_ATTRS)
        if clash:
            raise ValueError(f"reserved attribute names: {sorted(clash)}")
        message = "; ".join(m for m in (str(message), warning) if m)
        self._status, self._message = status, message
        attrs = {**extra, "status": status, "status_message": message}
        if warning:
            attrs["warning"] = warning
        with self._io():
            self._nc.setncatts(attrs)
            self._nc.sync()

    def close(self, status="completed", message="") -> None:
        """Flush, set the final status, close and :func:`commit` (no-op if already closed).

        An I/O error (e.g. disk full) while flushing sets the status ``"failed"`` (if the
        file still takes it), commits what is on disk and is re-raised.
        """
        if self.closed:
            return
        try:
            try:
                self.flush()
                self.set_status(status, message)
            except OSError as exc:  # see _io
                status = "failed"
                with contextlib.suppress(OSError):
                    self.set_status(status, f"I/O error: {exc}")
                raise
        finally:
            with contextlib.suppress(OSError, RuntimeError):
                self._nc.close()
            self.final_path = commit(self.partial, self.path, status != "completed",
                                     self.overwrite)

    def __enter__(self) -> ResultWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None or self._status == "diverged":
            # keep a status set by the solver (e.g. "diverged": it already said why it stopped)
            status = "completed" if self._status == "running" else self._status
            message = self._message
        else:
            status = "interrupted" if issubclass(exc_type, KeyboardInterrupt) else "failed"
            message = f"{exc_type.__name__}: {exc}" if str(exc) else exc_type.__name__
        try:
            self.close(status, message)
        except BaseException as late:  # e.g. disk full in the last flush
            late.result_path = self.final_path
            raise
        finally:
            if exc is not None:
                exc.result_path = self.final_path
        return False


def open_result(path) -> xr.Dataset:
    """Open a result file (also one still being written or from a crashed run).

    JSON-encoded attributes (global and per variable) are decoded back; rows after
    ``completed_rows`` are dropped.
    """
    import xarray as xr  # here: 0.4-0.7 s to import, which writing a result does not need

    ds = xr.open_dataset(path)
    rows = ds.attrs.get("completed_rows")
    if rows is not None and "time" in ds.dims and ds.sizes["time"] > rows:
        ds = ds.isel(time=slice(0, int(rows)))  # a write that failed half-way
    _decode_attrs(ds.attrs)
    for var in ds.variables.values():
        _decode_attrs(var.attrs)
    return ds


def result_summary(path, variable: str = "contact_force") -> tuple[np.ndarray | None, dict]:
    """``variable`` over the completed rows (None when absent) and the decoded global
    attributes of a result file, read with netCDF4 alone (for the end-of-run line: without
    xarray's 0.4-0.7 s import)."""
    with netCDF4.Dataset(path) as nc:
        attrs = _decode_attrs({k: nc.getncattr(k) for k in nc.ncattrs()})
        if variable not in nc.variables:
            return None, attrs
        var = nc.variables[variable]
        var.set_auto_mask(False)
        rows = attrs.get("completed_rows")
        return np.asarray(var[:] if rows is None else var[:int(rows)]), attrs


@contextlib.contextmanager
def opened_result(ds_or_path) -> Iterator[xr.Dataset]:
    """Yield a dataset from a path (closed on exit) or pass a dataset through."""
    import xarray as xr

    if isinstance(ds_or_path, xr.Dataset):
        yield ds_or_path
        return
    ds = open_result(ds_or_path)
    try:
        yield ds
    finally:
        ds.close()
