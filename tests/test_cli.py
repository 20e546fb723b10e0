"""Command line: bad case files give one clear message and exit code 2; a run writes files."""
from pathlib import Path

import pytest
from typer.testing import CliRunner

from railcosim.cli import app
from railcosim.io.results import open_result

runner = CliRunner()


def check(tmp_path, text: str, *sets: str):
    p = tmp_path / "case.toml"
    p.write_text(text)
    args = ["check", str(p)]
    for s in sets:
        args += ["--set", s]
    return runner.invoke(app, args)


@pytest.mark.parametrize("text, sets, expected", [
    ("[track]\nsleepers = 81\n", (), "track.sleepers: unknown key; did you mean 'n_sleepers'?"),
    ("[solvr]\n", (), "solvr: unknown key; did you mean 'solver'?"),
    ("[vehicle]\ntype = 'wheel'\nmas = 1.0\n", (), "vehicle.mas: unknown key; did you mean 'mass'"),
    ("", ("output.sleepers=[1, 1]",), "output.sleepers: [1, 1] (allowed: 'all', 'every N' with"),
    ("", ("output.sleepers='every 0'",), "output.sleepers: 'every 0' (allowed: 'all', 'every N'"),
    ("", ("output.sleepers=[81]",), "indices 0 .. 80 = track.n_sleepers - 1"),
    ("", ("output.significant_digits=2",), "output.significant_digits: Input should be greater"),
    ("[solver]\ndt = 'fast'\n", (), "solver.dt: Input should be a valid number"),
    ("[vehicle]\ntype = 'wheel'\nmass = -10.0\n", (),
     "vehicle.mass: Input should be greater than or equal to 0.001 (allowed: 0.001 <= mass <= "
     "1e+06 kg)"),
    ("[track]\nrailpad_stiffness = -1.0\n", (),
     "track.railpad_stiffness: Input should be greater than or equal to 1 (allowed: 1 <= "
     "railpad_stiffness"),
    ("[track.rail]\nyoung_modulus = 0\n", (),
     "track.rail.young_modulus: Input should be greater than or equal to 1000000"),
    ("[solver]\ndt = 0.5\nt_end = 0.25\n", (), "solver.dt: 0.5 s is larger than solver.t_end"),
    ("", ("solver.t_end=1.0",), "motion: the vehicle runs from"),
    ("", ("output.snapshot_times=[0.3]",), "output.snapshot_times: 0.3 s outside"),
    ("[vehicle]\ntype = 'bus'\n", (), "vehicle: Input tag 'bus' found using 'type' does not match"),
    ("[solver\n", (), "not valid TOML"),
    ("", ("solverdt",), "expected KEY=VALUE"),
    ("", ("=3",), "--set =3: empty key name"),
    ("", ("foundation.type='soil'", "solver.method='two_step'",
          "foundation.probes=[{name='far', x=30, y=40.0}]"),
     "foundation.probes.0: 'far' at (x, y) = (30, 40) m is 40.4 m from the kernel's centre"),
    ("", ("foundation.type='soil'", "solver.method='two_step'",
          "foundation.probes=[{name='a', x=24.0}, {name='a', x=25.0}]"),
     "foundation.probes: names must be unique"),
    ("", ("foundation.probes=[{name='no space', x=24.0}]",),
     "foundation.probes.0.name: String should match"),
    ("", ("foundation.type='soil'", "solver.method='two_step'", "foundation.target_frequency=200"),
     "more than foundation.max_dofs = 800,000; lower foundation.target_frequency (200 Hz)"),
    ("", ("solver..dt=3",), "empty key name in 'solver..dt'"),
])
def test_bad_case_exit_code_2_and_message(tmp_path, text, sets, expected):
    res = check(tmp_path, text, *sets)
    assert res.exit_code == 2, res.output
    assert expected in res.output
    assert "Traceback" not in res.output


def test_missing_case_file():
    res = runner.invoke(app, ["check", "does/not/exist.toml"])
    assert res.exit_code == 2 and "no such case file" in res.output


def test_check_ok_builtin():
    res = runner.invoke(app, ["check", "paper/halfcar_rigid_monolithic.toml"])
    assert res.exit_code == 0 and res.output.startswith("ok: halfcar")
    res = runner.invoke(app, ["check"])  # what `railcosim run` runs without a case
    assert res.exit_code == 0 and res.output.startswith("ok: wheel"), res.output


@pytest.mark.parametrize("sets, said", [
    ((), "; dt = 1e-06 s; "),  # the shipped case: both sides at dt_max = 1e-6 s
    (("solver.dt=2e-6",), "; dt = 1e-06 s (cosim.upper/lower.dt_max; solver.dt = 2e-06 s unused)"),
    (("cosim.lower.dt_max=2e-6",), "; dt = upper 1e-06 s, lower 2e-06 s; "),
])
def test_check_names_the_micro_steps_used(sets, said):
    args = ["check", "paper/wheel_rigid_cosim_WR_XT_GS"]
    for s in sets:
        args += ["--set", s]
    res = runner.invoke(app, args)
    assert res.exit_code == 0 and said in res.output.replace("\n", ""), res.output


@pytest.mark.parametrize("name, sets, said", [
    ("paper/wheel_rigid_monolithic", ("cosim.adaptive=true",),
     "warning: cosim.adaptive set, not used: solver.method = 'monolithic'"),
    ("paper/wheel_rigid_cosim_WR_XT_J", ("cosim.iterations.acceleration='aitken'",),
     "warning: cosim.iterations.acceleration set, not used: cosim.iterations.max = 1"),
    ("paper/wheel_rigid_cosim_WR_XT_J", ("cosim.iterations.acceleration='aitken'",
                                         "cosim.iterations.max=3"), None),
    ("paper/wheel_medium_two_step", (), None),  # the two-step model uses [cosim]
])
def test_check_warns_of_fields_not_used(name, sets, said):
    args = ["check", name]
    for s in sets:
        args += ["--set", s]
    res = runner.invoke(app, args)
    out = res.output.replace("\n", "")
    assert res.exit_code == 0, out
    assert (said in out) if said else "warning" not in out, out


def test_run_writes_result_and_plot(tmp_path):
    out = tmp_path / "r[b].nc"  # square brackets are text, not console markup
    res = runner.invoke(app, ["run", "-o", str(out), "--set", "solver.t_end=0.21",
                              "--set", "solver.dt=1e-5", "--set", "output.dt=1e-4"])
    assert res.exit_code == 0, res.output
    assert f"wrote {out}" in res.output.replace("\n", "")
    assert out.with_suffix(".png").stat().st_size > 10_000
    with open_result(out) as ds:
        assert ds.attrs["status"] == "completed"
        assert ds.attrs["completed_until"] == pytest.approx(0.21)
        assert ds["rail_deflection"].sizes["snapshot_time"] == 1
        assert ds["contact_force"].attrs["units"] == "N"


CASES = sorted((Path(__file__).parents[1] / "src" / "railcosim" / "cases").rglob("*.toml"))


@pytest.mark.parametrize("path", CASES, ids=[p.name for p in CASES])
def test_shipped_cases_validate(path):
    res = runner.invoke(app, ["check", str(path)])
    assert res.exit_code == 0, res.output


def test_cosim_run_and_compare(tmp_path):
    common = ["--set", "solver.t_end=0.21", "--set", "solver.dt=1e-5", "--set", "output.dt=1e-4",
              "--no-plot"]
    mono, co = tmp_path / "m.nc", tmp_path / "c.nc"
    assert runner.invoke(app, ["run", "-o", str(mono), *common]).exit_code == 0
    res = runner.invoke(app, ["run", "paper/wheel_rigid_cosim_WR_XT_GS.toml", "-o", str(co),
                              *common, "--set", "cosim.upper.dt_max=1e-5",
                              "--set", "cosim.lower.dt_max=1e-5"])
    assert res.exit_code == 0, res.output
    with open_result(co) as ds:
        assert "coupling_contact_force" in ds and "micro_steps_upper" in ds
        assert int(ds["micro_steps_lower"].values[-1]) == 10  # H = 1e-4 s of 1e-5 s micro-steps
    res = runner.invoke(app, ["compare", str(mono), str(co), "--plot", str(tmp_path / "cmp.png")])
    assert res.exit_code == 0 and "status completed" in res.output, res.output
    from railcosim.io.compare import compare_results
    snap = compare_results(mono, co)["rail_deflection"]["snapshots"]
    assert len(snap) == 1 and snap[0]["max_rel"] < 0.02  # GS W/R X-T, H = 1e-4 s
    assert (tmp_path / "cmp.png").stat().st_size > 10_000


def test_case_files_are_package_data():
    """The package-data patterns of pyproject.toml cover every shipped case (wheels ship them)."""
    import tomllib
    root = Path(__file__).parents[1]
    patterns = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-data"]["railcosim"]
    pkg = root / "src" / "railcosim"
    covered = {p for pat in patterns for p in pkg.glob(pat)}
    assert CASES and set(CASES) <= covered


def test_bad_result_path_gives_exit_2(tmp_path):
    bad = tmp_path / "bad.nc"
    bad.write_text("not netcdf")
    for args in (["plot", str(bad)], ["run", "-o", str(tmp_path / "no" / "r.nc")]):
        res = runner.invoke(app, args)
        assert res.exit_code == 2 and "Traceback" not in res.output, res.output


def test_interrupted_run_keeps_rows(tmp_path):
    """Ctrl-C (SIGINT) during a co-simulation: the file keeps the rows computed so far."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "int.nc"
    proc = subprocess.Popen(
        [sys.executable, "-m", "railcosim.cli", "run", "paper/wheel_rigid_cosim_WR_XT_GS.toml",
         "-o", str(out), "--no-plot", "--set", "output.flush_rows=50", "--set", "output.dt=1e-4",
         "--set", "cosim.macro_step=1e-5"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # wait until rows have been written (to the partial file)
        time.sleep(0.2)
        partial = list(tmp_path.glob("int.partial-*.nc"))
        if partial and partial[0].stat().st_size > 50_000:
            break
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=60)
    assert proc.returncode == 130
    with open_result(out) as ds:
        assert ds.attrs["status"] == "interrupted"
        assert ds.sizes["time"] > 1 and ds.attrs["completed_until"] > 0


def test_set_overrides_are_named_in_the_title():
    from railcosim.io.case import load_case, shipped_case

    path = shipped_case("paper/wheel_rigid_cosim_WR_XT_J.toml")
    plain = load_case(path)
    c = load_case(path, ["cosim.scheme='gauss_seidel'", "solver.dt=1e-5"])
    assert c.title == plain.title + " [set: cosim.scheme='gauss_seidel', solver.dt=1e-5]"
    assert load_case(path, ["title='mine'"]).title == "mine"


def test_check_reports_the_soil_size():
    res = runner.invoke(app, ["check", "paper/wheel_medium_GS.toml"])
    assert res.exit_code == 0, res.output
    n = int(res.output.split("soil about ")[1].split(" DOFs")[0].replace(",", ""))
    assert 90_000 < n < 130_000  # the mesh has 110 073 reduced DOFs


def test_version_cases_and_new(tmp_path):
    import railcosim
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0 and res.output.strip() == f"railcosim {railcosim.__version__}"
    res = runner.invoke(app, ["cases"])
    assert res.exit_code == 0
    listed = dict(line.split(None, 1) for line in res.output.splitlines())
    assert listed["paper/wheel_rigid_monolithic"].startswith("Single wheel, rigid foundation")
    assert len(listed) == len(list(Path(railcosim.__file__).parent.glob("cases/**/*.toml")))
    new = tmp_path / "mine.toml"
    res = runner.invoke(app, ["new", str(new), "--from", "paper/wheel_soft_GS"])
    assert res.exit_code == 0, res.output
    from railcosim.io.case import load_case
    assert load_case(new) == load_case("paper/wheel_soft_GS")
    new.write_text("# mine")
    res = runner.invoke(app, ["new", str(new), "--from", "paper/wheel_soft_GS"])
    assert res.exit_code == 2 and new.read_text() == "# mine"  # never overwritten unasked
    res = runner.invoke(app, ["new", str(new), "--from", "paper/wheel_soft_GS", "--overwrite"])
    assert res.exit_code == 0 and new.read_text() != "# mine"
    res = runner.invoke(app, ["new", str(tmp_path / "x.toml"), "--from", "paper/nope"])
    assert res.exit_code == 2 and "railcosim cases" in res.output


@pytest.mark.parametrize("command", ["run", "check", "plot", "compare", "reproduce", "cases",
                                     "new"])
def test_help_is_readable(command):
    res = runner.invoke(app, [command, "--help"], env={"COLUMNS": "100"})
    assert res.exit_code == 0
    assert "<bool>" not in res.output and "<list" not in res.output
    if command == "reproduce":
        from railcosim.reproduce import FIGURES
        assert all(name in res.output for name in FIGURES)


def test_quick_and_fine_rejected(tmp_path):
    res = runner.invoke(app, ["reproduce", "fig12", "--quick", "--fine", "--out", str(tmp_path)])
    assert res.exit_code == 2
    assert [ln for ln in res.output.splitlines() if ln.strip()] == [
        "error --quick and --fine exclude each other (coarser vs the paper's soil size); give one"]
    assert not any(tmp_path.iterdir())
