"""Helpers of the transport tests: start a server process, talk raw frames to it."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import msgpack
import zmq

HERE = Path(__file__).resolve().parent
SRC = str(HERE.parent / "src")


def env() -> dict:
    return {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}


def start(cmd: list[str], timeout: float = 60.0) -> tuple[subprocess.Popen, str]:
    """Start a server process printing ``ready ADDRESS`` / ``serving side S at ADDRESS``."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env(),
                            text=True)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"server exited: {proc.stderr.read()}")
        if line.startswith("ready ") or line.startswith("serving side"):
            return proc, line.split()[-1]
    proc.kill()
    raise RuntimeError("server did not start")


def cli(*args: str) -> tuple[int, str]:
    """``railcosim ARGS`` in this process (no interpreter start): (exit code, stderr)."""
    from typer.testing import CliRunner

    from railcosim.cli import app
    res = CliRunner().invoke(app, list(args))
    return res.exit_code, res.stderr


def fake_server(address: str, *args: str) -> tuple[subprocess.Popen, str]:
    return start([sys.executable, str(HERE / "transport_fake.py"), address, *args])


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.wait()


class Raw:
    """A DEALER socket sending hand-made frames."""

    def __init__(self, address: str):
        self.ctx = zmq.Context()
        self.sock = self.ctx.socket(zmq.DEALER)
        self.sock.linger = 0
        self.sock.connect(address)

    def ask(self, frames: list[bytes], timeout: float = 5.0) -> dict:
        self.sock.send_multipart(frames)
        if not self.sock.poll(int(timeout * 1000)):
            raise TimeoutError("no reply")
        return msgpack.unpackb(self.sock.recv_multipart()[0])

    def close(self) -> None:
        self.sock.close()
        self.ctx.term()


def wait_exit(proc: subprocess.Popen, timeout: float) -> int | None:
    try:
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        return None
