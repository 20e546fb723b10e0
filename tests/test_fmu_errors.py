"""Bad FMUs as a side: one clear line naming the FMU and the variable or call, exit code 2
before the run; an FMU failing mid-run stops the run with exit code 3 and its partial result."""
from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from typer.testing import CliRunner

from railcosim.cli import app
from railcosim.io.results import open_result

pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")

runner = CliRunner()
SETS = ("solver.method='cosim'", "solver.dt=1e-5", "solver.t_end=0.002", "output.dt=1e-4",
        "output.snapshot_times=[0.001]", "cosim.split='wheel_rail'", "cosim.coupling='X-T'",
        "output.checkpoint_interval=0")


def cli(*args: str, sets=SETS):
    return runner.invoke(app, [*args, *(a for s in sets for a in ("--set", s))])


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("good") / "lower.fmu"
    r = cli("fmu", "paper/wheel_rigid_monolithic", "--side", "lower", "-o", str(out))
    assert r.exit_code == 0, r.output
    return out


def edited(good: Path, out: Path, rename=None, edit=None) -> Path:
    """A copy of ``good`` with entries renamed (``rename(name) -> name``) or their bytes edited
    (``edit(name, data) -> data``)."""
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            name = rename(item.filename) if rename else item.filename
            dst.writestr(name, edit(item.filename, data) if edit else data)
    return out


def xml_edit(old: bytes, new: bytes):
    def edit(name, data):
        if name == "modelDescription.xml":
            assert old in data
            return data.replace(old, new)
        return data
    return edit


def one_error_line(result, *words: str) -> str:
    assert result.exit_code == 2, result.output
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in result.output, result.output
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def bad_fmu(kind: str, good: Path, tmp: Path) -> Path:
    p = tmp / f"{kind}.fmu"
    if kind == "random_bytes":
        p.write_bytes(os.urandom(4096))
    elif kind == "truncated_zip":
        p.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    elif kind == "other_platform":
        edited(good, p, rename=lambda n: n.replace("binaries/linux64", "binaries/darwin64").replace(
            ".so", ".dylib"))
    elif kind == "model_exchange_only":
        edited(good, p, edit=xml_edit(b"<CoSimulation ", b"<ModelExchange "))
    elif kind == "fmi_version":
        edited(good, p, edit=xml_edit(b'fmiVersion="2.0"', b'fmiVersion="1.0"'))
    elif kind == "no_instance":  # its slave cannot start (here: the case it carries is gone)
        edited(good, p, edit=lambda n, d: b"{}" if n == "resources/railcosim_side.json" else d)
    return p


@pytest.mark.parametrize("kind,words", [
    ("missing", ("no such FMU file",)),
    ("random_bytes", ("not an FMU",)),
    ("truncated_zip", ("not an FMU",)),
    ("other_platform", ("no binary for this platform", "darwin64")),
    ("model_exchange_only", ("model exchange only",)),
    ("fmi_version", ("FMI version 1.0",)),
    ("no_instance", ("fmi2Instantiate failed", "FMU log")),
])
def test_bad_fmu_is_one_line_before_the_run(good, tmp_path, kind, words):
    p = bad_fmu(kind, good, tmp_path) if kind != "missing" else tmp_path / "none.fmu"
    for command in ("check", "run"):
        args = (command, "paper/wheel_rigid_monolithic") + (
            ("-o", str(tmp_path / "r.nc")) if command == "run" else ())
        line = one_error_line(cli(*args, sets=(*SETS, f"cosim.lower.fmu='{p}'")),
                              "cosim.lower.fmu", p.name, *words)
        assert line
    assert not (tmp_path / "r.nc").exists()  # nothing ran


@pytest.mark.parametrize("fmu_map,words", [
    ("{Fz = 'contact.b.x'}", ("no variable 'Fz'", "contact_force[1]")),
    ("{contact_force = 'contact.force'}", ("needs the output 'contact.b.x'",)),
    ("{'contact_force[1]' = 'contact.force', 'contact_b_x[1]' = 'contact.b.x[2]'}",
     ("no FMU output mapped to 'contact.b.x[1]'",)),
])
def test_variable_map_naming_missing_variables(good, tmp_path, fmu_map, words):
    r = cli("check", "paper/wheel_rigid_monolithic",
            sets=(*SETS, f"cosim.lower.fmu='{good}'", f"cosim.lower.fmu_map={fmu_map}"))
    one_error_line(r, "cosim.lower.fmu", good.name, *words)


def test_fmu_without_state_handling_and_checkpoints(good, tmp_path):
    p = edited(good, tmp_path / "nostate.fmu",
               edit=xml_edit(b'canGetAndSetFMUstate="true"', b'canGetAndSetFMUstate="false"'))
    r = cli("check", "paper/wheel_rigid_monolithic",
            sets=(*SETS[:-1], f"cosim.lower.fmu='{p}'"))
    one_error_line(r, "cosim.lower.fmu", "nostate.fmu", "output.checkpoint_interval = 0")


FAILING_SLAVE = b'''
    def do_step(self, current_time, step_size):
        if current_time >= 0.001 - 1e-12:
            raise RuntimeError("injected failure at t = 1 ms")
        return super().do_step(current_time, step_size)
'''


def test_fmu_error_status_mid_run_keeps_the_partial_result(good, tmp_path):
    """An FMU whose fmi2DoStep fails at t = 1 ms (edited slave module): exit code 3, one line
    naming the FMU and the call, the rows up to the failure on disk, status 'diverged'."""
    def edit(name, data):
        return data + FAILING_SLAVE if name == "resources/railcosim_side.py" else data
    p = edited(good, tmp_path / "failing.fmu", edit=edit)
    out = tmp_path / "r.nc"
    args = ["run", "paper/wheel_rigid_monolithic", "-o", str(out), "--no-plot"]
    for s in (*SETS, f"cosim.lower.fmu='{p}'"):
        args += ["--set", s]
    # a fresh process: the FMU's slave module must not be the one already imported here
    r = subprocess.run([sys.executable, "-m", "railcosim.cli", *args], capture_output=True,
                       text=True, env={**os.environ, "COLUMNS": "200"}, timeout=300)
    assert r.returncode == 3, r.stdout + r.stderr
    assert "Traceback" not in r.stderr
    msg = [ln for ln in r.stderr.splitlines() if "diverged" in ln]
    assert len(msg) == 1 and "failing.fmu" in msg[0] and "fmi2DoStep" in msg[0], r.stderr
    with open_result(out) as ds:
        assert ds.attrs["status"] == "diverged"
        t = ds["time"].values
    assert 0.0009 <= t[-1] < 0.001 + 1e-9 and len(t) >= 10


def test_fmu_command_keeps_an_existing_file(good, tmp_path):
    out = tmp_path / "side.fmu"
    out.write_bytes(b"user data")
    args = ("fmu", "paper/wheel_rigid_monolithic", "--side", "upper", "-o", str(out))
    one_error_line(cli(*args), "--out", "exists", "--overwrite")
    assert out.read_bytes() == b"user data"
    one_error_line(cli("fmu", "paper/wheel_rigid_monolithic", "--side", "middle", "-o",
                       str(tmp_path / "x.fmu")), "--side: unknown 'middle'")
    r = cli(*args, "--overwrite")
    assert r.exit_code == 0, r.output
    assert zipfile.is_zipfile(out) and not list(tmp_path.glob(".*part*"))


def test_case_file_names_its_fmu_relative_to_itself(good, tmp_path, monkeypatch):
    folder = tmp_path / "project"
    folder.mkdir()
    (folder / "lower.fmu").write_bytes(good.read_bytes())
    (folder / "case.toml").write_text('[cosim.lower]\nfmu = "lower.fmu"\n')
    monkeypatch.chdir(tmp_path)  # elsewhere: the path is the case file's
    r = cli("check", str(folder / "case.toml"))
    assert r.exit_code == 0 and r.output.startswith("ok"), r.output
    (folder / "lower.fmu").unlink()
    one_error_line(cli("check", str(folder / "case.toml")), str(folder / "lower.fmu"),
                   "no such FMU file")
