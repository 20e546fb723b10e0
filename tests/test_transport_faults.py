"""Faults with real processes: slow vs dead servers, SIGKILL, a dying master, bad addresses."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from railcosim.transport.client import PeerDead, RemoteSubsystem
from railcosim.transport.shm import AVAILABLE as SHM_AVAILABLE
from transport_fake import FIELDS
from transport_util import cli, env, fake_server, start, stop, wait_exit

CASE = "paper/wheel_rigid_cosim_WR_XT_GS"


def _remote(address, timeout, shm=False):
    """A client of the fake server; ``shm``: its steps over the shared-memory data path."""
    r = RemoteSubsystem(address, "lower", FIELDS, timeout=timeout, shm=shm)
    assert (r.channel is not None) == (shm and SHM_AVAILABLE)
    r.initialize(0.0, {"u": np.ones(2)})
    return r


VIA = pytest.mark.parametrize("shm", [False, True], ids=["socket", "shared-memory"])


@VIA
def test_busy_heartbeats_extend_the_timeout(tmp_path, shm):
    proc, address = fake_server(f"ipc://{tmp_path}/s", "--sleep", "1.5", "--heartbeat", "0.2")
    try:
        r = _remote(address, 0.7, shm)
        assert r.do_step(0.0, 1.0).micro_steps == 1  # 1.5 s > timeout, but busy every 0.2 s
        r.terminate()
    finally:
        stop(proc)


@VIA
def test_silent_server_is_dead_after_the_timeout(tmp_path, shm):
    proc, address = fake_server(f"ipc://{tmp_path}/s", "--sleep", "3")
    try:
        r = _remote(address, 0.5, shm)
        t0 = time.monotonic()
        with pytest.raises(PeerDead, match=r"side 'lower' at ipc://.* at t = 0 s: no answer "
                           r"within cosim.timeout = 0.5 s"):
            r.do_step(0.0, 1.0)
        assert time.monotonic() - t0 < 2.0
    finally:
        stop(proc)


@VIA
def test_server_killed_mid_step(tmp_path, shm):
    proc, address = fake_server(f"ipc://{tmp_path}/s", "--sleep", "0.3", "--heartbeat", "0.1")
    try:
        r = _remote(address, 30.0, shm)
        r.do_step(0.0, 0.5)
        _killed_in_step(r, proc, 0.5)
    finally:
        stop(proc)


def _killed_in_step(r: RemoteSubsystem, proc, t: float) -> None:
    """SIGKILL the server of ``r`` during a step from ``t``: noticed at once (not after the
    client's 30 s timeout), the error quoting ``t``."""
    r.start_step(t, 0.25)
    proc.send_signal(signal.SIGKILL)
    t0 = time.monotonic()
    with pytest.raises(PeerDead, match=rf"side 'lower' at ipc://.* at t = {t:g} s: the "
                       "connection dropped"):
        r.wait_step()
    assert time.monotonic() - t0 < 3.0


@VIA
def test_killed_after_a_restore_quotes_the_restored_time(tmp_path, shm):
    """After ``restore_state`` the client's time is the restored step's, not the last one's."""
    proc, address = fake_server(f"ipc://{tmp_path}/s", "--sleep", "0.3", "--heartbeat", "0.1")
    try:
        r = _remote(address, 30.0, shm)
        saved = r.save_state()
        r.do_step(0.0, 0.5)
        r.restore_state(saved)  # back to t = 0: retry the macro step shorter
        _killed_in_step(r, proc, 0.0)
    finally:
        stop(proc)


def test_server_exits_when_its_master_dies(tmp_path):
    proc, address = fake_server(f"ipc://{tmp_path}/s", "--timeout", "1")
    master = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; sys.path.insert(0, 'tests'); "
         "import numpy as np; from transport_fake import FIELDS; "
         "from railcosim.transport.client import RemoteSubsystem; "
         f"r = RemoteSubsystem({address!r}, 'lower', FIELDS, timeout=1.0); "
         "r.initialize(0.0, {'u': np.ones(2)}); print('go', flush=True); time.sleep(60)"],
        stdout=subprocess.PIPE, text=True, env=env(), cwd=os.path.dirname(os.path.dirname(
            __file__)))
    try:
        assert master.stdout.readline().strip() == "go"
        master.kill()
        master.wait()
        assert wait_exit(proc, 5.0) == 0, "the server outlived its master"
        assert "ended timeout" in proc.stdout.read()
    finally:
        stop(master)
        stop(proc)


@pytest.mark.slow  # railcosim CLI processes
def test_serve_reports_a_silent_master_with_exit_5(tmp_path):
    """``railcosim serve`` whose master is killed: one error line after cosim.timeout, exit 5."""
    address = f"ipc://{tmp_path}/lower"
    timeout = "--set", "cosim.timeout=2"
    server, _ = start([sys.executable, "-m", "railcosim.cli", "serve", CASE, "--side", "lower",
                       "--bind", address, *timeout])
    master = subprocess.Popen(
        [sys.executable, "-m", "railcosim.cli", "run", CASE, "--no-plot", "-o",
         str(tmp_path / "r.nc"), "--set", f'cosim.lower.address="{address}"', *timeout,
         "--set", "output.flush_rows=10"], stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL, env=env())
    try:
        deadline = time.monotonic() + 120
        while not _computed(tmp_path) and time.monotonic() < deadline:
            time.sleep(0.1)
        master.kill()
        assert wait_exit(server, 30.0) == 5
        err = server.stderr.read()
        assert "Traceback" not in err and err.count("\n") == 1, err
        assert f"error side lower at {address}: its master was silent for cosim.timeout = 2 s" \
            in err, err
    finally:
        stop(master)
        stop(server)


def _workers_of(pid: int) -> list[int]:
    """Worker processes started by the master ``pid`` (their command line names it)."""
    found = []
    for d in os.listdir("/proc"):
        try:
            with open(f"/proc/{d}/cmdline", "rb") as f:
                args = f.read().split(b"\0")
        except OSError:
            continue
        if b"railcosim.runs.worker" in args and str(pid).encode() in args:
            found.append(int(d))
    return found


def _started(folder) -> bool:
    """A result file is being written (under its own or a temporary ``r*.nc`` name)."""
    return any(folder.glob("r*.nc"))


def _computed(folder) -> bool:
    """Rows after t = 0 have reached the result file (a busy machine may take seconds)."""
    from railcosim.io.results import open_result
    for path in folder.glob("r*.nc"):
        try:
            with open_result(path) as ds:
                if ds.attrs.get("completed_until", 0) > 0:
                    return True
        except (OSError, ValueError, KeyError, RuntimeError):
            pass  # being created or flushed (netCDF: HDF error while the writer appends)
    return False


def _run(*args, **kw):
    return subprocess.run([sys.executable, "-m", "railcosim.cli", *args], capture_output=True,
                          text=True, env=env(), timeout=120, **kw)


@pytest.mark.slow  # railcosim CLI processes
def test_workers_exit_when_the_master_is_killed(tmp_path):
    master = subprocess.Popen(
        [sys.executable, "-m", "railcosim.cli", "run", CASE, "--processes", "--no-plot",
         "-o", str(tmp_path / "r.nc"), "--set", "cosim.timeout=2"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env())
    try:
        deadline = time.monotonic() + 60
        while len(_workers_of(master.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert len(_workers_of(master.pid)) == 2
        while not _started(tmp_path) and time.monotonic() < deadline:
            time.sleep(0.1)  # the run is stepping
        time.sleep(1.0)
        assert len(_workers_of(master.pid)) == 2
        master.kill()
        master.wait()
        deadline = time.monotonic() + 4.0  # parent watch (0.5 s) or the 2 s timeout
        while _workers_of(master.pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _workers_of(master.pid), "orphan workers"
    finally:
        for p in _workers_of(master.pid):
            os.kill(p, signal.SIGKILL)


@pytest.mark.slow  # railcosim CLI processes
def test_server_killed_mid_run_fails_the_run_with_exit_5(tmp_path):
    address = f"ipc://{tmp_path}/lower"
    server, _ = start([sys.executable, "-m", "railcosim.cli", "serve", CASE, "--side", "lower",
                       "--bind", address])
    out = tmp_path / "r.nc"
    master = subprocess.Popen(
        [sys.executable, "-m", "railcosim.cli", "run", CASE, "--no-plot", "-o", str(out),
         "--set", f"cosim.lower.address={address!r}".replace("'", '"'),
         "--set", "output.flush_rows=10"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env())
    try:
        deadline = time.monotonic() + 120
        while not _computed(tmp_path) and time.monotonic() < deadline:
            time.sleep(0.1)
        server.kill()
        _, err = master.communicate(timeout=30)
        assert master.returncode == 5, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in err
        assert f"side 'lower' at {address} at t = " in lines[0] and "dropped" in lines[0]
        from railcosim.io.results import open_result
        with open_result(out) as ds:
            assert ds.attrs["status"] == "failed"
            assert 0 < ds.attrs["completed_until"] < 0.25
    finally:
        stop(master)
        stop(server)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow  # railcosim CLI processes
def test_bad_addresses_one_clear_line(tmp_path):
    port = _free_port()
    r = _run("run", CASE, "--no-plot", "-o", str(tmp_path / "r.nc"),
             "--set", f'cosim.lower.address="tcp://127.0.0.1:{port}"')
    assert r.returncode == 5 and "Traceback" not in r.stderr
    assert f"side 'lower' at tcp://127.0.0.1:{port}" in r.stderr and "refused" in r.stderr
    # refused before any connection: in this process
    code, err = cli("check", CASE, "--set", 'cosim.upper.address="tcp://nowhere"')
    assert code == 2 and "cosim.upper.address" in err and "Traceback" not in err
    code, err = cli("serve", CASE, "--side", "lower", "--bind", "tcp://0.0.0.0:5999")
    assert code == 2 and "--allow-remote" in err
    code, err = cli("serve", CASE, "--side", "lower", "--bind", "tcp://0.0.0.0:5999",
                     "--allow-remote")
    assert code == 2 and "authentication" in err


@pytest.mark.slow  # railcosim CLI processes
def test_port_in_use_and_server_of_another_case(tmp_path):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    server, _ = start([sys.executable, "-m", "railcosim.cli", "serve", CASE, "--side", "lower",
                       "--bind", address, "--set", "track.railpad_stiffness=1.5e8"])
    try:
        # the second server and the client of the wrong case in this process
        code, err = cli("serve", CASE, "--side", "lower", "--bind", address)
        assert code == 2 and "in use" in err and "Traceback" not in err
        code, err = cli("run", CASE, "--no-plot", "-o", str(tmp_path / "r.nc"),
                         "--set", f'cosim.lower.address="{address}"')
        assert code == 2 and "Traceback" not in err  # a configuration error
        assert "another case" in err and "track.railpad_stiffness (server 150000000.0, " \
            "client 180000000.0)" in err
    finally:
        stop(server)
