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
    ("[track]\nsleepers = 81\n", (), "track.sleepers: unknown key"),
    ("[solver]\ndt = 'fast'\n", (), "solver.dt: Input should be a valid number"),
    ("[vehicle]\ntype = 'wheel'\nmass = -10.0\n", (), "vehicle.mass: Input should be greater than 0"),
    ("[track]\nrailpad_stiffness = -1.0\n", (), "track.railpad_stiffness: Input should be greater than 0"),
    ("[track.rail]\nyoung_modulus = 0\n", (), "track.rail.young_modulus: Input should be greater than 0"),
    ("[solver]\ndt = 0.5\nt_end = 0.25\n", (), "solver.dt: 0.5 s is larger than solver.t_end"),
    ("", ("solver.t_end=1.0",), "motion: the vehicle runs from"),
    ("", ("output.snapshot_times=[0.3]",), "output.snapshot_times: 0.3 s outside"),
    ("[vehicle]\ntype = 'bus'\n", (), "vehicle: Input tag 'bus' found using 'type' does not match"),
    ("[solver\n", (), "not valid TOML"),
    ("", ("solverdt",), "expected KEY=VALUE"),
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


def test_run_writes_result_and_plot(tmp_path):
    out = tmp_path / "r.nc"
    res = runner.invoke(app, ["run", "-o", str(out), "--set", "solver.t_end=0.21",
                              "--set", "solver.dt=1e-5", "--set", "output.dt=1e-4"])
    assert res.exit_code == 0, res.output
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
    res = runner.invoke(app, ["run", "paper/wheel_rigid_cosim_WR_XT_GS.toml", "-o", str(co), *common,
                              "--set", "cosim.upper.dt_max=1e-5", "--set", "cosim.lower.dt_max=1e-5"])
    assert res.exit_code == 0, res.output
    with open_result(co) as ds:
        assert "coupling_contact_force" in ds and "micro_steps_upper" in ds
        assert int(ds["micro_steps_lower"].values[-1]) == 10  # H = 1e-4 s of 1e-5 s micro-steps
    res = runner.invoke(app, ["compare", str(mono), str(co), "--plot", str(tmp_path / "cmp.png")])
    assert res.exit_code == 0 and "rail_deflection" in res.output, res.output
    assert (tmp_path / "cmp.png").stat().st_size > 10_000
