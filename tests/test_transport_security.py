"""Security: CURVE keys and tokens; a server in a network namespace of its own (a second host)
refuses unauthenticated clients and serves an authenticated one."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from railcosim.transport.client import RemoteError, RemoteSubsystem, TransportError
from railcosim.transport.security import ClientAuth, is_loopback, keygen
from transport_fake import FIELDS
from transport_util import HERE, cli, env, fake_server, start, stop


def test_keygen_cli_and_no_overwrite(tmp_path):
    cmd = ["keygen", str(tmp_path), "--name", "master"]
    assert cli(*cmd)[0] == 0 and (tmp_path / "master.key_secret").is_file()
    assert oct((tmp_path / "master.key_secret").stat().st_mode & 0o777) == "0o600"
    code, err = cli(*cmd)
    assert code == 2 and "not overwritten" in err and "Traceback" not in err


def test_loopback_addresses():
    assert is_loopback("ipc:///tmp/x") and is_loopback("tcp://127.0.0.2:1")
    assert is_loopback("tcp://[::1]:5") and is_loopback("tcp://localhost:5")
    assert not is_loopback("tcp://10.200.0.1:5555") and not is_loopback("tcp://0.0.0.0:1")


def test_token_required(tmp_path):
    proc, address = fake_server(f"ipc://{tmp_path}/s", "--token", "s3cret")
    try:
        with pytest.raises(RemoteError, match="auth: wrong or missing token"):
            RemoteSubsystem(address, "lower", FIELDS, timeout=5)
        r = RemoteSubsystem(address, "lower", FIELDS, timeout=5, auth=ClientAuth(token="s3cret"))
        r.initialize(0.0, {"u": np.ones(2)})
        r.terminate()
        assert proc.wait(10) == 0
    finally:
        stop(proc)


CLIENT = """
import sys, numpy as np
sys.path.insert(0, {tests!r})
from pathlib import Path
from transport_fake import FIELDS
from railcosim.transport.client import RemoteSubsystem, TransportError
from railcosim.transport.security import ClientAuth
keys = {keys!r}
auth = ClientAuth(Path(keys[0]), Path(keys[1])) if keys else None
try:
    r = RemoteSubsystem({address!r}, "lower", FIELDS, timeout=3, auth=auth)
    r.initialize(0.0, {{"u": np.ones(2)}})
    r.do_step(0.0, 1.0)
    print("served", r.get_outputs()["y"].tolist())
    r.terminate()
except TransportError as exc:
    print("refused", exc)
"""


def _netns(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True)


@pytest.fixture
def namespaces():
    """Two network namespaces joined by a veth pair: (server ns, client ns, server IP)."""
    tag = os.getpid() % 10000
    srv, cli, net = f"rcs-srv-{tag}", f"rcs-cli-{tag}", f"10.200.{tag % 250}"
    try:
        _netns("netns", "add", srv)
        _netns("netns", "add", cli)
    except (subprocess.CalledProcessError, FileNotFoundError) as exc:
        for ns in (srv, cli):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        pytest.skip(f"network namespaces not permitted here ({exc})")
    try:
        _netns("link", "add", f"v{tag}a", "type", "veth", "peer", "name", f"v{tag}b")
        _netns("link", "set", f"v{tag}a", "netns", srv)
        _netns("link", "set", f"v{tag}b", "netns", cli)
        for ns, dev, ip in ((srv, f"v{tag}a", f"{net}.1"), (cli, f"v{tag}b", f"{net}.2")):
            _netns("-n", ns, "addr", "add", f"{ip}/30", "dev", dev)
            _netns("-n", ns, "link", "set", dev, "up")
        yield srv, cli, f"{net}.1"
    finally:
        for ns in (srv, cli):  # deleting a namespace removes its end of the veth pair
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def test_server_in_its_own_namespace_with_curve(tmp_path, namespaces):
    srv, cli, ip = namespaces
    keygen(tmp_path / "server", "server")
    keygen(tmp_path / "clients", "master")
    keygen(tmp_path / "other", "intruder")  # a key pair the server does not know
    address = f"tcp://{ip}:5555"
    run = ["ip", "netns", "exec", srv, sys.executable, str(HERE / "transport_fake.py")]
    # no --allow-remote, or no authentication: refused before binding
    for extra in ([], ["--allow-remote"]):
        r = subprocess.run(run + [address, *extra], capture_output=True, text=True, env=env())
        assert r.returncode != 0 and ("allow-remote" in r.stderr if not extra else
                                      "authentication" in r.stderr)
    server, _ = start(run + [address, "--allow-remote", "--timeout", "20",
                             "--server-key", str(tmp_path / "server/server.key_secret"),
                             "--client-keys", str(tmp_path / "clients")])

    def client(keys):
        code = CLIENT.format(tests=str(HERE), keys=keys, address=address)
        r = subprocess.run(["ip", "netns", "exec", cli, sys.executable, "-c", code],
                           capture_output=True, text=True, env=env(), timeout=60)
        assert r.returncode == 0, r.stderr
        return r.stdout.strip()

    try:
        assert client(None).startswith("refused")  # plain client to a CURVE server
        out = client([str(tmp_path / "other/intruder.key_secret"),
                      str(tmp_path / "server/server.key")])
        assert out.startswith("refused") and "authentication refused" in out
        assert client([str(tmp_path / "clients/master.key_secret"),
                       str(tmp_path / "server/server.key")]) == "served [1.0, 1.0]"
        assert server.wait(10) == 0
    finally:
        stop(server)


def test_bad_key_files_are_one_clear_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, err = cli("check", "paper/wheel_rigid_cosim_WR_XT_GS", "--set", "cosim.server_key=s.key",
                    "--set", "cosim.client_key=c.key_secret")
    assert code == 2 and "cosim.server_key: no file s.key" in err
    with pytest.raises(TransportError, match="no CURVE key file"):
        RemoteSubsystem("ipc:///nonexistent", "lower", FIELDS, timeout=1,
                        auth=ClientAuth(tmp_path / "missing.key_secret", tmp_path / "s.key"))


@pytest.mark.slow  # two railcosim CLI processes
def test_railcosim_run_against_a_curve_server_in_a_namespace(tmp_path, namespaces):
    """End to end: `railcosim serve --allow-remote` with CURVE keys in one namespace, `railcosim
    run` with cosim.server_key / cosim.client_key in the other."""
    srv, cli, ip = namespaces
    keygen(tmp_path, "server")
    keygen(tmp_path / "clients", "master")
    case, short = "paper/wheel_rigid_cosim_WR_XT_GS", ["--set", "solver.t_end=1e-3",
                                                       "--set", "output.snapshot_times=[]"]
    address = f"tcp://{ip}:5556"
    server, _ = start(["ip", "netns", "exec", srv, sys.executable, "-m", "railcosim.cli",
                       "serve", case, "--side", "lower", "--bind", address, "--allow-remote",
                       "--server-key", str(tmp_path / "server.key_secret"),
                       "--client-keys", str(tmp_path / "clients"), *short])
    try:
        r = subprocess.run(
            ["ip", "netns", "exec", cli, sys.executable, "-m", "railcosim.cli", "run", case,
             "--no-plot", "-o", str(tmp_path / "r.nc"), *short,
             "--set", f"cosim.lower.address={address}",
             "--set", f"cosim.server_key={tmp_path / 'server.key'}",
             "--set", f"cosim.client_key={tmp_path / 'clients/master.key_secret'}"],
            capture_output=True, text=True, env=env(), timeout=120)
        assert r.returncode == 0, r.stderr
        assert server.wait(10) == 0
    finally:
        stop(server)
