"""On-disk cache of assembled soils: a second run on the same soil skips meshing and assembly.

An entry holds the mesh (vertices, tetrahedra), the footprints, the reduction ``T``, the
reduced matrices, the static response and its factorisation's ordering (when computed) of a
:class:`~railcosim.model.soil.model.SoilModel`, as float/int arrays in a ``.npz`` (read without
pickle), keyed by the SHA-256 of everything the model depends on: the
soil parameters, the sleeper positions, the cache format, and the railcosim, gmsh and
scikit-fem versions.  Entries are written to a temporary name and renamed into place, by a
background thread (the run goes on meanwhile; a later look-up and the interpreter's exit wait
for it); a damaged or unreadable entry is rebuilt; a cache that cannot be written is skipped.
The oldest entries are removed beyond ``RAILCOSIM_CACHE_MAX_GB`` (default 8 GB).

Where: ``$RAILCOSIM_CACHE_DIR``, else ``$XDG_CACHE_HOME/railcosim``, else
``~/.cache/railcosim``; ``RAILCOSIM_CACHE=off`` disables it.  Inside :func:`reporting`, each
look-up says where the soil comes from (hit, miss, damaged entry, cache off; the entry's path).
"""
from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import hashlib
import json
import os
import threading
import zipfile
from pathlib import Path

import numpy as np
import scipy.sparse as sp

FORMAT = 3  # 2: with the static response; 3: closed-form P1 assembly, with the ordering
_MATRICES = ("T", "M", "K", "C")
_REPORT: contextvars.ContextVar = contextvars.ContextVar("soil_cache_report", default=None)
_WRITING: list[threading.Thread] = []  # entries being stored


@contextlib.contextmanager
def reporting(say):
    """Within the block, :func:`cached_soil_model` tells ``say(line)`` where the soil comes
    from (e.g. ``soil model: on-disk cache hit, /home/u/.cache/railcosim/soil-....npz``)."""
    token = _REPORT.set(say)
    try:
        yield
    finally:
        _REPORT.reset(token)


def _report(line: str) -> None:
    say = _REPORT.get()
    if say is not None:
        say(f"soil model: {line}")


def cache_dir() -> Path | None:
    """The cache folder, or None when the cache is disabled."""
    if os.environ.get("RAILCOSIM_CACHE", "").lower() in ("0", "off", "false", "no"):
        return None
    if os.environ.get("RAILCOSIM_CACHE_DIR"):
        return Path(os.environ["RAILCOSIM_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "railcosim"


def soil_key(params, sleeper_x: np.ndarray) -> str:
    """SHA-256 of what the assembled soil depends on."""
    import gmsh
    import skfem

    from railcosim import __version__
    text = json.dumps({"format": FORMAT, "railcosim": __version__, "gmsh": gmsh.__version__,
                       "skfem": skfem.__version__, "params": dataclasses.asdict(params)},
                      sort_keys=True)
    h = hashlib.sha256(text.encode())
    h.update(np.ascontiguousarray(sleeper_x, dtype="<f8").tobytes())
    return h.hexdigest()


def _pack(model) -> dict[str, np.ndarray]:
    mesh = model.mesh
    out = {"p": mesh.p, "t": mesh.t, "footing": model.footing,
           "footprints": np.array([[f.x0, f.x1, f.y0, f.y1, f.disk] for f in model.footprints],
                                  float).reshape(-1, 5)}
    for name in ("static", "ordering"):
        if getattr(model, name) is not None:
            out[name] = getattr(model, name)
    for name in _MATRICES:
        A = sp.csr_matrix(getattr(model, name))
        out.update({f"{name}.data": A.data, f"{name}.indices": A.indices,
                    f"{name}.indptr": A.indptr, f"{name}.shape": np.array(A.shape)})
    return out


def _unpack(z, params):
    from skfem import MeshTet1

    from ..model.soil.mesh import Footprint
    from ..model.soil.model import SoilModel
    mats = {name: sp.csr_matrix((z[f"{name}.data"], z[f"{name}.indices"], z[f"{name}.indptr"]),
                                shape=tuple(z[f"{name}.shape"])) for name in _MATRICES}
    footprints = [Footprint(*row[:4], disk=bool(row[4])) for row in z["footprints"]]
    optional = {name: z[name] for name in ("static", "ordering") if name in z.files}
    return SoilModel(params, MeshTet1(z["p"], z["t"]), footprints, footing=z["footing"],
                     **optional, **mats)


def flush() -> None:
    """Wait until the entries being written are stored."""
    while _WRITING:
        _WRITING.pop().join()


def _evict(folder: Path, max_bytes: float) -> None:
    entries = sorted(folder.glob("soil-*.npz"), key=lambda p: p.stat().st_mtime, reverse=True)
    total = 0
    for p in entries:
        total += p.stat().st_size
        if total > max_bytes:
            p.unlink(missing_ok=True)


def cached_soil_model(params, sleeper_x, build):
    """The soil model of ``params`` under sleepers at ``sleeper_x``: from the cache, or
    ``build(params, sleeper_x)`` then stored.  Returns ``(model, hit)``."""
    folder = cache_dir()
    if folder is None:
        _report("mesh and assembly (on-disk cache off)")
        return build(params, sleeper_x), False
    flush()
    path = folder / f"soil-{soil_key(params, sleeper_x)}.npz"
    if path.exists():
        _report(f"on-disk cache hit, {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            model = _unpack(z, params)
        os.utime(path)  # most recently used
        return model, True
    except FileNotFoundError:
        _report(f"on-disk cache miss, mesh and assembly (to be stored in {path})")
    except (OSError, ValueError, KeyError, IndexError, TypeError, EOFError, zipfile.BadZipFile):
        _report(f"damaged on-disk cache entry, mesh and assembly (to replace {path})")
    model = build(params, sleeper_x)
    writer = threading.Thread(target=_store, args=(path, _pack(model)), name="soil-cache")
    writer.start()  # not a daemon: the interpreter's exit waits for it
    _WRITING.append(writer)
    return model, False


def _store(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write the entry ``path`` atomically, then evict the oldest beyond the size limit."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, path)
        _evict(path.parent, float(os.environ.get("RAILCOSIM_CACHE_MAX_GB", "8")) * 1e9)
    except OSError:  # read-only or full disk: the run goes on without the cache
        with contextlib.suppress(OSError):
            tmp.unlink()
