"""Adaptive macro step: the tick validated against the micro-steps and the time grid, H_min <=
H_max named, the output.dt cap warned, the macro steps recorded per row and in totals."""
import numpy as np
import pytest
from typer.testing import CliRunner

from railcosim.cli import app
from railcosim.io.case import load_case, shipped_cases
from railcosim.io.results import open_result

runner = CliRunner()
CASE = "paper/wheel_rigid_cosim_WR_XT_GS"  # solver.dt = dt_max = 1e-6, output.dt = 1e-5
SHORT = ("solver.t_end=0.004", "output.snapshot_times=[0.002]")


def cli(command, *sets, extra=(), case=CASE):
    args = [command, case, *extra]
    for s in sets:
        args += ["--set", s]
    return runner.invoke(app, args)


@pytest.mark.parametrize("sets, expected", [
    (("cosim.H_min=3e-6", "solver.t_end=0.002"),
     ["output.dt: 1e-05 s is not a multiple of the tick cosim.H_min = 3e-06 s",
      "solver.t_end: 0.002 s is not a multiple of the tick"]),
    (("cosim.H_min=1.5e-6",), ["cosim.H_min: the tick 1.5e-06 s is not a multiple of "
                               "cosim.upper.dt_max = 1e-06 s"]),
    (("cosim.H_min=1e-7",), ["cosim.H_min: the tick 1e-07 s is not a multiple of "
                             "cosim.lower.dt_max = 1e-06 s"]),
    (("solver.method='cosim'", "cosim.H_min=1e-6", "solver.dt=1e-5"),  # the default case
     ["cosim.H_min: the tick 1e-06 s is not a multiple of solver.dt = 1e-05 s"]),
    (("cosim.H_min=1e-5", "output.snapshot_times=[0.200002]"),
     ["output.snapshot_times.0: 0.200002 s is not a multiple of the tick"]),
    (("cosim.H_min=1e-3", "cosim.H_max=1e-4"),
     ["cosim.H_min, cosim.H_max: H_min = 0.001 s is larger than H_max = 0.0001 s"]),
])
def test_bad_tick_one_line_each(sets, expected):
    default = "solver.method='cosim'" in sets  # no cosim.*.dt_max: solver.dt
    res = cli("check", "cosim.adaptive=true", *sets,
              case="paper/wheel_rigid_monolithic" if default else CASE)
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert all(line.startswith("error ") for line in lines), lines
    for e in expected:
        assert sum(e in line for line in lines) == 1, (e, lines)
    assert "Traceback" not in res.output and "macro_step:" not in res.output


def test_soil_step_required():
    """With the soil's step left to the macro step, every new H would set it up anew."""
    sets = ["cosim.adaptive=true", "cosim.H_min=1e-5", "cosim.H_max=1e-3", "cosim.macro_step=1e-4"]
    res = cli("check", *sets, case="beyond/wheel_medium_three_GS")
    assert res.exit_code == 2 and res.output.startswith("error foundation.dt: none"), res.output
    assert len(res.output.strip().splitlines()) == 1
    assert cli("check", *sets, "foundation.dt=1e-5", case="beyond/wheel_medium_three_GS"
               ).exit_code == 0
    res = cli("check", *sets, "foundation.dt=2e-5", case="beyond/wheel_medium_three_GS")
    assert res.exit_code == 2 and "multiple of foundation.dt = 2e-05 s" in res.output


def test_h_min_above_h_max_rejected_without_adaptive():
    res = cli("check", "cosim.H_min=1e-3", "cosim.H_max=1e-4")
    assert res.exit_code == 2 and "H_min = 0.001 s is larger than H_max" in res.output


@pytest.mark.parametrize("sets", [("cosim.H_min=2e-6",), ("cosim.H_min=1e-5",),
                                  ("cosim.H_min=5e-6", "output.dt=1e-3", "solver.t_end=0.2")])
def test_good_tick_accepted(sets):
    assert cli("check", "cosim.adaptive=true", *sets).exit_code == 0


def test_shipped_cases_valid_adaptive():
    """Every shipped case loads as shipped, and with the adaptive macro step ticking at its
    largest micro-step."""
    for name, _ in shipped_cases():
        c = load_case(name)
        tick = max(c.solver.dt, *(s.dt_max or 0 for s in (c.cosim.upper, c.cosim.lower)))
        soil = [f"foundation.dt={tick}"] if c.foundation.type == "soil" else []
        load_case(name, ["cosim.adaptive=true", f"cosim.H_min={tick}", *soil])


def test_output_dt_cap_warned_in_check():
    capped = cli("check", "cosim.adaptive=true")
    assert capped.exit_code == 0
    assert ("warning: adaptive macro steps end on output times: H <= output.dt = 1e-05 s; raise "
            "output.dt to let H reach cosim.H_max = 0.001 s") in capped.output
    for sets in (("cosim.adaptive=true", "output.dt=1e-3"), ("output.dt=1e-5",)):
        res = cli("check", *sets)
        assert res.exit_code == 0 and "warning" not in res.output, res.output


def test_adaptive_run_records_macro_steps(tmp_path):
    """A 4 ms run with output.dt = 1 ms: rows on the exact output grid up to t_end, per row the
    H that ended it (whole ticks, <= output.dt) and the cumulative rejections; the totals as
    attributes and in the summary; the cap warned at the start."""
    out = tmp_path / "a.nc"
    res = cli("run", "cosim.adaptive=true", "cosim.extrapolation=1", "cosim.H_max=2e-3",
              "output.dt=1e-3", *SHORT, extra=("-o", str(out), "--no-plot"))
    assert res.exit_code == 0, res.output
    assert "raise output.dt to let H reach cosim.H_max = 0.002 s" in res.output
    with open_result(out) as ds:
        t, H = ds["time"].values, ds["macro_step"].values
        rejected, a = ds["rejected_macro_steps"].values, dict(ds.attrs)
    np.testing.assert_allclose(t, np.arange(5) * 1e-3, rtol=0, atol=1e-15)
    assert a["completed_until"] == pytest.approx(0.004, abs=1e-15)
    assert H[0] == 0 and np.all(H[1:] > 0) and np.all(H <= 1e-3 * (1 + 1e-12))
    np.testing.assert_allclose(H / 1e-6, np.round(H / 1e-6), rtol=0, atol=1e-6)
    assert np.all(np.diff(rejected) >= 0) and rejected[-1] == a["macro_steps_rejected"] > 0
    n, lo, mean, hi = (a[f"macro_step{k}"] for k in ("s_accepted", "_min", "_mean", "_max"))
    assert n * mean == pytest.approx(0.004, rel=1e-12)
    assert 1e-6 <= lo <= min(H[1:]) and max(H) <= hi <= 1e-3 and lo < mean < hi
    assert f"{n} macro steps ({rejected[-1]} rejected), H min/mean/max = " in a["status_message"]
