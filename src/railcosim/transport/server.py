"""Serve one subsystem over ZeroMQ (ROUTER socket) to one master (``docs/protocol.md``).

The server answers every call of the :class:`~railcosim.cosim.subsystem.Subsystem` contract.
A session starts with a valid ``hello`` (protocol version, side, case hash; token if one is
required) and ends with ``terminate`` or the master's silence for ``timeout`` seconds (or, for a
worker, its parent's death): the server then calls ``terminate()`` on the subsystem and exits.
One server serves one session (one run).

Malformed messages (garbage, truncated, oversized, wrong version, shape or order, non-finite
values) get an ``error`` reply and change nothing: the server keeps serving the session and
the next valid client.  Errors of the subsystem are returned as ``diverged`` /
``value`` errors; any other exception is a ``failed`` error after which only ``terminate`` is
accepted.  While a (long) step runs, the server sends ``busy`` every ``heartbeat`` seconds.
Over ``ipc://`` a master may ask in ``hello`` for the shared-memory data path of the steps
(:mod:`.shm`); the server then also watches that file's doorbell.
"""
from __future__ import annotations

import hashlib
import hmac
import json
import math
import os
import threading
import time

import numpy as np
import zmq

from ..cosim.subsystem import Subsystem
from ..errors import SubsystemDiverged
from .protocol import (
    MAX_ARRAYS,
    MAX_HEADER,
    REPORT_FIELDS,
    REQUESTS,
    ProtocolError,
    check_arrays,
    decode,
    encode,
    encode_recording,
    encode_report,
    error_frames,
    finite_number,
    recording_shapes,
)
from .security import ServerAuth, check_bind, secure_server
from .shm import AVAILABLE as SHM_AVAILABLE
from .shm import FLAG_RATES, FLAG_VALUES, REP, REQ, Channel, pack, unpack

SPIN_SERVER = 1e-3  # s a server with a shared-memory session looks for the next step (yielding;
# 50 µs made every Gauss–Seidel step wake a blocked worker: 1.50x in-process against 1.21x)

READY_CALLS = set(REQUESTS) - {"hello", "initialize", "start_from"}


def fields_hash(fields: dict[str, str]) -> str:
    """SHA-256 of a side's case fields (``dotted.key -> JSON value``)."""
    return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()


def differing(mine: dict[str, str], theirs) -> list[str]:
    """``field (server X, client Y)`` for every field that differs."""
    if not isinstance(theirs, dict):
        return ["(no case fields sent)"]
    keys = sorted(set(mine) | set(theirs))
    return [f"{k} (server {mine.get(k, '-')}, client {theirs.get(k, '-')})"
            for k in keys if mine.get(k) != theirs.get(k)]


def state_size(sub: Subsystem) -> int:
    return int(np.asarray(sub.save_state()).size)


class Server:
    """The server of ``sub`` (side ``side`` of the case whose side fields are ``case_fields``)."""

    def __init__(self, sub: Subsystem, bind: str, *, side: str, case_fields: dict[str, str],
                 auth: ServerAuth | None = None, timeout: float = 60.0,
                 heartbeat: float | None = 1.0, allow_remote: bool = False,
                 parent: int | None = None):
        check_bind(bind, allow_remote, auth)
        self.sub, self.side, self.fields = sub, side, dict(case_fields)
        self.hash = fields_hash(self.fields)
        self.auth, self.timeout, self.heartbeat, self.parent = auth, timeout, heartbeat, parent
        self.n_state = state_size(sub)
        rec = sub.recording()
        self.recording = encode_recording(rec)
        sizes = [n for d in recording_shapes(rec).values() for s in d.values()
                 for n in [int(np.prod([max(x, 0) for x in s]))]]
        self.max_elements = max([self.n_state, *sub.inputs.values(), *sub.outputs.values(),
                                 *sizes, 1])
        self.channel: Channel | None = None  # the shared-memory data path (ipc, if asked)
        self.ctx = zmq.Context()
        self.sock = self.ctx.socket(zmq.ROUTER)
        self.sock.linger = 1000
        self.sock.setsockopt(zmq.MAXMSGSIZE, 4 * max(MAX_HEADER, 8 * self.max_elements))
        self.authenticator = None
        try:
            self.authenticator = secure_server(self.ctx, self.sock, auth)
            self.sock.bind(bind)
        except zmq.ZMQError as exc:
            self.close()
            raise ValueError(f"--bind {bind}: {exc.strerror}") from None
        except ValueError:
            self.close()
            raise
        self.address = self.sock.getsockopt_string(zmq.LAST_ENDPOINT)
        self.peer: bytes | None = None
        self.seq = 0
        self.ready = self.broken = False
        self._last_step = math.inf  # s, duration of the last step (first one: in a thread)

    # -- loop ------------------------------------------------------------------------------
    def serve_forever(self) -> str:
        """Serve until the session ends; returns why ("terminated", "timeout", "parent")."""
        last = time.monotonic()
        tick = 0.5 if self.heartbeat is None else min(self.heartbeat, 0.5)
        poller = zmq.Poller()
        poller.register(self.sock, zmq.POLLIN)
        try:
            while True:
                ch = self.channel
                if ch is not None and len(poller.sockets) == 1:
                    poller.register(ch.fds[REQ], zmq.POLLIN)
                if ch is not None and (ch.spin(REQ, self.seq + 1, SPIN_SERVER)
                                       or ch.ints[REQ] > self.seq):
                    self._shm_step(ch)
                    last = time.monotonic()
                    continue
                events = dict(poller.poll(int(tick * 1000)))
                if ch is not None and ch.fds[REQ] in events:
                    ch.drain(REQ)
                    continue
                if self.sock in events:
                    frames = self.sock.recv_multipart(copy=True)
                    if self._handle(frames):
                        return "terminated"
                    if self.peer is not None:
                        last = time.monotonic()
                    continue
                if self.parent is not None and os.getppid() != self.parent:
                    return "parent"
                if self.peer is not None and time.monotonic() - last > self.timeout:
                    return "timeout"
        finally:
            self.sub.terminate()
            self.close()

    def close(self) -> None:
        if self.channel is not None:
            self.channel.unlink()
            self.channel.close()
            self.channel = None
        if self.authenticator is not None:
            self.authenticator.stop()
            self.authenticator = None
        self.sock.close()
        self.ctx.term()

    def _send(self, peer: bytes, frames: list[bytes]) -> None:
        self.sock.send_multipart([peer, *frames])

    def _handle(self, frames: list[bytes]) -> bool:
        """Answer one message; True when the session terminated."""
        peer, body = frames[0], frames[1:]
        seq = -1
        try:
            if len(body) > MAX_ARRAYS + 1:
                raise ProtocolError("size", f"{len(body)} frames > {MAX_ARRAYS + 1}")
            session = peer == self.peer
            msg = decode(body, REQUESTS, self.max_elements if session else None)
            seq = msg.seq
            if self.peer is not None and not session:
                raise ProtocolError("session", "this server is serving another master")
            if msg.call == "hello":
                self._hello(peer, msg)
                return False
            if self.peer is None:
                raise ProtocolError("state", f"{msg.call} before hello")
            if seq != self.seq + 1:
                raise ProtocolError("sequence", f"seq {seq} after {self.seq} (expected "
                                    f"{self.seq + 1})")
            self.seq = seq
            if msg.call == "terminate":
                self._send(peer, encode("ok", seq))
                return True
            self._check_state(msg.call)
            self._call(peer, msg)
        except Exception as exc:
            self._report(peer, seq, exc)
        return False

    def _check_state(self, call: str) -> None:
        if self.broken:
            raise ProtocolError("state", "the subsystem failed; only terminate is allowed")
        if call in READY_CALLS and not self.ready:
            raise ProtocolError("state", f"{call} before initialize or start_from")

    def _report(self, peer: bytes, seq: int, exc: Exception) -> None:
        """The error reply for ``exc`` raised while answering ``seq``."""
        if isinstance(exc, ProtocolError):
            self._send(peer, error_frames(seq, exc.code, exc.message))
        elif isinstance(exc, SubsystemDiverged):
            self._send(peer, error_frames(seq, "diverged", str(exc), subsystem=exc.subsystem,
                                          time=float(exc.time), quantity=exc.quantity,
                                          value=None if exc.value is None else float(exc.value)))
        elif isinstance(exc, ValueError):
            self._send(peer, error_frames(seq, "value", str(exc)))
        else:  # the subsystem is unusable: report, allow terminate only
            self.broken = True
            self._send(peer, error_frames(seq, "failed", f"{type(exc).__name__}: {exc}"))

    def _shm_step(self, ch: Channel) -> None:
        """A ``do_step`` request in shared memory: checked like a message, answered there
        (errors and ``busy`` on the socket)."""
        seq, peer = int(ch.ints[REQ]), self.peer
        try:
            if seq != self.seq + 1:
                raise ProtocolError("sequence", f"seq {seq} after {self.seq} (expected "
                                    f"{self.seq + 1})")
            self.seq = seq
            self._check_state("do_step")
            t, H = (float(v) for v in ch.th)
            if not (math.isfinite(t) and math.isfinite(H)):
                raise ProtocolError("nonfinite", f"t = {t}, H = {H} must be finite")
            if not H > 0:
                raise ProtocolError("value", f"H = {H} must be > 0")
            flags = int(ch.ints[2])
            if flags & FLAG_VALUES:
                values = self._split(ch.values, self.sub.inputs, "values")
                rates = (self._split(ch.rates, self.sub.inputs, "rates")
                         if flags & FLAG_RATES else None)
                self.sub.set_inputs(values, rates)
            report = self._step(peer, seq, t, H)
            pack(ch.outputs, self.sub.outputs, self.sub.get_outputs())
            ch.ints[4:8] = [getattr(report, f) for f in REPORT_FIELDS]
            ch.ints[REP] = seq  # last: the payload is complete
            ch.ring(REP)
        except Exception as exc:
            ch.ints[REQ] = self.seq  # consumed (or refused): not seen again
            self._report(peer, seq, exc)

    @staticmethod
    def _split(flat: np.ndarray, declared: dict[str, int], what: str) -> dict[str, np.ndarray]:
        """Copies of the declared arrays in ``flat`` (checked finite)."""
        if not np.isfinite(flat).all():
            raise ProtocolError("nonfinite", f"{what} have non-finite values")
        return unpack(flat, declared)

    def _hello(self, peer: bytes, msg) -> None:
        h = msg.header
        if msg.seq != 0:
            raise ProtocolError("sequence", f"hello with seq {msg.seq}; expected 0")
        if self.auth is not None and self.auth.token and not hmac.compare_digest(
                str(h.get("token", "")).encode(), self.auth.token.encode()):
            raise ProtocolError("auth", "wrong or missing token")
        if h.get("side") != self.side:
            raise ProtocolError("case", f"this server serves side {self.side!r}, not "
                                f"{h.get('side')!r}")
        if h.get("case_hash") != self.hash:
            diff = differing(self.fields, h.get("case_fields"))
            raise ProtocolError("case", "server of another case: differing fields "
                                + "; ".join(diff[:20]) + (" ..." if len(diff) > 20 else ""))
        self.peer, self.seq = peer, 0
        t = h.get("timeout")
        if isinstance(t, (int, float)) and not isinstance(t, bool) and t > 0:
            self.timeout = max(self.timeout, float(t))
        s = self.sub
        shm = {}
        if h.get("shm") is True and SHM_AVAILABLE and self.address.startswith("ipc://"):
            try:
                if self.channel is None:
                    self.channel = Channel.create(self.address[len("ipc://"):],
                                                  sum(s.inputs.values()), sum(s.outputs.values()))
                self.channel.ints[:] = 0
                shm = {"shm": self.channel.declaration()}
            except OSError:  # no shared memory here: the steps go over the socket
                pass
        self._send(peer, encode("hello", 0, name=s.name, side=self.side, inputs=s.inputs,
                                outputs=s.outputs, feedthrough=list(s.feedthrough),
                                state_size=self.n_state, max_elements=self.max_elements,
                                heartbeat=self.heartbeat, recording=self.recording, **shm))

    def _call(self, peer: bytes, msg) -> None:
        s, h, call, seq = self.sub, msg.header, msg.call, msg.seq
        if call in ("initialize", "start_from"):
            t0 = finite_number(h, "t0")
            inputs = check_arrays(msg.arrays, s.inputs, "inputs", "inputs/")
            if call == "initialize":
                s.initialize(t0, inputs)
            else:
                x0 = msg.arrays.get("x0")
                if x0 is None or x0.ndim != 1:
                    raise ProtocolError("shape", "start_from needs a 1-D array 'x0'")
                s.start_from(t0, inputs, x0)
            self.ready = True
            self._send(peer, encode("ok", seq))
        elif call == "set_inputs":
            self._set_inputs(msg.arrays)
            self._send(peer, encode("ok", seq))
        elif call == "do_step":  # with inputs: set_inputs, then do_step
            t, H = finite_number(h, "t"), finite_number(h, "H")
            if not H > 0:
                raise ProtocolError("value", f"H = {H} must be > 0")
            if msg.arrays:
                self._set_inputs(msg.arrays)
            report = self._step(peer, seq, t, H)
            outputs = {f"outputs/{k}": v for k, v in s.get_outputs().items()}
            self._send(peer, encode("step", seq, outputs, report=encode_report(report)))
        elif call == "restore_state":
            state = msg.arrays.get("state")
            if state is None or state.shape != (self.n_state,):
                raise ProtocolError("shape", f"restore_state needs 'state' of shape "
                                    f"[{self.n_state}]")
            s.restore_state(state)
            self._send(peer, encode("ok", seq))
        elif call == "recording":
            self._send(peer, encode("recording", seq, recording=self.recording))
        else:  # get_outputs, save_state, record, snapshot: arrays back
            values = {"save_state": lambda: {"state": s.save_state()}}.get(
                call, getattr(s, call))()
            self._send(peer, encode("arrays", seq, {k: np.asarray(v, float)
                                                    for k, v in values.items()}))

    def _set_inputs(self, arrays: dict) -> None:
        s = self.sub
        values = check_arrays(arrays, s.inputs, "values", "values/")
        rates = (check_arrays(arrays, s.inputs, "rates", "rates/")
                 if any(k.startswith("rates/") for k in arrays) else None)
        s.set_inputs(values, rates)

    def _step(self, peer: bytes, seq: int, t: float, H: float):
        """``do_step``; while it runs, ``busy`` every ``heartbeat`` s.  Steps run in a thread
        (the serving thread sends the heartbeats) unless the last one took less than half a
        heartbeat: then inline (a thread per short step would double its round trip)."""
        if not self.heartbeat or self._last_step < self.heartbeat / 2:
            t0 = time.monotonic()
            report = self.sub.do_step(t, H)
            self._last_step = time.monotonic() - t0
            return report
        box: dict = {}

        def run() -> None:
            try:
                box["report"] = self.sub.do_step(t, H)
            except BaseException as exc:  # re-raised in the serving thread
                box["error"] = exc

        t0 = time.monotonic()
        worker = threading.Thread(target=run, daemon=True)
        worker.start()
        while True:
            worker.join(self.heartbeat)
            if not worker.is_alive():
                break
            self._send(peer, encode("busy", seq))
        self._last_step = time.monotonic() - t0
        if "error" in box:
            raise box["error"]
        return box["report"]


def serve(subsystem: Subsystem, bind: str, *, side: str, case_fields: dict[str, str],
          auth: ServerAuth | None = None, timeout: float = 60.0,
          heartbeat: float | None = 1.0, allow_remote: bool = False,
          parent: int | None = None, ready=None) -> str:
    """Serve ``subsystem`` at ``bind`` for one session; returns why it ended.
    ``ready(address)`` is called once bound (e.g. to print the address)."""
    server = Server(subsystem, bind, side=side, case_fields=case_fields, auth=auth,
                    timeout=timeout, heartbeat=heartbeat, allow_remote=allow_remote, parent=parent)
    if ready is not None:
        ready(server.address)
    return server.serve_forever()
