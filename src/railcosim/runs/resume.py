"""Continue an interrupted or failed co-simulation from its last checkpoint.

The result file holds the case (``case`` attribute) and names its checkpoint (``checkpoint``);
the continued run keeps the rows and snapshots up to the checkpoint's time, restores the master
and its subsystems, and steps on from the next macro step.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import CaseError
from ..io.case import case_from_dict
from ..io.results import open_result
from .checkpoint import case_digest, read_checkpoint


@dataclass
class Resume:
    """A checkpoint and the recorded data up to its time."""

    state: dict[str, np.ndarray]
    step: int
    counters: dict[str, int]
    times: np.ndarray
    rows: dict[str, np.ndarray]
    snapshot_times: np.ndarray
    snapshots: dict[str, np.ndarray]
    target: str | None = None  # the name the interrupted run was writing to

    def restore(self, master, recorder, counters: dict) -> int:
        """Restore ``master``, write the kept rows with ``recorder``; the macro-step index."""
        master.restore_state(self.state)
        counters.update(self.counters)
        recorder.rows(self.times, self.rows)
        for i, t in enumerate(self.snapshot_times):
            recorder.snapshot(float(t), {k: v[i] for k, v in self.snapshots.items()})
        return self.step


def load_resume(result: str | Path):
    """The case of ``result`` and its :class:`Resume`; a :class:`CaseError` when the file is no
    resumable co-simulation result."""
    result = Path(result)
    if not result.exists():
        partials = sorted(result.parent.glob(f"{result.stem}.partial-*{result.suffix}"))
        raise CaseError([f"--resume: no file {result}" + (
            "; a killed run leaves its rows in " + ", ".join(p.name for p in partials)
            + ": resume that" if partials else "")])
    try:
        ds = open_result(result)
    except (OSError, ValueError) as exc:
        raise CaseError([f"--resume: {result} is no readable result ({exc})"]) from None
    with ds:
        if ds.attrs.get("status") == "completed":
            raise CaseError([f"--resume: {result} is complete; nothing to resume"])
        if "checkpoint" not in ds.attrs or "case" not in ds.attrs:
            raise CaseError([f"--resume: {result} has no checkpoint (monolithic runs and "
                             "co-simulations stopped before their first checkpoint cannot "
                             "be resumed; see output.checkpoint_interval)"])
        case = case_from_dict(ds.attrs["case"])
        ckpt = result.parent / ds.attrs["checkpoint"]
        if not ckpt.exists():
            raise CaseError([f"--resume: {result} stopped before its first checkpoint "
                             f"({ckpt.name} was not written: the run was killed within "
                             "output.checkpoint_interval of wall time); run it again"])
        state, step, counters = read_checkpoint(ckpt, case_digest(case))
        t = float(state["t"][0])
        keep = ds["time"].values <= t + 1e-9 * case.cosim.macro_step
        skeep = ds["snapshot_time"].values <= t + 1e-9 * case.cosim.macro_step
        rows = {k: v.values[keep] for k, v in ds.data_vars.items() if v.dims[:1] == ("time",)}
        snaps = {k: v.values[skeep] for k, v in ds.data_vars.items()
                 if v.dims[:1] == ("snapshot_time",)}
        resume = Resume(state, step, counters, ds["time"].values[keep], rows,
                        ds["snapshot_time"].values[skeep], snaps, ds.attrs.get("target"))
    return case, resume
