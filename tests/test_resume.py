"""Checkpoints and --resume: an interrupted co-simulation continued from its last checkpoint ends
with the result of the uninterrupted run."""
from __future__ import annotations

import numpy as np
import pytest

from railcosim.errors import CaseError
from railcosim.io.results import open_result
from railcosim.runs import simulate
from railcosim.runs.checkpoint import checkpoint_path
from railcosim.runs.resume import load_resume

from helpers import case

COSIM = ("solver.method='cosim'", "solver.dt=1e-5", "solver.t_end=0.004", "output.dt=1e-4",
         "output.snapshot_times=[0.001, 0.003]", "cosim.macro_step=1e-4",
         "output.checkpoint_interval=1e-9")  # a checkpoint after every macro step


class Stop(KeyboardInterrupt):
    pass


def interrupted(c, out, at):
    """Run ``c`` to ``out``, interrupted (as by Ctrl-C) once the simulated time passes ``at``."""
    def progress(t):
        if t >= at:
            raise Stop
    with pytest.raises(Stop):
        simulate(c, out, progress)


def series(path):
    with open_result(path) as ds:
        return {k: v.values for k, v in ds.data_vars.items()}, ds.attrs["status"]


@pytest.mark.parametrize("sets", [
    ("cosim.split='wheel_rail'", "cosim.coupling='X-T'", "cosim.scheme='jacobi'"),
    ("cosim.split='rail_sleeper'", "cosim.coupling='X-X'", "cosim.scheme='gauss_seidel'"),
])
def test_resume_equals_uninterrupted_run(tmp_path, sets, monkeypatch):
    import railcosim.runs.cosim as driver
    c = case(*COSIM, *sets)
    full = simulate(c, tmp_path / "full.nc")
    assert not checkpoint_path(full).exists()  # a complete run leaves no checkpoint
    monkeypatch.setattr(driver, "PROGRESS_EVERY", 0.0)  # report every macro step
    out = tmp_path / "cut.nc"
    interrupted(c, out, at=0.0021)
    cut, status = series(out)
    assert status == "interrupted" and checkpoint_path(out).exists()
    case2, resume = load_resume(out)
    assert 0.002 <= resume.state["t"][0] < 0.0025 and case2 == c
    simulate(case2, out, overwrite=True, resume=resume)  # the resumed file is replaced
    a, _ = series(full)
    b, status = series(out)
    assert status == "completed" and a.keys() == b.keys()
    for k in a:
        np.testing.assert_allclose(b[k], a[k], rtol=1e-12, atol=1e-12 * np.nanmax(np.abs(a[k])),
                                   err_msg=k)


def test_resume_refuses_what_it_cannot_continue(tmp_path):
    c = case(*COSIM)
    done = simulate(c, tmp_path / "done.nc")
    with pytest.raises(CaseError, match="complete"):
        load_resume(done)
    mono = simulate(case("solver.dt=1e-5", "solver.t_end=1e-3", "output.snapshot_times=[]"),
                    tmp_path / "mono.nc")
    with open_result(mono) as ds:
        assert "checkpoint" not in ds.attrs
    (tmp_path / "garbage.nc").write_bytes(b"not netcdf")
    with pytest.raises(CaseError, match="no readable result"):
        load_resume(tmp_path / "garbage.nc")
