"""Issue 10: a run whose coupling residual or whose energy created at the cut grows says so at
its end, with the quantity and the time; stable shipped cases do not."""
import numpy as np
import pytest

from railcosim.io.case import load_case
from railcosim.io.results import open_result
from railcosim.runs import simulate
from railcosim.runs.watch import verdict

BAY = 0.6 / (300 / 3.6)  # s: the wheel passes a sleeper bay (the swing's period)


def test_growth_driven_by_the_macro_step_is_reported_with_its_time(tmp_path):
    """R/S X–T Jacobi at H = 3e-4 s (stable at 1e-4 s): the contact never opens, the swing,
    the residual and the created power grow; both new warnings name the quantity and a time
    in the second half, no later than a sleeper bay after the recorded contact force first
    shows the growth (its swing above twice its second-quarter peak)."""
    t_end, H = 0.1, 3e-4
    c = load_case("paper/wheel_rigid_cosim_RS_XT_J", [
        f"solver.t_end={t_end}", "solver.dt=1e-5", f"cosim.macro_step={H}", f"output.dt={H}",
        "output.snapshot_times=[]", "cosim.check_stability=false"])
    with open_result(simulate(c, tmp_path / "r.nc")) as ds:
        a = dict(ds.attrs)
        t, f = ds["time"].values, ds["contact_force"].values[:, 0]
    w = a["warning"]
    assert "contact opened" not in w
    assert "coupling residual of railpad.force grew" in w and "coupling created" in w, w
    assert verdict(a)[0] == "unstable"
    swing = np.abs(f - c.static_wheel_load)
    early = swing[(t > t_end / 4) & (t <= t_end / 2)].max()
    t_force = t[(t > t_end / 2) & (swing > 2 * early)][0]
    for key in ("watch_first_residual", "watch_first_energy"):
        first = a[key] * 1e-9
        assert t_end / 2 < first <= t_force + BAY, (key, first, t_force)
        assert f"t = {first:.6g} s" in w


@pytest.mark.parametrize("name, sets", [
    ("paper/wheel_rigid_cosim_RS_XT_GS", ()),   # creates energy steadily (f' dx^2 / 2 a step)
    ("paper/wheel_rigid_cosim_RS_XT_J", ()),
    ("paper/wheel_rigid_cosim_RS_XX_J", ()),
    ("paper/wheel_rigid_cosim_WR_XX_J", ()),
    ("paper/wheel_rigid_cosim_WR_XT_GS", ("cosim.extrapolation=1",)),
])
def test_stable_runs_raise_no_growth_warning(tmp_path, name, sets):
    c = load_case(name, ["solver.t_end=0.04", "solver.dt=1e-5", "output.snapshot_times=[]",
                         "output.dt=1e-4", *sets])
    with open_result(simulate(c, tmp_path / "r.nc")) as ds:
        a = dict(ds.attrs)
    assert a.get("warning", "") == "" and verdict(a) == ("stable", ""), a.get("warning")
    assert a["watch_energy_reference"] > 0 and a["watch_residual_early"] > 0
