"""A subsystem served by another process: every contract call becomes a message (DEALER socket).

``start_step`` sends the ``do_step`` request and returns; ``wait_step`` receives its reply, so a
master stepping two remote sides concurrently (Jacobi) waits for the slower one only.  The step
reply carries the outputs at ``t + H`` (cached until the inputs or the state change), and
``set_inputs`` travels with the next ``do_step`` (or, before any other call, as a pipelined
message whose acknowledgement is read with the next reply), so a macro-step exchange costs one
round trip per side; with ``shm`` over ``ipc://`` that round trip goes through shared memory
(:mod:`.shm`), everything else over the socket.

A peer that does not answer within ``timeout`` seconds (a server reporting ``busy`` during a
long step extends it), or whose connection drops, raises :class:`PeerDead` naming the side,
the address and the simulated time.
"""
from __future__ import annotations

import time
import weakref
from pathlib import Path

import numpy as np
import zmq

from ..cosim.subsystem import Recording, StepReport, Subsystem
from ..errors import SubsystemDiverged
from .protocol import (
    REPLIES,
    ProtocolError,
    check_arrays,
    decode,
    decode_recording,
    decode_report,
    encode,
    recording_shapes,
)
from .security import ClientAuth, check_address, secure_client
from .server import fields_hash
from .shm import AVAILABLE as SHM_AVAILABLE
from .shm import FLAG_RATES, FLAG_VALUES, REP, REQ, Channel, pack, unpack

SPIN_CLIENT = 2e-3  # s a master waiting for a shared-memory step reply spins before blocking

MONITOR = zmq.EVENT_CONNECTED | zmq.EVENT_DISCONNECTED | zmq.EVENT_CONNECT_RETRIED | getattr(
    zmq, "EVENT_HANDSHAKE_FAILED_AUTH", 0) | getattr(zmq, "EVENT_HANDSHAKE_FAILED_PROTOCOL", 0)


class TransportError(RuntimeError):
    """The link to a remote side failed (``side``, ``address``, simulated time ``t``)."""

    def __init__(self, side: str, address: str, t: float | None, what: str):
        self.side, self.address, self.t, self.what = side, address, t, what
        when = "" if t is None else f" at t = {t:.7g} s"
        super().__init__(f"side '{side}' at {address}{when}: {what}")


class PeerDead(TransportError):
    """No answer within the timeout, or the connection dropped."""


class RemoteError(TransportError):
    """The server answered with an error (``code`` of the protocol)."""

    def __init__(self, side, address, t, code: str, message: str):
        self.code = code
        super().__init__(side, address, t, f"{code}: {message}")


def _close(ctx, sock, monitor, process, link: dict, cleanups: list) -> None:
    """Close the link; a proxy dropped without :meth:`terminate` still tells its server to exit
    (best effort) and reaps its worker (killed if it does not exit within 10 s)."""
    if link["connected"] and not link["terminated"]:
        try:
            sock.send_multipart(encode("terminate", link["seq"]), flags=zmq.NOBLOCK)
        except zmq.ZMQError:
            pass
    if link.get("channel") is not None:
        link.pop("channel").close()
    sock.close(linger=500)
    monitor.close(linger=0)
    ctx.term()
    if process is not None and process.poll() is None:
        try:
            process.wait(10.0)
        except Exception:  # still alive: no orphan
            process.kill()
            process.wait()
    for f in cleanups:
        f()


class RemoteSubsystem(Subsystem):
    """The subsystem of ``side`` served at ``address`` (checked against ``case_fields``).

    ``process``: a local worker (``subprocess.Popen``) this proxy owns; reaped (killed if need
    be) by :meth:`terminate` or when the proxy is collected.  ``shm``: over ``ipc://``, ask for
    the shared-memory data path of the steps (:mod:`railcosim.transport.shm`).
    """

    def __init__(self, address: str, side: str, case_fields: dict[str, str], *,
                 timeout: float = 60.0, auth: ClientAuth | None = None, process=None,
                 shm: bool = False):
        self.address, self.side, self.timeout = check_address(address), side, float(timeout)
        self.t: float | None = None
        self._acks, self._pending, self._deferred = [], None, None
        self._outputs: dict[str, np.ndarray] | None = None
        self._link = {"seq": 0, "connected": False, "terminated": False}
        self._closed = False
        self.ctx = zmq.Context()
        self.sock = self.ctx.socket(zmq.DEALER)
        self.sock.linger = 0
        try:
            secure_client(self.sock, auth)
        except ValueError as exc:
            self.ctx.destroy(linger=0)
            raise TransportError(side, address, None, str(exc)) from None
        self.monitor = self.sock.get_monitor_socket(MONITOR)
        self._cleanups: list = []
        self._finalizer = weakref.finalize(self, _close, self.ctx, self.sock, self.monitor,
                                           process, self._link, self._cleanups)
        self.process = process
        self.sock.connect(address)
        hello = {"side": side, "case_hash": fields_hash(case_fields), "case_fields": case_fields,
                 "timeout": self.timeout}
        if auth is not None and auth.token:
            hello["token"] = auth.token
        self.channel: Channel | None = None
        if shm and SHM_AVAILABLE and self.address.startswith("ipc://"):
            hello["shm"] = True
        h = self._call("hello", **hello).header
        self._declare(h)
        if "shm" in hello and isinstance(h.get("shm"), dict):
            self._attach(h["shm"])

    def _attach(self, d: dict) -> None:
        """Map the server's shared-memory file (checked: where and how large), then remove
        its names; on any failure the steps go over the socket."""
        sock_path = self.address[len("ipc://"):]
        try:
            path, bells = str(d["path"]), [str(b) for b in d["doorbells"]]
            folders = {"/dev/shm", str(Path(sock_path).parent)}
            if (str(Path(path).parent) not in folders or len(bells) != 2
                    or not all(b.startswith(sock_path + ".") for b in bells)):
                raise ValueError(f"shared memory at {path} {bells}")
            ch = Channel(path, (bells[0], bells[1]), sum(self.inputs.values()),
                         sum(self.outputs.values()), create=False)
        except (KeyError, TypeError, ValueError, OSError):
            return
        ch.unlink()
        self.channel = self._link["channel"] = ch

    def _declare(self, h: dict) -> None:
        try:
            self.name = str(h["name"])
            self.inputs = {str(k): int(n) for k, n in h["inputs"].items()}
            self.outputs = {str(k): int(n) for k, n in h["outputs"].items()}
            self.feedthrough = tuple(str(k) for k in h["feedthrough"])
            self.state_size, self.max_elements = int(h["state_size"]), int(h["max_elements"])
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise self._error(ProtocolError("malformed", f"hello reply: {exc}")) from None
        self._recording = decode_recording(h.get("recording"))
        self._shapes = recording_shapes(self._recording)

    # -- messaging ---------------------------------------------------------------------------
    def _error(self, exc: ProtocolError) -> TransportError:
        return RemoteError(self.side, self.address, self.t, exc.code, exc.message)

    def _send(self, call: str, arrays=None, **fields) -> int:
        if self._closed:
            raise TransportError(self.side, self.address, self.t, "already terminated")
        if self._pending is not None:
            raise RuntimeError(f"{self.side}: {call} between start_step and wait_step")
        seq = self._link["seq"]
        self._link["seq"] += 1
        self.sock.send_multipart(encode(call, seq, arrays, **fields))
        return seq

    def _call(self, call: str, arrays=None, **fields):
        self._flush_inputs()
        return self._receive(self._send(call, arrays, **fields))

    def _receive(self, seq: int, ch: Channel | None = None):
        """The reply to ``seq`` (acknowledgements of pipelined calls read on the way); with
        ``ch``, a step answered in shared memory (None returned when it is there)."""
        deadline = time.monotonic() + self.timeout
        poller = zmq.Poller()
        poller.register(self.sock, zmq.POLLIN)
        poller.register(self.monitor, zmq.POLLIN)
        if ch is not None:
            poller.register(ch.fds[REP], zmq.POLLIN)
            if ch.spin(REP, seq, SPIN_CLIENT):
                return None
        while True:
            if ch is not None and ch.ints[REP] == seq:
                return None
            wait = deadline - time.monotonic()
            if wait <= 0:
                raise PeerDead(self.side, self.address, self.t,
                               f"no answer within cosim.timeout = {self.timeout:g} s"
                               + ("" if self._link["connected"] else " (no server there, or "
                                  "authentication refused)"))
            events = dict(poller.poll(int(wait * 1000) + 1))
            if ch is not None and ch.fds[REP] in events:
                ch.drain(REP)
            if self.monitor in events:
                from zmq.utils.monitor import recv_monitor_message  # imports asyncio: 0.1 s

                self._event(recv_monitor_message(self.monitor))
            if self.sock not in events:
                continue
            frames = self.sock.recv_multipart()
            try:
                msg = decode(frames, REPLIES, self.max_elements if seq else 1 << 20, finite=False)
            except ProtocolError as exc:
                raise self._error(exc) from None
            self._link["connected"] = True
            if msg.call == "busy":
                deadline = time.monotonic() + self.timeout
                continue
            if msg.call == "error":
                if msg.seq in self._acks:
                    self._acks.remove(msg.seq)
                self._raise(msg.header)
            if msg.seq in self._acks:
                self._acks.remove(msg.seq)
                continue
            if msg.seq != seq:
                raise self._error(ProtocolError("sequence", f"reply {msg.seq} to request {seq}"))
            return msg

    def _event(self, event: dict) -> None:
        e = event["event"]
        if e == zmq.EVENT_CONNECTED:
            self._link["connected"] = True
        elif e == zmq.EVENT_DISCONNECTED:
            raise PeerDead(self.side, self.address, self.t, "the connection dropped (server "
                           "died?)")
        elif e == zmq.EVENT_CONNECT_RETRIED and not self._link["connected"]:
            raise PeerDead(self.side, self.address, self.t, "no server there (connection "
                           "refused)")
        elif e != zmq.EVENT_CONNECT_RETRIED:
            raise TransportError(self.side, self.address, self.t,
                                 "authentication refused (ZeroMQ handshake failed)")

    def _raise(self, h: dict):
        code, message = str(h.get("code")), str(h.get("message"))
        if code == "diverged":
            raise SubsystemDiverged(str(h.get("subsystem", self.side)), float(h.get("time", 0)),
                                    str(h.get("quantity", message)), h.get("value"))
        if code in ("value", "shape"):
            raise ValueError(f"{self.side}: {message}")
        raise RemoteError(self.side, self.address, self.t, code, message)

    def _inputs(self, prefix: str, values) -> dict[str, np.ndarray]:
        try:
            return {prefix + k: v for k, v in
                    check_arrays({k: np.asarray(v, float) for k, v in values.items()},
                                 self.inputs, prefix.rstrip("/")).items()}
        except ProtocolError as exc:
            raise ValueError(f"{self.side}: {exc.message}") from None

    # -- the contract ------------------------------------------------------------------------
    def initialize(self, t0: float, inputs) -> None:
        self._outputs, self.t = None, float(t0)
        self._call("initialize", self._inputs("inputs/", inputs), t0=float(t0))

    def start_from(self, t0: float, inputs, x0: np.ndarray) -> None:
        self._outputs, self.t = None, float(t0)
        arrays = {**self._inputs("inputs/", inputs), "x0": np.asarray(x0, float)}
        self._call("start_from", arrays, t0=float(t0))

    def set_inputs(self, values, rates=None) -> None:
        arrays = self._inputs("values/", values)
        if rates is not None:
            arrays.update(self._inputs("rates/", rates))
        self._outputs, self._deferred = None, arrays

    def _flush_inputs(self) -> None:
        """Send inputs held back for the next ``do_step`` before any other call."""
        if self._deferred is not None:
            arrays, self._deferred = self._deferred, None
            self._acks.append(self._send("set_inputs", arrays))

    def start_step(self, t: float, H: float) -> None:
        arrays, self._deferred, self._outputs = self._deferred, None, None
        self.t = float(t)  # the contract: the side's current time (also after a restore)
        ch = self.channel if not self._acks else None
        if ch is None:
            seq = self._send("do_step", arrays, t=float(t), H=float(H))
        else:  # the shared-memory data path: payload, then the seq, then the doorbell
            if self._closed:
                raise TransportError(self.side, self.address, self.t, "already terminated")
            seq = self._link["seq"]
            self._link["seq"] += 1
            ch.th[:] = (t, H)
            flags = 0
            if arrays:
                flags = FLAG_VALUES | (FLAG_RATES if len(arrays) > len(self.inputs) else 0)
                pack(ch.values, self.inputs, arrays, "values/")
                if flags & FLAG_RATES:
                    pack(ch.rates, self.inputs, arrays, "rates/")
            ch.ints[2] = flags
            ch.ints[REQ] = seq
            ch.ring(REQ)
        self._pending = (seq, float(t) + float(H), ch)

    def wait_step(self) -> StepReport:
        seq, t_next, ch = self._pending
        self._pending = None
        msg = self._receive(seq, ch)
        try:
            if msg is None:  # in shared memory
                report = StepReport(*ch.ints[4:8].tolist())
                self._outputs = unpack(ch.outputs, self.outputs)
            else:
                report = decode_report(msg.header.get("report"))
                self._outputs = check_arrays(msg.arrays, self.outputs, "outputs", "outputs/")
        except ProtocolError as exc:
            raise self._error(exc) from None
        self.t = t_next
        return report

    def do_step(self, t: float, H: float) -> StepReport:
        self.start_step(t, H)
        return self.wait_step()

    def _arrays(self, call: str) -> dict[str, np.ndarray]:
        return self._call(call).arrays

    def get_outputs(self) -> dict[str, np.ndarray]:
        if self._outputs is None:
            try:
                self._outputs = check_arrays(self._arrays("get_outputs"), self.outputs, "outputs")
            except ProtocolError as exc:
                raise self._error(exc) from None
        return {k: v.copy() for k, v in self._outputs.items()}

    def save_state(self) -> np.ndarray:
        state = self._arrays("save_state").get("state")
        if state is None or state.shape != (self.state_size,):
            raise self._error(ProtocolError("shape", "save_state reply of the wrong shape"))
        return state

    def restore_state(self, state: np.ndarray) -> None:
        state = np.asarray(state, float)
        if state.shape != (self.state_size,):
            raise ValueError(f"{self.side}: state of shape {state.shape}, declared "
                             f"({self.state_size},)")
        self._outputs, self.t = None, None  # the side's own state format: time unknown here
        self._call("restore_state", {"state": state})

    def recording(self) -> Recording:
        return self._recording

    def _recorded(self, call: str) -> dict[str, np.ndarray]:
        values = self._arrays(call)
        shapes = self._shapes[call]
        for k, v in values.items():
            want = shapes.get(k)
            if want is None or len(want) != v.ndim or any(
                    n >= 0 and n != m for n, m in zip(want, v.shape, strict=False)):
                raise self._error(ProtocolError("shape", f"{call} {k!r}: shape "
                                                f"{list(v.shape)}, declared {want}"))
        return values

    def record(self) -> dict[str, np.ndarray]:
        return self._recorded("record")

    def snapshot(self) -> dict[str, np.ndarray]:
        return self._recorded("snapshot")

    def on_close(self, cleanup) -> None:
        """Call ``cleanup()`` once the link is closed and the worker reaped."""
        self._cleanups.append(cleanup)

    def terminate(self) -> None:
        """Tell the server to exit (best effort), close the link, reap an owned worker."""
        if self._closed:
            return
        try:
            if self._pending is None and self._link["connected"]:
                self.timeout = min(self.timeout, 5.0)
                self._call("terminate")
                self._link["terminated"] = True
        except (TransportError, SubsystemDiverged, ValueError):
            pass
        finally:
            self._closed = True
            self._finalizer()
