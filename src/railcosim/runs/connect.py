"""Where the sides of a case live: in this process, behind a server, or in local workers.

:func:`connect_sides` is the one place a run obtains its two subsystems: a side whose
``[cosim.<side>] address`` is set is a :class:`~railcosim.transport.client.RemoteSubsystem`
of the server there; with ``cosim.processes`` both sides run as worker processes
(``python -m railcosim.runs.worker``) over ipc in a temporary folder, which exit when their
master dies (parent watch and ``cosim.timeout``) and are reaped by :meth:`terminate`.
"""
from __future__ import annotations

import json
import os
import selectors
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ..cosim.subsystem import Subsystem
from ..transport.client import PeerDead, RemoteSubsystem
from ..transport.security import TOKEN_ENV, ClientAuth, ServerAuth, check_bind
from ..transport.server import serve
from .sides import SIDES, build_side

TRANSPORT_FIELDS = ("cosim.processes", "cosim.timeout", "cosim.server_key", "cosim.client_key",
                    "cosim.upper.address", "cosim.lower.address")
WORKER_HEARTBEAT = 1.0  # s between "busy" messages of a stepping worker
WORKER_START = 600.0  # s a worker may take to build its side (a fine soil mesh takes minutes)


def _flatten(d: dict, prefix: str = "") -> dict[str, str]:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = json.dumps(v, sort_keys=True)
    return out


def side_fields(case, side: str) -> dict[str, str]:
    """The case fields a side is built from (``key -> JSON value``): everything but the title,
    the output settings and where the sides live.  Master and server must agree on them."""
    data = case.model_dump(mode="json")
    data.pop("title", None)
    data.pop("output", None)
    fields = {k: v for k, v in _flatten(data).items() if k not in TRANSPORT_FIELDS}
    fields["side"] = json.dumps(side)
    return fields


def client_auth(case) -> ClientAuth | None:
    c, token = case.cosim, os.environ.get(TOKEN_ENV) or None
    if c.client_key is None and token is None:
        return None
    return ClientAuth(Path(c.client_key) if c.client_key else None,
                      Path(c.server_key) if c.server_key else None, token)


def server_auth(secret_key=None, client_keys=None) -> ServerAuth | None:
    """A server's authentication: CURVE keys and/or the token of ``RAILCOSIM_TOKEN``."""
    token = os.environ.get(TOKEN_ENV) or None
    if secret_key is None and client_keys is None and token is None:
        return None
    if (secret_key is None) != (client_keys is None):
        raise ValueError("--server-key, --client-keys: CURVE needs both")
    return ServerAuth(Path(secret_key) if secret_key else None,
                      Path(client_keys) if client_keys else None, token)


def serve_side(case, side: str, bind: str, *, out=None, auth: ServerAuth | None = None,
               allow_remote: bool = False, heartbeat: float | None = WORKER_HEARTBEAT,
               parent: int | None = None, ready=None) -> str:
    """Build ``side`` of ``case`` and serve it at ``bind`` for one run (the address and its
    policy checked before the side is built)."""
    check_bind(bind, allow_remote, auth)
    if side not in SIDES:
        raise ValueError(f"--side: unknown {side!r}; one of {SIDES}")
    sub = build_side(case, side, out)
    try:
        return serve(sub, bind, side=side, case_fields=side_fields(case, side), auth=auth,
                     timeout=case.cosim.timeout, heartbeat=heartbeat,
                     allow_remote=allow_remote, parent=parent, ready=ready)
    except ValueError:
        sub.terminate()
        raise


def connect_sides(case, out: str | Path | None = None) -> list[Subsystem]:
    """``[upper, lower]`` of ``case``: in-process, remote or local workers (see module)."""
    c = case.cosim
    if c.processes:
        return start_workers(case, out)
    sides: list[Subsystem] = []
    try:
        for side in SIDES:
            address = getattr(c, side).address
            sides.append(build_side(case, side, out) if address is None else RemoteSubsystem(
                address, side, side_fields(case, side), timeout=c.timeout,
                auth=client_auth(case)))
    except BaseException:
        for s in sides:
            s.terminate()
        raise
    return sides


def worker_env(case, side: str) -> dict[str, str]:
    """The environment of ``side``'s worker.  With Jacobi both sides step at once, so their
    thread pools share the cores: the FE soil (MKL PARDISO, OpenMP) gets all but one, the
    other side one (an oversubscribed OpenMP team stalls at each barrier: the soil split ran
    1.5x its slower side with both on 2 threads).  Gauss-Seidel sides step in turn and keep
    every core.  A user's ``OMP_NUM_THREADS`` / ``MKL_NUM_THREADS`` are kept."""
    env = dict(os.environ)
    if case.cosim.scheme == "jacobi":
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
            os.cpu_count() or 1)
        soil = case.foundation.type == "soil" and side == "lower"
        for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            env.setdefault(var, str(max(cores - 1, 1) if soil else 1))
    return env


def start_workers(case, out: str | Path | None = None) -> list[Subsystem]:
    """Both sides in worker processes (built concurrently), connected over ipc."""
    folder = Path(tempfile.mkdtemp(prefix="railcosim-"))
    case_file = folder / "case.json"
    case_file.write_text(json.dumps(case.model_dump(mode="json")))
    procs, sides = {}, []
    try:
        for side in SIDES:
            cmd = [sys.executable, "-m", "railcosim.runs.worker", str(case_file), side,
                   f"ipc://{folder / side}", str(os.getpid())]
            if out is not None:
                cmd.append(str(out))
            procs[side] = subprocess.Popen(cmd, stdout=subprocess.PIPE, stdin=subprocess.DEVNULL,
                                           env=worker_env(case, side))
        for side in SIDES:
            address = _ready(procs[side], side, max(case.cosim.timeout, WORKER_START))
            sides.append(RemoteSubsystem(address, side, side_fields(case, side),
                                         timeout=case.cosim.timeout, process=procs[side],
                                         shm=True))
            del procs[side]  # owned by its proxy from now on
    except BaseException:
        for s in sides:
            s.terminate()
        for p in procs.values():
            p.kill()
            p.wait()
        shutil.rmtree(folder, ignore_errors=True)
        raise
    sides[-1].on_close(lambda: shutil.rmtree(folder, ignore_errors=True))
    return sides


def _ready(proc: subprocess.Popen, side: str, timeout: float) -> str:
    """The address a starting worker prints (``ready ADDRESS``), within ``timeout`` s."""
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if sel.select(deadline - time.monotonic()):
            line = proc.stdout.readline().decode()
            if line.startswith("ready "):
                sel.close()
                proc.stdout.close()
                return line.split(None, 1)[1].strip()
            if not line:
                break
    sel.close()
    code = proc.poll()
    raise PeerDead(side, f"worker process {proc.pid}", None, "the worker exited (code "
                   f"{code}) before serving" if code is not None
                   else f"the worker did not start within {timeout:g} s")
