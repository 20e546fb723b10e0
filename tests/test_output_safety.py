"""Issue 8, output safety: no file destroyed, atomic writes, a global output grid, disk full,
signals, unwritable outputs, bad plot/compare targets, case differences in ``compare``."""
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

import railcosim
from railcosim.cli import app
from railcosim.io.case import load_case, resolve_case, shipped_case
from railcosim.io.results import ResultWriter, open_result
from railcosim.runs import simulate

runner = CliRunner()
SHORT = ["solver.t_end=0.002", "solver.dt=1e-5", "output.dt=1e-4", "output.snapshot_times=[0.001]"]
DIVERGES = ["solver.force_limit_factor=1.0001"]  # the dynamic force exceeds 1.0001 x static


def _sets(*overrides: str) -> list[str]:
    return [a for s in overrides for a in ("--set", s)]


def run_cli(*args: str, sets=SHORT):
    return runner.invoke(app, ["run", *args, *_sets(*sets)])


def _one_line_error(res, code: int) -> str:
    assert res.exit_code == code, res.output
    assert "Traceback" not in res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error")]
    assert len(errors) == 1, res.output
    return errors[0]


def _partials(folder: Path) -> list[Path]:
    return sorted(folder.glob("*.partial-*"))


def _no_model(monkeypatch):
    """Building the model fails the test: the outputs are checked before."""
    def build(*_a, **_k):
        raise AssertionError("the model was built")
    monkeypatch.setattr("railcosim.runs.monolithic.build_system", build)


# -- 1, 2: the case file and other formats' extensions ----------------------------------------
def test_run_never_writes_onto_its_case_file(tmp_path, monkeypatch):
    case = tmp_path / "mycase.toml"
    case.write_bytes(shipped_case("paper/wheel_rigid_monolithic.toml").read_bytes())
    before = case.read_bytes()
    _no_model(monkeypatch)
    for out in (case, tmp_path / "mycase.png"):
        line = _one_line_error(run_cli(str(case), "-o", str(out)), 2)
        assert "must end in .nc" in line
    assert case.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mycase.toml"]


def test_an_input_is_never_an_output(tmp_path):
    from railcosim.io.results import OutputError, check_output
    case = tmp_path / "c.nc"  # even with the right extension
    case.write_text("x")
    with pytest.raises(OutputError, match="input file"):
        check_output(case, ".nc", overwrite=True, protect=(case,))


# -- 3: no overwrite without --overwrite, atomic writes, non-completed runs -------------------
def test_existing_files_are_kept_without_overwrite(tmp_path, monkeypatch):
    out = tmp_path / "r.nc"
    out.write_bytes(b"precious result")
    line = _one_line_error(run_cli("-o", str(out)), 2)
    assert "exists; use --overwrite" in line
    assert out.read_bytes() == b"precious result"
    out.unlink()
    png = tmp_path / "r.png"
    png.write_bytes(b"precious plot")
    _no_model(monkeypatch)
    _one_line_error(run_cli("-o", str(out)), 2)
    assert png.read_bytes() == b"precious plot" and not out.exists()


def test_overwrite_replaces_atomically(tmp_path):
    out = tmp_path / "r.nc"
    out.write_bytes(b"old")
    res = run_cli("-o", str(out), "--overwrite")
    assert res.exit_code == 0, res.output
    with open_result(out) as ds:
        assert ds.attrs["status"] == "completed"
    assert (tmp_path / "r.png").stat().st_size > 1000
    assert _partials(tmp_path) == []


def test_second_default_run_says_how_to_proceed(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert run_cli().exit_code == 0
    line = _one_line_error(run_cli(), 2)
    assert "railcosim_result.nc exists; use --overwrite" in line and "-o" in line


def test_diverged_run_keeps_an_existing_result(tmp_path):
    out = tmp_path / "r.nc"
    out.write_bytes(b"precious result")
    res = run_cli("-o", str(out), "--overwrite", sets=SHORT + DIVERGES)
    assert res.exit_code == 3, res.output
    assert out.read_bytes() == b"precious result"
    partial = tmp_path / f"r.partial-{os.getpid()}.nc"
    assert f"partial result in {partial}" in res.output.replace("\n", "")
    with open_result(partial) as ds:
        assert ds.attrs["status"] == "diverged" and ds.sizes["time"] >= 1


def test_diverged_run_without_existing_result_takes_the_name(tmp_path):
    out = tmp_path / "r.nc"
    res = run_cli("-o", str(out), sets=SHORT + DIVERGES)
    assert res.exit_code == 3, res.output
    assert f"partial result in {out}" in res.output.replace("\n", "")
    with open_result(out) as ds:
        assert ds.attrs["status"] == "diverged"
    assert _partials(tmp_path) == []


@pytest.mark.parametrize("exc, status", [(RuntimeError("x"), "failed"),
                                         (KeyboardInterrupt(), "interrupted")])
def test_writer_commit_rules(tmp_path, exc, status):
    from railcosim.io.results import OutputError
    new, old = tmp_path / "new.nc", tmp_path / "old.nc"
    old.write_bytes(b"old")
    with pytest.raises(OutputError, match="exists"):
        ResultWriter(old, {})
    for path, expected in ((new, new), (old, None)):
        with pytest.raises(type(exc)) as info:
            with ResultWriter(path, {}, overwrite=True) as w:
                w.add_series("e", (), "J", "e")
                w.append(0.0, {"e": 1.0})
                raise exc
        expected = expected or w.partial  # the old file stays, the partial beside it
        assert info.value.result_path == expected == w.final_path
        with open_result(expected) as ds:
            assert ds.attrs["status"] == status and ds.sizes["time"] == 1
    assert old.read_bytes() == b"old"


def _env() -> dict:
    src = str(Path(railcosim.__file__).parents[1])
    return os.environ | {"PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}


def _start_run(out: Path, *sets: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "railcosim.cli", "run", "-o", str(out),
                             "--no-plot", *_sets(*sets)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=_env())


def _wait_for_rows(proc, folder: Path, min_bytes: int, timeout: float = 120) -> Path:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stdout.read()
        found = _partials(folder)
        if found and found[0].stat().st_size >= min_bytes:
            return found[0]
        time.sleep(0.05)
    raise AssertionError("no partial file")


LONG = ["solver.t_end=0.25", "solver.dt=1e-6", "output.dt=1e-5", "output.flush_rows=100"]


def test_kill_right_after_start_leaves_no_file_at_the_target(tmp_path):
    out = tmp_path / "r.nc"
    proc = _start_run(out, *LONG)
    try:
        _wait_for_rows(proc, tmp_path, 1)  # the file was just created
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        proc.kill()
        proc.stdout.close()
    assert not out.exists()


def test_soil_snapshot_folder_is_not_overwritten(tmp_path, monkeypatch):
    folder = tmp_path / "r_soil"
    folder.mkdir()
    (folder / "surface_0000.vtu").write_text("precious")
    monkeypatch.setattr("railcosim.runs.sides.build_system", lambda *a, **k: 1 / 0)
    res = runner.invoke(app, ["run", "-o", str(tmp_path / "r.nc"), *_sets(
        "foundation.type='soil'", "solver.method='two_step'", "foundation.snapshot_times=[0.1]")])
    assert "r_soil (soil snapshots) holds files; use --overwrite" in _one_line_error(res, 2)
    assert (folder / "surface_0000.vtu").read_text() == "precious"


# -- 4: one global output grid in monolithic runs ---------------------------------------------
def _run(tmp_path, name, *sets):
    case = load_case(resolve_case(None), list(sets))
    with open_result(simulate(case, tmp_path / f"{name}.nc")) as ds:
        return ds.load()


@pytest.mark.parametrize("sets, t_out", [
    (["solver.t_end=0.002", "output.dt=0.002", "output.snapshot_times=[0.001]"], 0.002),
    (["solver.t_end=0.003", "output.dt=0.0007", "output.snapshot_times=[0.001]"], 0.0007),
    (["solver.t_end=0.002", "output.dt=1e-5",
      f"output.snapshot_times={[round(0.001 + 5e-6 * k, 9) for k in range(20)]}"], 1e-5),
    (["solver.t_end=0.002", "output.dt=1e-4", "output.snapshot_times=[0.0, 0.002]"], 1e-4),
])
def test_monolithic_rows_on_one_grid_whatever_the_snapshots(tmp_path, sets, t_out):
    ds = _run(tmp_path, "snap", "solver.dt=1e-6", *sets)
    plain = _run(tmp_path, "plain", "solver.dt=1e-6", *sets[:2], "output.snapshot_times=[]")
    t_end = float(sets[0].split("=")[1])
    expected = np.arange(int(t_end / t_out + 1e-9) + 1) * t_out
    assert ds.attrs["status"] == "completed"
    np.testing.assert_allclose(ds["time"], expected, rtol=0, atol=1e-12)
    assert ds.attrs["completed_until"] == pytest.approx(expected[-1], abs=1e-12)
    np.testing.assert_allclose(ds["contact_force"], plain["contact_force"], rtol=1e-9)
    snaps = sorted({round(t, 9) for t in eval(sets[2].split("=")[1])})
    np.testing.assert_allclose(ds["snapshot_time"], snaps, atol=1e-12)  # each once


def test_output_segments():
    from railcosim.runs.monolithic import output_segments
    assert output_segments({100}, 200, 200) == [(0, 100, 200), (100, 200, 100)]
    assert output_segments({100}, 300, 70) == [(0, 100, 70), (100, 140, 40), (140, 300, 70)]
    assert output_segments({100, 101}, 300, 70) == [
        (0, 100, 70), (100, 101, 0), (101, 140, 39), (140, 300, 70)]
    assert output_segments({0, 300}, 300, 70) == [(0, 300, 70)]


# -- 5: disk full and other I/O errors --------------------------------------------------------
def _check_failed_file(path: Path, message_part: str):
    with open_result(path) as ds:
        assert ds.attrs["status"] == "failed" and message_part in ds.attrs["status_message"]
        t = ds["time"].values
        assert len(t) >= 1 and ds.attrs["completed_until"] == pytest.approx(t[-1])
        assert np.isfinite(ds["contact_force"].values).all()  # no NaN padding
        assert np.isfinite(t).all() and np.all(np.diff(t) > 0)


def test_io_error_in_the_writer_fails_the_run_cleanly(tmp_path, monkeypatch):
    original = ResultWriter._write_rows
    calls = []

    def failing(self, times, values):
        calls.append(len(times))
        if len(calls) > 3 and len(times):
            raise RuntimeError("NetCDF: HDF error")
        original(self, times, values)

    monkeypatch.setattr(ResultWriter, "_write_rows", failing)
    out = tmp_path / "r.nc"
    res = run_cli("-o", str(out), sets=SHORT + ["output.dt=1e-5", "output.flush_rows=20"])
    line = _one_line_error(res, 4)
    assert "NetCDF: HDF error" in line and f"partial result in {out}" in line
    _check_failed_file(out, "HDF error")


@pytest.fixture()
def tiny_disk(tmp_path):
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(mnt)],
                      capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here (not root or no mount permission)")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=True)


def test_disk_full(tiny_disk):
    out = tiny_disk / "r.nc"
    res = run_cli("-o", str(out), sets=["solver.t_end=0.02", "solver.dt=1e-5", "output.dt=1e-5",
                                        "output.flush_rows=20", "output.snapshot_times=[]"])
    line = _one_line_error(res, 4)
    assert "disk full" in line and f"partial result in {out}" in line
    _check_failed_file(out, "disk full")
    assert not (tiny_disk / "r.png").exists()


# -- 6: SIGINT, SIGTERM, SIGHUP ---------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_signals_end_the_run_as_interrupted(tmp_path, sig):
    out = tmp_path / "r.nc"
    proc = _start_run(out, *LONG)
    try:
        _wait_for_rows(proc, tmp_path, 200_000)  # some flushes done: the run is stepping
        proc.send_signal(sig)
        output, _ = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, output
    name = "" if sig == signal.SIGINT else f" ({sig.name})"
    assert f"interrupted{name}; partial result in {out}" in output.replace("\n", "")
    assert "Traceback" not in output
    with open_result(out) as ds:
        assert ds.attrs["status"] == "interrupted"
        assert ds.sizes["time"] > 1 and ds.attrs["completed_until"] > 0


# -- 12: unwritable outputs, before the model is built ----------------------------------------
def test_unwritable_output_folder(tmp_path, monkeypatch):
    _no_model(monkeypatch)
    assert "/proc: cannot write there" in _one_line_error(run_cli("-o", "/proc/x.nc"), 2)
    assert "no such folder" in _one_line_error(run_cli("-o", str(tmp_path / "no/x.nc")), 2)
    ro = tmp_path / "ro"
    ro.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(ro)],
                      capture_output=True).returncode:
        pytest.skip("cannot mount a read-only tmpfs here")
    try:
        line = _one_line_error(run_cli("-o", str(ro / "x.nc")), 2)
        assert "cannot write there (Read-only file system)" in line
    finally:
        subprocess.run(["umount", "-l", str(ro)], check=True)


# -- 13, 16: plot and compare targets; files without time --------------------------------------
@pytest.fixture(scope="module")
def results(tmp_path_factory):
    d = tmp_path_factory.mktemp("results")
    a = simulate(load_case(resolve_case(None), SHORT), d / "a.nc")
    b = simulate(load_case(resolve_case(None), SHORT + ["solver.dt=5e-6"]), d / "b.nc")
    c = simulate(load_case(resolve_case(None), SHORT + ["track.n_sleepers=61"]), d / "c.nc")
    return a, b, c


def test_plot_and_compare_refuse_a_result_as_png(results):
    a, b, _ = results
    before = a.read_bytes()
    for args in (["plot", str(a), "-o", str(a)], ["compare", str(a), str(b), "--plot", str(a)]):
        assert "must end in .png" in _one_line_error(runner.invoke(app, args), 2)
    assert a.read_bytes() == before


def test_result_without_time(tmp_path):
    path = tmp_path / "nt.nc"
    xr.Dataset({"v": ("n", np.ones(3))}, attrs={"status": "completed"}).to_netcdf(path)
    for args in (["plot", str(path)], ["compare", str(path), str(path)]):
        assert "no time coordinate" in _one_line_error(runner.invoke(app, args), 2)


def test_plot_into_a_folder(tmp_path, results):
    a = results[0]
    folder = tmp_path / "figs"
    folder.mkdir()
    res = runner.invoke(app, ["plot", str(a), "-o", str(folder)])
    assert res.exit_code == 0, res.output
    assert (folder / "a.png").stat().st_size > 1000 and f"plot {folder / 'a.png'}" in res.output
    assert not (tmp_path / "figs.png").exists()
    line = _one_line_error(runner.invoke(app, ["plot", str(a), "-o", str(folder)]), 2)
    assert "exists; use --overwrite" in line
    assert runner.invoke(app, ["plot", str(a), "-o", str(folder), "--overwrite"]).exit_code == 0


# -- 15: Ctrl-C during set-up ------------------------------------------------------------------
def test_interrupt_during_setup_says_no_result(tmp_path, monkeypatch):
    def build(*_a, **_k):
        raise KeyboardInterrupt
    monkeypatch.setattr("railcosim.runs.monolithic.build_system", build)
    out = tmp_path / "r.nc"
    res = run_cli("-o", str(out))
    assert res.exit_code == 130
    assert "interrupted; no result written" in res.output and "partial result" not in res.output
    assert list(tmp_path.iterdir()) == []


# -- 20: compare lists case differences and refuses other geometry; divergence text -----------
def test_compare_lists_differences_and_refuses_other_geometry(tmp_path, results):
    a, b, c = results
    res = runner.invoke(app, ["compare", str(a), str(b)])
    assert res.exit_code == 0, res.output
    assert "case fields that differ (A vs B): solver.dt 1e-05 vs 5e-06" in res.output
    line = _one_line_error(runner.invoke(app, ["compare", str(a), str(c)]), 2)
    assert "differ in track.n_sleepers" in line and "--force" in line
    res = runner.invoke(app, ["compare", str(a), str(c), "--force"])
    assert res.exit_code == 0 and "track.n_sleepers 81 vs 61" in res.output


def test_divergence_says_limit_or_nan(tmp_path):
    from railcosim.integrate.newmark import force_limit_text
    assert force_limit_text(np.array([1.0, np.nan]), 10.0) == "the contact force became NaN"
    assert "exceeded its limit (12 N > " in force_limit_text(np.array([1.0, 12.0]), 10.0)
    res = run_cli("-o", str(tmp_path / "r.nc"), sets=SHORT + DIVERGES)
    assert res.exit_code == 3
    text = res.output.replace("\n", "")
    assert re.search(r"the contact force exceeded its limit \(9\.8\d+e\+04 N > "
                     r"solver.force_limit_factor x static load = 9\.81\d*e\+04 N\)", text), text
    assert "NaN" not in text


def test_fmu_and_reproduce_never_write_onto_an_input_or_a_file(tmp_path):
    """`fmu -o CASE --overwrite` keeps the case file; `reproduce --out FILE` is one line."""
    from railcosim.cli import app
    case = tmp_path / "c.toml"
    case.write_text('title = "mine"\n')
    res = CliRunner().invoke(app, ["fmu", str(case), "--side", "upper", "-o", str(case),
                                   "--overwrite"])
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output
    assert case.read_text() == 'title = "mine"\n'
    afile = tmp_path / "afile"
    afile.write_text("x")
    res = CliRunner().invoke(app, ["reproduce", "fig8", "--quick", "--out", str(afile)])
    assert res.exit_code == 2 and "not a folder" in res.output and afile.read_text() == "x"
