"""SIGTERM, SIGINT and SIGKILL on `railcosim reproduce` and `railcosim stability --jobs 2`: the
parent stops with one line and exit 130, its worker processes stop too (none left running),
the complete runs are kept and reused, the interrupted ones say so and are redone."""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from xarray import open_dataset

from railcosim.io.results import open_result

# `railcosim reproduce tiny`: a 2 ms monolithic run (done first) and two co-simulations of
# argv[2] s on two worker processes (the command line with one more figure)
TINY = '''
import sys
from railcosim import reproduce
from railcosim.cli import app

def tiny(out, quick, log):
    base = ("solver.dt=1e-5", "output.dt=1e-5", "output.snapshot_times=[]", *reproduce.LEAN)
    long = (f"solver.t_end={sys.argv[2]}", *reproduce._cosim("wheel_rail", "X-X", "jacobi", 1e-5))
    jobs = [reproduce.Job("monolithic", (*base, "solver.t_end=0.002"))] + [
        reproduce.Job(f"long{k}", (*base, *long)) for k in range(2)]
    reproduce.run_jobs(jobs, out, log, workers=2)
    return ["tiny done"]

reproduce.FIGURES["tiny"] = tiny
app(["reproduce", "tiny", "--out", sys.argv[1]], prog_name="railcosim")
'''
T_LONG = "0.15"  # s simulated by the co-simulations: seconds, not done when the first run is


def children(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (from /proc)."""
    found = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(d))
    return found


def running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def assert_none_left(pids, within: float = 10.0) -> None:
    deadline = time.monotonic() + within
    while any(running(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [p for p in pids if running(p)], "worker processes left running"


def start(args, tmp_path, stdout=subprocess.DEVNULL):
    """A command with Ctrl-C's default action (a shell may start tests with SIGINT ignored)."""
    return subprocess.Popen(args, stdout=stdout, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path, preexec_fn=lambda: signal.signal(signal.SIGINT,
                                                                           signal.SIG_DFL))


def tiny(tmp_path, out, stdout=subprocess.DEVNULL):
    script = tmp_path / "tiny.py"
    script.write_text(TINY)
    return start([sys.executable, str(script), str(out), T_LONG], tmp_path, stdout)


def statuses(folder) -> dict:
    found = {}
    for p in sorted(folder.glob("*.nc")):
        with open_result(p) as ds:
            found[p.name] = ds.attrs["status"]
    return found


def first_done(proc, folder, within: float = 120.0) -> list[int]:
    """Wait for the first complete run; the parent's worker processes."""
    deadline = time.monotonic() + within
    while not (folder / "monolithic.nc").exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
        time.sleep(0.05)
    workers = children(proc.pid)
    assert len(workers) == 2
    return workers


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_reproduce_interrupted_keeps_the_complete_runs_and_redoes_the_others(tmp_path, sig):
    out = tmp_path / "d"
    folder = out / "tiny"
    proc = tiny(tmp_path, out)
    workers = first_done(proc, folder)
    deadline = time.monotonic() + 60
    while not list(folder.glob("long*.partial-*")):  # a co-simulation is writing its file
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
        time.sleep(0.05)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    done = statuses(folder)
    kept = [n for n, s in done.items() if s == "completed"]
    assert "monolithic.nc" in kept and "running" not in done.values(), done
    assert set(done.values()) <= {"completed", "interrupted"}
    assert "interrupted" in done.values(), done
    for name in (n for n, s in done.items() if s == "interrupted"):  # the signal sent, named
        with open_result(folder / name) as ds:
            assert ds.attrs["status_message"].endswith(sig.name), ds.attrs["status_message"]
    what = " (SIGTERM)" if sig == signal.SIGTERM else ""
    assert lines[0].startswith(f"interrupted{what}; tiny: {len(kept)} of 3 runs complete in ")
    assert "reused by the next reproduce into it (monolithic" in lines[0]
    assert "; redone: long" in lines[0]
    assert not list(folder.glob("*.partial-*"))
    assert_none_left(workers)
    if sig == signal.SIGINT:
        return
    again = subprocess.run([sys.executable, str(tmp_path / "tiny.py"), str(out), T_LONG],
                           capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    for name in ("monolithic", "long0", "long1"):  # kept: reused; else (re)done
        earlier = f"{name}.nc" in kept
        assert f"  {name}: completed" + (" (earlier run)" if earlier else "\n") in again.stdout
    assert set(statuses(folder).values()) == {"completed"}


@pytest.mark.slow
def test_reproduce_parent_killed_stops_its_workers(tmp_path):
    """SIGKILL leaves the parent no say: its workers notice it is gone and stop, their files
    marked interrupted (not "running")."""
    folder = tmp_path / "d" / "tiny"
    proc = tiny(tmp_path, tmp_path / "d")
    workers = first_done(proc, folder)
    proc.kill()
    proc.communicate(timeout=30)
    assert_none_left(workers)
    done = statuses(folder)
    assert done.pop("monolithic.nc") == "completed"
    assert set(done.values()) <= {"completed", "interrupted"}, done  # not "running"
    assert not list(folder.glob("*.partial-*"))


@pytest.mark.slow
@pytest.mark.parametrize("jobs", [1, 2])
def test_stability_jobs_interrupted(tmp_path, jobs):
    """SIGTERM once a configuration is mapped: its workers stop, the finished configurations
    are written (status interrupted), the others NaN with verdict 0."""
    proc = start([sys.executable, "-m", "railcosim.cli", "stability", "--H", "1e-4,2e-4",
                  "--positions", "2", "--jobs", str(jobs), "-o", "s.nc"], tmp_path,
                 subprocess.PIPE)
    first = ""
    while " mapped in " not in first:
        first = proc.stdout.readline()
        assert first or proc.poll() is None, proc.stderr.read()
    workers = children(proc.pid)
    assert len(workers) >= (2 if jobs > 1 else 0)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    n = out.count(" mapped in ") + 1
    assert err.strip() == f"interrupted (SIGTERM); partial map ({n} of 8 configurations) in s.nc"
    assert n < 8
    assert_none_left(workers)
    with open_dataset(tmp_path / "s.nc") as ds:
        assert ds.attrs["status"] == "interrupted" and int(ds["mapped"].sum()) == n
        done = ds.sel(configuration=first.split(" mapped in ")[0])
        assert done["mapped"] == 1 and np.isfinite(done["spectral_radius"][:, 0]).all()
        left = ds.isel(configuration=np.flatnonzero(ds["mapped"].values == 0))
        assert (left["verdict"] == 0).all() and left["spectral_radius"].isnull().all()
    assert (tmp_path / "s.png").exists() and not list(tmp_path.glob("*.partial-*"))


def _stubborn(seconds):
    """A task that ignores the stop request."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            time.sleep(0.05)
        except KeyboardInterrupt:
            pass
    return "done"


def _quick(x):
    return x


BOUNDED = """
import sys, time
sys.path.insert(0, sys.argv[1])
from test_reproduce_interrupt import _quick, _stubborn
from railcosim.runs.pool import WorkerPool
t0 = time.monotonic()
try:
    with WorkerPool(2, grace=0.5) as pool:
        assert pool.submit(_quick, 3).result() == 3
        futures = [pool.submit(_stubborn, 60) for _ in range(3)]
        time.sleep(0.5)
        pids = list(pool._processes)
        raise KeyboardInterrupt
except KeyboardInterrupt:
    waiting = futures[2]  # never run: cancelled, failed or left "running" by its killed pool
    never = not waiting.done() or waiting.cancelled() or waiting.exception() is not None
    print(time.monotonic() - t0, sorted(pool.killed) == sorted(pids), never, *pids)
"""


def _in_own_process(script: str) -> list[str]:
    """``script`` run by a Python of its own (signals sent there, not to the test runner)."""
    out = subprocess.run([sys.executable, "-c", script, os.path.dirname(__file__)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


def test_worker_pool_waits_a_bounded_time_then_kills():
    waited, killed, never, *pids = _in_own_process(BOUNDED)
    assert float(waited) < 15 and killed == "True" and never == "True"
    assert_none_left([int(p) for p in pids], within=2.0)  # the two running the stubborn tasks


SECOND = """
import os, signal, sys, threading, time
sys.path.insert(0, sys.argv[1])
from test_reproduce_interrupt import _quick, _stubborn
from railcosim.runs.pool import WorkerPool
try:
    with WorkerPool(1, grace=60.0) as pool:
        assert pool.submit(_quick, 1).result() == 1  # the worker is up
        pool.submit(_stubborn, 60)
        time.sleep(1.0)
        pids = list(pool._processes)
        threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT)).start()
        t0 = time.monotonic()
        raise KeyboardInterrupt
except KeyboardInterrupt:
    print(time.monotonic() - t0, pool.killed == pids, *pids)
"""


def test_worker_pool_second_signal_kills_at_once():
    """A second Ctrl-C while the pool waits for its workers ends the wait (in a process of
    its own: the signal is sent to the pool's process)."""
    waited, killed, *pids = _in_own_process(SECOND)
    assert float(waited) < 10  # not the 60 s grace
    assert killed == "True"
    assert_none_left([int(p) for p in pids], within=2.0)
