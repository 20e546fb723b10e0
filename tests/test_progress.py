"""Issue 11, requirement 4: set-up stages, a progress line every ~10 s off a terminal, --quiet."""
from typer.testing import CliRunner

from railcosim.cli import app
from railcosim.io.progress import ProgressReport

SHORT = ["solver.t_end=0.002", "solver.dt=1e-5", "output.dt=1e-4", "output.snapshot_times=[]"]


def test_lines_every_interval_with_rate_and_eta():
    now = [100.0]
    lines = []
    p = ProgressReport(lines.append, t_end=1.0, every=10.0, clock=lambda: now[0])
    p.stage("assembly")
    now[0] = 102.0
    p(0.0)  # the first call: the rate is measured from here
    for wall, t in ((105.0, 0.1), (112.5, 0.25), (115.0, 0.3), (122.5, 0.5)):
        now[0] = wall
        p(t)
    assert lines[0] == "[   0.0 s] assembly"
    assert lines[1:] == [
        "[  12.5 s] t = 0.25 s of 1 s (25%), 0.0238 s simulated per s, ETA 32 s",
        "[  22.5 s] t = 0.5 s of 1 s (50%), 0.0244 s simulated per s, ETA 20 s"]


def test_bar_instead_of_lines():
    drawn, lines = [], []
    p = ProgressReport(lines.append, 1.0, bar=drawn.append)
    p(0.5)
    assert drawn == [0.5] and lines == []


def test_run_prints_stages_and_quiet_prints_nothing(tmp_path):
    sets = [a for s in SHORT for a in ("--set", s)]
    res = CliRunner().invoke(app, ["run", "-o", str(tmp_path / "a.nc"), "--no-plot", *sets])
    assert res.exit_code == 0, res.output
    assert "] assembly and static equilibrium" in res.output and "] time stepping" in res.output
    res = CliRunner().invoke(app, ["run", "paper/wheel_rigid_cosim_WR_XT_GS", "-o",
                                   str(tmp_path / "b.nc"), "--no-plot", "--quiet", *sets])
    assert res.exit_code == 0 and res.output == ""
    assert (tmp_path / "b.nc").exists()
