"""Shared-memory data path of a same-host (``ipc://``) session: the step exchange without ZeroMQ.

Negotiated in ``hello`` (``docs/protocol.md``, "Shared-memory data path"); everything else
(handshake, other calls, errors, ``busy``, liveness) stays on the ZeroMQ socket.  One file
mapped by both processes holds, little-endian::

    int64[8]   request seq, reply seq, request flags (1: values, 2: rates), 0,
               step report (micro_steps, newton_iterations, rejected_steps, above_tolerance_steps)
    float64[]  t, H, values (the inputs in declared order), rates (same), outputs (declared order)

A writer fills its payload, then its seq (last), then writes one byte into the reader's
doorbell FIFO; the reader spins on the seq for a short while, then blocks on the FIFO (and on
its ZeroMQ socket).  Stores become visible in program order on x86-64 (TSO), so a seq read
there is never ahead of its payload: the path is offered on Linux x86-64 only.  Data read from
the file is only ever float64 / int64 at fixed offsets, checked like a message (finite values,
the expected seq); nothing is decoded.
"""
from __future__ import annotations

import mmap
import os
import platform
import stat
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

AVAILABLE = sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64")
HEAD = 8  # int64 slots before the float64 payload
FLAG_VALUES, FLAG_RATES = 1, 2
REQ, REP = 0, 1  # int64 slots of the seqs


def size(n_in: int, n_out: int) -> int:
    """Bytes of the mapped file (a whole number of pages)."""
    n = 8 * (HEAD + 2 + 2 * n_in + n_out)
    return -(-n // mmap.PAGESIZE) * mmap.PAGESIZE


def pack(flat: np.ndarray, declared: dict[str, int], arrays, prefix: str = "") -> None:
    """The declared arrays (``arrays[prefix + name]``, ``n`` values each) one after the other
    into the payload ``flat``."""
    pos = 0
    for k, n in declared.items():
        flat[pos:pos + n] = arrays[prefix + k]
        pos += n


def unpack(flat: np.ndarray, declared: dict[str, int]) -> dict[str, np.ndarray]:
    """Copies of the declared arrays laid out in ``flat`` by :func:`pack`."""
    out, pos = {}, 0
    for k, n in declared.items():
        out[k] = flat[pos:pos + n].copy()
        pos += n
    return out


class Channel:
    """One side's mapping of the file at ``path`` and its two doorbells (``path.req``,
    ``path.rep``); ``n_in`` / ``n_out``: float64 values of all inputs / outputs."""

    def __init__(self, path: str, doorbells: tuple[str, str], n_in: int, n_out: int,
                 create: bool):
        self.path, self.doorbells, self.n_in, self.n_out = path, doorbells, n_in, n_out
        self.fds: list[int] = []
        nbytes = size(n_in, n_out)
        flags = os.O_RDWR | getattr(os, "O_NOFOLLOW", 0)
        fd = os.open(path, flags)
        try:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode) or st.st_size != (0 if create else nbytes):
                raise OSError(f"{path}: not a data file of {nbytes} bytes")
            if create:
                os.ftruncate(fd, nbytes)
            self.map = mmap.mmap(fd, nbytes)
        finally:
            os.close(fd)
        if create:
            for p in doorbells:
                os.mkfifo(p, 0o600)
        for p in doorbells:  # O_RDWR: a FIFO opened so never blocks nor needs the peer
            fd = os.open(p, os.O_RDWR | os.O_NONBLOCK | getattr(os, "O_NOFOLLOW", 0))
            self.fds.append(fd)
            if not stat.S_ISFIFO(os.fstat(fd).st_mode):
                self.close()
                raise OSError(f"{p}: not a FIFO")
        self.ints = np.frombuffer(self.map, np.int64, HEAD)
        f = np.frombuffer(self.map, np.float64, 2 + 2 * n_in + n_out, 8 * HEAD)
        self.th, self.values = f[:2], f[2:2 + n_in]
        self.rates, self.outputs = f[2 + n_in:2 + 2 * n_in], f[2 + 2 * n_in:]

    @classmethod
    def create(cls, socket_path: str, n_in: int, n_out: int) -> "Channel":
        """A new file (in ``/dev/shm`` when there is one) and doorbells next to the socket."""
        folder = "/dev/shm" if os.access("/dev/shm", os.W_OK) else str(Path(socket_path).parent)
        fd, path = tempfile.mkstemp(prefix="railcosim-", suffix=".shm", dir=folder)
        os.close(fd)
        bells = (f"{socket_path}.{os.getpid()}.req", f"{socket_path}.{os.getpid()}.rep")
        try:
            return cls(path, bells, n_in, n_out, create=True)
        except OSError:
            for p in (path, *bells):
                _unlink(p)
            raise

    def declaration(self) -> dict:
        return {"path": self.path, "doorbells": list(self.doorbells),
                "size": size(self.n_in, self.n_out)}

    def unlink(self) -> None:
        """Remove the names (the mapping and the open doorbells stay usable)."""
        for p in (self.path, *self.doorbells):
            _unlink(p)

    # -- signalling --------------------------------------------------------------------------
    def ring(self, which: int) -> None:
        """Wake the reader of doorbell ``which`` (REQ: the server, REP: the client)."""
        try:
            os.write(self.fds[which], b"\0")
        except BlockingIOError:  # full of unread wake-ups: the reader is awake anyway
            pass

    def drain(self, which: int) -> None:
        try:
            while os.read(self.fds[which], 4096):
                pass
        except BlockingIOError:
            pass

    def spin(self, slot: int, seq: int, seconds: float) -> bool:
        """True when ``ints[slot]`` becomes ``seq`` within ``seconds`` (yielding the core
        between looks)."""
        ints, clock, yield_ = self.ints, time.perf_counter, os.sched_yield
        if ints[slot] == seq:
            return True
        end = clock() + seconds
        while clock() < end:
            yield_()
            if ints[slot] == seq:
                return True
        return False

    def close(self) -> None:
        for fd in self.fds:
            os.close(fd)
        self.fds = []
        if hasattr(self, "ints"):
            del self.ints, self.th, self.values, self.rates, self.outputs
            self.map.close()


def _unlink(path: str) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass
