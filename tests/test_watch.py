"""Run-end warnings: the chattering shipped case says so, the stable ones do not."""
import pytest

from railcosim.io.case import load_case
from railcosim.io.results import open_result
from railcosim.runs import simulate

SHORT = ["solver.t_end=0.02", "output.dt=1e-4", "output.snapshot_times=[]"]


@pytest.mark.parametrize("name, chatters", [
    ("paper/wheel_rigid_cosim_WR_XT_J", True),    # Jacobi X-T 'held' at H = 1e-4 s
    ("paper/wheel_rigid_cosim_WR_XT_GS", False),
    ("paper/wheel_rigid_cosim_WR_XX_J", False),
    ("paper/wheel_rigid_cosim_RS_XX_GS", False),
])
def test_contact_opening_is_reported(tmp_path, name, chatters):
    out = simulate(load_case(name, SHORT), tmp_path / "r.nc")
    with open_result(out) as ds:
        warning = ds.attrs.get("warning", "")
        opened = (ds["contact_force"].values <= 0).any()
    assert ("contact opened" in warning) == chatters == bool(opened), warning


def test_unconverged_iterations_are_reported(tmp_path):
    c = load_case("paper/wheel_rigid_cosim_WR_XT_J",
                  SHORT + ["cosim.iterations.max=2", "cosim.iterations.tolerance=1e-12"])
    with open_result(simulate(c, tmp_path / "r.nc")) as ds:
        assert "above cosim.iterations.tolerance" in ds.attrs["warning"]


def test_contact_opening_advice_fits_the_scheme(tmp_path):
    """A chattering Gauss-Seidel run is not advised to use Gauss-Seidel (Jacobi is, above)."""
    at = ["cosim.macro_step=3e-4", "output.dt=3e-4", "cosim.check_stability=false"]
    warnings = {}
    for name in ("paper/wheel_rigid_cosim_WR_XT_GS", "paper/wheel_rigid_cosim_WR_XT_J"):
        out = simulate(load_case(name, SHORT + at), tmp_path / f"{name[-2:]}.nc")
        with open_result(out) as ds:
            warnings[name[-2:]] = ds.attrs.get("warning", "")
    assert "contact opened" in warnings["GS"] and "contact opened" in warnings["_J"]
    assert "gauss_seidel" not in warnings["GS"] and "gauss_seidel" in warnings["_J"]
