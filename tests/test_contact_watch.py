"""Issue 11, requirement 6: a co-simulation that loses the contact says so at the end."""
import pytest

from railcosim.io.case import load_case
from railcosim.io.results import open_result
from railcosim.runs import simulate
from railcosim.runs.contact_watch import BAND, contact_warning, watch

SHORT = ["solver.t_end=0.03", "solver.dt=1e-5", "output.snapshot_times=[]"]


def test_counts_and_sentence():
    c = {}
    for f in ([100.0], [0.0], [160.0], [120.0]):
        watch(c, f, 100.0)
    assert (c["contact_rows"], c["contact_opened"], c["contact_outside"]) == (4, 1, 2)
    assert c["contact_peak"] == 160
    text = contact_warning(c, 100.0)
    assert "opened in 25.0%" in text and "in 50.0% of the 4" in text and "peak 0 kN" in text
    assert contact_warning({"contact_rows": 3, "contact_opened": 0, "contact_outside": 0},
                           100.0) == ""
    assert BAND == 0.5


@pytest.mark.parametrize("scheme, warns", [("J", True), ("GS", False)])
def test_unstable_jacobi_warns_stable_gauss_seidel_does_not(tmp_path, scheme, warns):
    """W/R X-T 'held' at H = 1e-4 s: Jacobi loses the contact (the paper's Fig. 8), GS not."""
    case = load_case(f"paper/wheel_rigid_cosim_WR_XT_{scheme}", SHORT)
    assert case.cosim.feedthrough == "held" and case.cosim.macro_step == 1e-4
    with open_result(simulate(case, tmp_path / "r.nc")) as ds:
        assert ds.attrs["status"] == "completed"
        warning = ds.attrs.get("warning", "")
    assert ("possibly unstable" in warning) == warns, warning
    assert ("UNSTABLE" in case.title) == warns  # the shipped case says what it shows
