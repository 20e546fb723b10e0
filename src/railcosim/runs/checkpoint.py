"""Checkpoints of a co-simulation, for ``railcosim run --resume RESULT.nc``.

A checkpoint is the master's :meth:`~railcosim.cosim.master.Master.save_state` (its time and
held inputs, and every subsystem's ``save_state``) after macro step ``k``, when every row up to
that time is on disk.  It is a ``.npz`` of float arrays beside the result (``STEM.checkpoint.npz``),
written to a temporary name and renamed into place, read back without pickle.  Resuming rebuilds
the run from the case stored in the result, restores the checkpoint and continues from macro
step ``k + 1``: the arithmetic is the same as without the interruption.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from ..errors import CaseError


def checkpoint_path(result: str | Path) -> Path:
    """``STEM.checkpoint.npz`` beside ``result``."""
    result = Path(result)
    return result.with_name(result.stem + ".checkpoint.npz")


def case_digest(case) -> str:
    """SHA-256 of the case's JSON (what a checkpoint belongs to)."""
    return hashlib.sha256(json.dumps(case.model_dump(mode="json"), sort_keys=True)
                          .encode()).hexdigest()


def write_checkpoint(path: Path, state: dict[str, np.ndarray], step: int, counters: dict,
                     digest: str) -> None:
    """Atomically write ``state`` after macro step ``step`` (temporary name, fsync, rename)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    arrays = {**state, "macro_step_index": np.array([step], np.int64),
              "case_sha256": np.array(digest),
              **{f"counter/{k}": np.array([v], np.int64) for k, v in counters.items()}}
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def read_checkpoint(path: Path, digest: str) -> tuple[dict[str, np.ndarray], int, dict]:
    """State, macro-step index and counters of the checkpoint at ``path`` for the case of
    ``digest``; a :class:`CaseError` when it is missing, unreadable or of another case."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise CaseError([f"--resume: no readable checkpoint {path} ({exc})"]) from None
    if str(arrays.pop("case_sha256", "")) != digest:
        raise CaseError([f"--resume: {path} belongs to another case than the result"])
    step = int(arrays.pop("macro_step_index")[0])
    counters = {k.split("/", 1)[1]: int(arrays.pop(k)[0])
                for k in [k for k in arrays if k.startswith("counter/")]}
    return arrays, step, counters
