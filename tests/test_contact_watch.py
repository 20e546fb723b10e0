"""Issue 11, requirement 6: a co-simulation that loses the contact or whose contact force leaves
the band around its static value says so at the end, with the fraction and the peak."""
import numpy as np
import pytest

from railcosim.io.case import load_case
from railcosim.io.results import open_result
from railcosim.runs import simulate
from railcosim.runs.watch import BAND

SHORT = ["solver.t_end=0.03", "solver.dt=1e-5", "output.snapshot_times=[]"]


@pytest.mark.parametrize("scheme, warns", [("J", True), ("GS", False)])
def test_unstable_jacobi_warns_stable_gauss_seidel_does_not(tmp_path, scheme, warns):
    """W/R X-T 'held' at H = 1e-4 s: Jacobi loses the contact (the paper's Fig. 8), GS not."""
    case = load_case(f"paper/wheel_rigid_cosim_WR_XT_{scheme}", SHORT)
    assert case.cosim.feedthrough == "held" and case.cosim.macro_step == 1e-4
    with open_result(simulate(case, tmp_path / "r.nc")) as ds:
        assert ds.attrs["status"] == "completed"
        warning = ds.attrs.get("warning", "")
        f = ds["contact_force"].values[1:, 0]
    outside = np.abs(f - case.static_wheel_load) > BAND * case.static_wheel_load
    assert ("contact force left" in warning) == warns == bool(outside.any()), warning
    if warns:  # the fraction and the peak of the recorded rows
        assert f"in {outside.mean():.1%} of the {len(f)} recorded" in warning, warning
        assert f"peak {f.max() / 1e3:.0f} kN" in warning, warning
    assert ("UNSTABLE" in case.title) == warns  # the shipped case says what it shows


def test_cli_prints_the_warning_once(tmp_path):
    """`railcosim run` prints the run-end warning on its own line, not again in its summary."""
    from typer.testing import CliRunner

    from railcosim.cli import app
    args = ["run", "paper/wheel_rigid_cosim_WR_XT_J", "-o", str(tmp_path / "r.nc"), "--no-plot",
            "--set", "cosim.check_stability=false"]
    for s in SHORT:
        args += ["--set", s]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    text = res.output.replace("\n", "")
    assert text.count("the contact force left") == 1 and "warning: the wheel/rail" in text, text
