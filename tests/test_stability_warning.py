"""The check before a run: the map's verdict on the run's own configuration at its H."""
import pytest
from typer.testing import CliRunner

from railcosim.cli import app
from railcosim.io.case import load_case
from railcosim.runs.stability import run_warning


@pytest.mark.parametrize("name, unstable", [
    ("paper/wheel_rigid_cosim_WR_XT_J", True),    # Jacobi X-T 'held' at H = 1e-4 s (Fig. 8)
    ("paper/wheel_rigid_cosim_WR_XT_GS", False), ("paper/wheel_rigid_cosim_WR_XX_J", False),
    ("paper/wheel_rigid_cosim_WR_XX_GS", False), ("paper/wheel_rigid_cosim_RS_XT_J", False),
    ("paper/wheel_rigid_cosim_RS_XT_GS", False), ("paper/wheel_rigid_cosim_RS_XX_J", False),
    ("paper/wheel_rigid_cosim_RS_XX_GS", False)])
def test_shipped_cases(name, unstable):
    """Only the paper's unstable shipped case is called unstable (its run chatters:
    test_watch, test_stability.test_map_agrees_with_runs)."""
    note = run_warning(load_case(name))
    assert (note is not None) == unstable, note
    if unstable:
        assert "unstable at H = 0.0001 s" in note and "\n" not in note


def test_skipped_when_not_applicable():
    base = "paper/wheel_rigid_cosim_WR_XT_J"
    for extra in (["cosim.check_stability=false"], ["solver.method='monolithic'"],
                  ["cosim.adaptive=true"], ["cosim.iterations.max=20"]):
        assert run_warning(load_case(base, extra)) is None


def test_unstable_at_a_larger_macro_step():
    """The stable Gauss-Seidel W/R X-T case becomes unstable beyond the map's largest stable
    H (1.2e-4 s, benchmarks/stability_results.md)."""
    assert run_warning(load_case("paper/wheel_rigid_cosim_WR_XT_GS",
                                 ["cosim.macro_step=5e-4"])) is not None


@pytest.mark.parametrize("extra, t_end, warned", [
    ([], 0.005, True), (["cosim.check_stability=false"], 0.005, False), ([], 0.0005, False)])
def test_run_warns_before_stepping(tmp_path, extra, t_end, warned):
    """One ``warning:`` line before the run's output (``wrote``), none when switched off, nor
    for a run too short for the growth to compound (5 macro steps at about 1.07x each: below
    the run's own growth criterion; 50 macro steps: far above it)."""
    args = ["run", "paper/wheel_rigid_cosim_WR_XT_J", "-o", str(tmp_path / "r.nc"), "--no-plot",
            "--set", f"solver.t_end={t_end}", "--set", "output.snapshot_times=[]"]
    for e in extra:
        args += ["--set", e]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    lines = [ln for ln in res.output.splitlines() if "stability map" in ln]
    assert len(lines) == int(warned)
    checking = [ln for ln in res.output.splitlines() if "stability check at H" in ln]
    assert len(checking) == (not extra)  # the check announced as a stage when it runs
    if warned:
        assert lines[0].startswith("warning:")
        assert res.output.index("stability map") < res.output.index("wrote")
