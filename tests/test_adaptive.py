"""Adaptive macro step: integer ticks, rejected steps restored, error controlled, resumable."""
import numpy as np
import pytest

from helpers import case
from railcosim.io.results import open_result
from railcosim.runs import simulate
from railcosim.runs.resume import load_resume
from test_cosim_convergence import T, monolithic_rail
from test_resume import interrupted, series

ADAPTIVE = ("solver.dt=1e-6", "solver.method='cosim'", f"solver.t_end={T}", "output.dt=1e-3",
            f"output.snapshot_times=[{T}]", "cosim.macro_step=1e-5", "cosim.adaptive=true",
            "cosim.extrapolation=1")


def run(tmp_path, rtol):
    out = simulate(case(*ADAPTIVE, f"cosim.rtol={rtol}"), tmp_path / f"a{rtol:g}.nc")
    with open_result(out) as ds:
        steps, rejected = (int(ds.attrs[f"macro_steps_{k}"]) for k in ("accepted", "rejected"))
        return ds["rail_deflection"].values[-1], ds["time"].values, steps, rejected


def test_adaptive_error_follows_tolerance(tmp_path):
    """Against the monolithic run at T = 0.01 s: rtol 1e-3 within 1e-4 in fewer than 200
    macro steps (the fixed H = 1e-5 s takes 1000), with steps rejected and retried; rtol 1e-4
    is more accurate; the rows lie on the output grid and the run ends at T."""
    ref = monolithic_rail()
    errors = []
    for rtol in (1e-3, 1e-4):
        rail, t, steps, rejected = run(tmp_path, rtol)
        errors.append(np.max(np.abs(rail - ref)) / np.max(np.abs(ref)))
        np.testing.assert_allclose(t, np.arange(11) * 1e-3, rtol=0, atol=1e-12)
        assert rejected > 0
        if rtol == 1e-3:
            assert errors[0] < 1e-4 and steps < 200, (errors, steps)
    assert errors[1] < errors[0] / 3, errors


def test_adaptive_resume_equals_uninterrupted(tmp_path, monkeypatch):
    import railcosim.runs.cosim as driver
    c = case(*ADAPTIVE, "cosim.rtol=1e-3", "output.checkpoint_interval=1e-9", "output.dt=1e-4")
    full = simulate(c, tmp_path / "full.nc")
    monkeypatch.setattr(driver, "PROGRESS_EVERY", 0.0)
    out = tmp_path / "cut.nc"
    interrupted(c, out, at=0.0051)
    case2, resume = load_resume(out)
    simulate(case2, out, overwrite=True, resume=resume)  # the resumed file is replaced
    a, _ = series(full)
    b, status = series(out)
    assert status == "completed"
    for k in a:
        np.testing.assert_allclose(b[k], a[k], rtol=1e-12, atol=1e-12 * np.nanmax(np.abs(a[k])),
                                   err_msg=k)


def test_adaptive_range_is_validated():
    from railcosim.errors import CaseError
    with pytest.raises(CaseError, match="cosim.macro_step"):
        case("solver.method='cosim'", "cosim.adaptive=true", "cosim.H_max=1e-5")
