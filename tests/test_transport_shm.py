"""The shared-memory data path of ipc sessions: same answers as the socket, bad values and
divergence reported as over the socket (dead, silent and busy servers: test_transport_faults)."""
from __future__ import annotations

import glob
import socket

import numpy as np
import pytest

from railcosim.errors import SubsystemDiverged
from railcosim.transport import shm
from railcosim.transport.client import RemoteError, RemoteSubsystem
from transport_fake import FIELDS
from transport_util import fake_server, stop

pytestmark = pytest.mark.skipif(not shm.AVAILABLE, reason="shared memory: Linux x86-64 only")


def _remote(address, timeout=10.0, shm=True):
    r = RemoteSubsystem(address, "lower", FIELDS, timeout=timeout, shm=shm)
    r.initialize(0.0, {"u": np.ones(2)})
    return r


def _steps(r):
    """Outputs and reports of steps with held and ramped inputs, a restore in between."""
    out, t = [], 0.0
    for k in range(6):
        if k == 2:
            r.set_inputs({"u": np.array([0.5, -2.0])}, {"u": np.array([1.0, 3.0])})
        if k == 4:
            saved = r.save_state()
            r.do_step(t, 0.1)
            r.restore_state(saved)
        rep = r.do_step(t, 0.1)
        t += 0.1
        out.append((r.get_outputs()["y"], rep.micro_steps, r.save_state()))
    return out


def test_shared_memory_equals_the_socket_and_leaves_no_names(tmp_path):
    answers = {}
    for via in (True, False):
        proc, address = fake_server(f"ipc://{tmp_path}/s{via}")
        try:
            r = _remote(address, shm=via)
            assert (r.channel is not None) == via
            if via:
                assert not glob.glob(r.channel.path) and not glob.glob(f"{tmp_path}/*.re[qp]")
            answers[via] = _steps(r)
            r.terminate()
        finally:
            stop(proc)
    for (a, na, sa), (b, nb, sb) in zip(answers[True], answers[False], strict=True):
        assert np.array_equal(a, b) and na == nb == 1 and np.array_equal(sa, sb)


def test_no_shared_memory_over_tcp():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc, address = fake_server(f"tcp://127.0.0.1:{port}")
    try:
        r = _remote(address)
        assert r.channel is None
        assert r.do_step(0.0, 0.1).micro_steps == 1
        r.terminate()
    finally:
        stop(proc)


def test_bad_values_and_divergence_are_errors_and_serving_goes_on(tmp_path):
    proc, address = fake_server(f"ipc://{tmp_path}/s")
    try:
        r = _remote(address)
        r.set_inputs({"u": np.array([np.nan, 1.0])})
        with pytest.raises(RemoteError, match="nonfinite"):
            r.do_step(0.0, 0.1)
        r.set_inputs({"u": np.array([1.0, 1.0])})
        assert r.do_step(0.0, 0.1).micro_steps == 1  # the session goes on
        r.set_inputs({"u": np.array([1e9, 1.0])})
        with pytest.raises(SubsystemDiverged, match="fake"):
            r.do_step(0.1, 0.1)
        r.terminate()
    finally:
        stop(proc)


def test_no_shared_memory_to_be_had_means_the_socket(tmp_path, monkeypatch):
    import threading

    from railcosim.transport import server as server_mod
    from transport_fake import Fake

    def refuse(*args):
        raise OSError("no shared memory here")

    monkeypatch.setattr(server_mod.Channel, "create", refuse)
    srv = server_mod.Server(Fake(), f"ipc://{tmp_path}/s", side="lower", case_fields=FIELDS)
    thread = threading.Thread(target=srv.serve_forever, daemon=True)
    thread.start()
    r = _remote(srv.address)
    assert r.channel is None and not srv.broken
    assert r.do_step(0.0, 0.1).micro_steps == 1
    r.terminate()
    thread.join(5.0)
    assert not thread.is_alive()
