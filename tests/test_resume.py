"""Checkpoints and --resume: an interrupted co-simulation continued from its last checkpoint ends
with the result of the uninterrupted run."""
from __future__ import annotations

import numpy as np
import pytest

from helpers import case
from railcosim.errors import CaseError
from railcosim.io.results import open_result
from railcosim.runs import simulate
from railcosim.runs.checkpoint import checkpoint_path
from railcosim.runs.resume import load_resume

COSIM = ("solver.method='cosim'", "solver.dt=1e-5", "solver.t_end=0.004", "output.dt=1e-4",
         "output.snapshot_times=[0.001, 0.003]", "cosim.macro_step=1e-4",
         "output.checkpoint_interval=1e-9")  # a checkpoint after every macro step


class Stop(KeyboardInterrupt):
    pass


def interrupted(c, out, at):
    """Run ``c`` to ``out``, interrupted (as by Ctrl-C) once the simulated time passes ``at``."""
    def progress(t):
        if t >= at:
            raise Stop
    with pytest.raises(Stop):
        simulate(c, out, progress)


def assert_same_result(reference, path):
    """Every variable of the completed result ``path`` equals ``reference``'s within 1e-12, and
    its run-end checks (``watch_*``) within their integer unit (the created energy and the
    residuals cross a checkpoint as integers: 1 uJ, 1e-9)."""
    a, _ = series(reference)
    b, status = series(path)
    assert status == "completed" and a.keys() == b.keys()
    for k in a:
        np.testing.assert_allclose(b[k], a[k], rtol=1e-12, atol=1e-12 * np.nanmax(np.abs(a[k])),
                                   err_msg=k)
    wa, wb = watched(reference), watched(path)
    assert wa.keys() == wb.keys() and "watch_energy" in wa
    for k in wa:
        assert abs(int(wb[k]) - int(wa[k])) <= 1 + 1e-9 * abs(int(wa[k])), (k, wa[k], wb[k])


def watched(path):
    with open_result(path) as ds:
        return {k: v for k, v in ds.attrs.items() if k.startswith("watch_") and k != "watch_units"}


def series(path):
    with open_result(path) as ds:
        return {k: v.values for k, v in ds.data_vars.items()}, ds.attrs["status"]


@pytest.mark.parametrize("sets", [
    ("cosim.split='wheel_rail'", "cosim.coupling='X-T'", "cosim.scheme='jacobi'"),
    ("cosim.split='rail_sleeper'", "cosim.coupling='X-X'", "cosim.scheme='gauss_seidel'"),
    ("cosim.split='rail_sleeper'", "cosim.coupling='X-T'", "cosim.scheme='jacobi'",
     "cosim.processes=true"),  # both sides in worker processes: states over the wire
])
def test_resume_equals_uninterrupted_run(tmp_path, sets, monkeypatch):
    import railcosim.runs.cosim as driver
    c = case(*COSIM, *sets)
    # the uninterrupted run in this process: worker processes give the same numbers, bitwise
    # (test_transport_runs); only the interrupted and the resumed run start workers
    full = simulate(case(*COSIM, *(s for s in sets if "processes" not in s)),
                    tmp_path / "full.nc")
    assert not checkpoint_path(full).exists()  # a complete run leaves no checkpoint
    monkeypatch.setattr(driver, "PROGRESS_EVERY", 0.0)  # report every macro step
    out = tmp_path / "cut.nc"
    interrupted(c, out, at=0.0021)
    cut, status = series(out)
    assert status == "interrupted" and checkpoint_path(out).exists()
    case2, resume = load_resume(out)
    assert 0.002 <= resume.state["t"][0] < 0.0025 and case2 == c
    simulate(case2, out, overwrite=True, resume=resume)  # the resumed file is replaced
    assert_same_result(full, out)


def test_resume_refuses_what_it_cannot_continue(tmp_path):
    c = case(*COSIM)
    done = simulate(c, tmp_path / "done.nc")
    with pytest.raises(CaseError, match="complete"):
        load_resume(done)
    mono = simulate(case("solver.dt=1e-5", "solver.t_end=1e-3", "output.snapshot_times=[]"),
                    tmp_path / "mono.nc")
    with open_result(mono) as ds:
        assert "checkpoint" not in ds.attrs
    (tmp_path / "garbage.nc").write_bytes(b"not netcdf")
    with pytest.raises(CaseError, match="no readable result"):
        load_resume(tmp_path / "garbage.nc")


@pytest.mark.slow
def test_killed_run_resumed_from_the_command_line(tmp_path):
    """SIGKILL a co-simulation once a checkpoint exists; `railcosim run --resume` on its
    partial file ends with the result of the uninterrupted run."""
    import signal
    import subprocess
    import sys
    import time

    sets = ["cosim.split='wheel_rail'", "cosim.coupling='X-T'", "cosim.scheme='gauss_seidel'",
            "cosim.macro_step=1e-5", "solver.dt=1e-6", "solver.t_end=0.06", "output.dt=1e-4",
            "output.snapshot_times=[0.05]", "output.checkpoint_interval=0.2"]
    args = ["--set", "solver.method='cosim'"] + [a for s in sets for a in ("--set", s)]
    cli = [sys.executable, "-m", "railcosim.cli", "run", "--no-plot"]
    out = tmp_path / "cut.nc"
    proc = subprocess.Popen(cli + ["-o", str(out)] + args, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not checkpoint_path(out).exists():
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert checkpoint_path(out).exists(), "no checkpoint before the kill"
    assert not out.exists()  # the killed run's rows are in its partial file
    (partial,) = tmp_path.glob("cut.partial-*.nc")
    wrong = subprocess.run(cli + ["--resume", str(out)], capture_output=True, text=True)
    assert wrong.returncode == 2 and partial.name in wrong.stderr  # points to the partial
    done = subprocess.run(cli + ["--resume", str(partial)],  # into the killed run's target
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert out.exists() and not partial.exists()  # the partial's rows are in the result
    full = simulate(case(*(a for a in args if a != "--set")), tmp_path / "full.nc")
    assert_same_result(full, out)
    assert not checkpoint_path(out).exists()


def test_resume_command_line_errors(tmp_path):
    from typer.testing import CliRunner

    from railcosim.cli import app
    (tmp_path / "x.nc").write_bytes(b"garbage")
    for args in (["--resume", str(tmp_path / "x.nc")],
                 ["paper/wheel_rigid_monolithic", "--resume", str(tmp_path / "x.nc")],
                 ["--resume", str(tmp_path / "x.nc"), "--set", "solver.t_end=1"]):
        res = CliRunner().invoke(app, ["run", *args])
        assert res.exit_code == 2 and "Traceback" not in res.output and "--resume" in res.output


@pytest.mark.slow
def test_ctrl_c_before_the_first_checkpoint_is_resumable(tmp_path):
    """A signal is held to the end of the macro step, which writes a checkpoint first: a run
    interrupted long before output.checkpoint_interval can still be resumed."""
    import signal
    import subprocess
    import sys
    import time

    from railcosim.io.results import open_result
    sets = ["solver.method='cosim'", "cosim.macro_step=1e-5", "solver.dt=1e-6",
            "solver.t_end=0.25", "output.dt=1e-4", "output.snapshot_times=[]"]
    out = tmp_path / "int.nc"
    proc = subprocess.Popen([sys.executable, "-m", "railcosim.cli", "run", "--no-plot", "-o",
                             str(out)] + [a for s in sets for a in ("--set", s)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not any(tmp_path.glob("int*.nc")):
        time.sleep(0.05)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert checkpoint_path(out).exists()
    with open_result(out) as ds:
        assert ds.attrs["status"] == "interrupted"
    c, resume = load_resume(out)
    assert resume.state["t"][0] > 0 and resume.target == "int.nc"
