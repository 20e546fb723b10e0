"""Issue 10, requirements 3 and 4: the fig10 instability criterion on the runs' recorded watch
quantities, the map-vs-runs agreement, and ``reproduce beyond`` on a tiny configuration."""
import numpy as np
import pytest
import xarray as xr

from railcosim.beyond import Setup, beyond
from railcosim.io.case import load_case
from railcosim.io.results import open_result
from railcosim.mapcheck import agreement, run_verdicts
from railcosim.runs import simulate
from railcosim.runs.watch import GROWTH, SWING_FLOOR, verdict

SHORT = ["solver.t_end=0.03", "solver.dt=1e-5", "output.snapshot_times=[]"]


@pytest.mark.parametrize("name, expected", [
    ("paper/wheel_rigid_cosim_WR_XT_J", "unstable"),   # chatters: contact opens (Fig. 8)
    ("paper/wheel_rigid_cosim_WR_XT_GS", "stable"),
    ("paper/wheel_rigid_cosim_WR_XX_J", "stable"),
])
def test_fig10_criterion_on_shipped_cases(tmp_path, name, expected):
    out = simulate(load_case(name, SHORT), tmp_path / "r.nc")
    with open_result(out) as ds:
        attrs = dict(ds.attrs)
        opened = int((ds["contact_force"].values <= 0).sum())
    word, why = verdict(attrs)
    assert word == expected, why
    assert attrs["watch_macro_steps"] == 300  # 0.03 s / 1e-4 s, all recorded
    v, _, fraction, growth = run_verdicts([str(out)])
    assert v[0] == (1 if expected == "stable" else -1)
    assert (fraction[0] > 0) == (expected == "unstable") == (opened > 0)
    assert np.isfinite(growth[0])


def test_verdict_of_attributes():
    base = {"status": "completed", "watch_macro_steps": 100, "watch_contact_opened": 0,
            "watch_swing_early": 1000, "watch_swing_late": 1000}
    assert verdict(base) == ("stable", "")
    grown = {**base, "watch_swing_late": int(1000 * GROWTH) + 1}
    assert verdict(grown)[0] == "unstable" and "swing grew" in verdict(grown)[1]
    # a swing that grew but stays below SWING_FLOOR of F0 (a run shorter than a sleeper bay)
    late = int(1000 * GROWTH) + 1
    small = {**grown, "watch_static": int(late / (SWING_FLOOR * 1e3)) + 1}
    big = {**grown, "watch_static": int(late / (SWING_FLOOR * 1e3)) - 1}
    assert verdict(small) == ("stable", "") and verdict(big)[0] == "unstable"
    opened = {**base, "watch_contact_opened": 5}
    assert verdict(opened) == ("unstable", "contact opened in 5.0% of the macro steps")
    assert verdict({"status": "diverged"}) == ("unstable", "diverged")
    assert verdict({"status": "completed"})[0] == "unknown"  # no watch quantities recorded


def test_agreement_rules():
    map_v = np.array([[-1, -1, 1, 1, 1, 0]])
    run_v = np.array([[-1, 1, 1, 1, -1, -1]])
    err = np.array([[np.inf, 0.01, 0.01, 0.2, 0.01, 0.01]])
    assert agreement(map_v, run_v, err).tolist() == [[1, -1, 1, -1, -1, 0]]


@pytest.mark.slow
@pytest.mark.usefixtures("mkl_one_thread")  # its soil part (conftest.py)
def test_beyond_writes_its_files(tmp_path):
    """Every part on a tiny configuration (0.01 s, H = 1e-4 s, one adaptive tolerance, 5 ms of
    soil at dt = 0.5 ms, two steps per macro step, a one-H one-position map of order 0): its
    PNGs and the netCDF of its numbers.  (At 0.01 s explicit Jacobi's error is 0.096, IQN-ILS's
    1.2e-6; at 0.02 s 0.12 and 1e-6.)"""
    s = Setup(True, (1e-4,), (1e-4, 2e-4), (1e-2,), soil_t_end=0.005, soil_dt=5e-4,
              map_H=(1e-4,), map_positions=1, map_orders=(0,), t_end=0.01)
    lines = beyond(tmp_path, True, lambda m: None, s)
    for name in ("beyond_a.png", "beyond_b.png", "beyond_c.png", "beyond_d.png",
                 "beyond_map.png", "beyond_map.nc", "beyond.nc"):
        assert (tmp_path / name).stat().st_size > 0, name
    with xr.open_dataset(tmp_path / "beyond.nc") as ds:
        err, passes = ds["a_error"].values, ds["a_passes"].values
        assert list(ds["a_variant"].values)[-1] == "IQN-ILS"
        assert ds["b_error"].shape == (2, 4, 1)
        assert np.all(ds["c_adaptive_steps"].values > 0)
        assert np.all(np.isfinite(ds["d_from_monolithic"].values))
    # the chattering explicit Jacobi of Fig. 8 against the same step iterated by IQN-ILS
    assert passes[0] == 1 and passes[-1] > 1
    assert err[-1] < err[0] / 10, err
    assert any(line.startswith("beyond (e)") for line in lines)
