"""Wire format of the subsystem protocol (``docs/protocol.md``): bounded, versioned, no pickle.

A message is a multipart ZeroMQ message: frame 0 is a msgpack map (the header)::

    {"v": PROTOCOL_VERSION, "call": str, "seq": int,
     "arrays": [[name, "f8", [n0, n1, ...]], ...], ...call-specific small fields}

followed by one frame per declared array: the raw little-endian float64 values, C order.
:func:`decode` checks everything a peer sends (header size and type, version, call, array
descriptors, frame lengths, bounds, finite values where required) and raises
:class:`ProtocolError` with a code that is sent back as ``{"call": "error", "code", "message"}``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import msgpack
import numpy as np

from ..cosim.subsystem import Coordinate, Recording, StepReport, Variable

PROTOCOL_VERSION = 1
MAX_HEADER = 64 * 1024  # bytes of frame 0
MAX_ARRAYS = 4096  # arrays in one message
WIRE = np.dtype("<f8")

REQUESTS = ("hello", "initialize", "start_from", "set_inputs", "do_step", "get_outputs",
            "save_state", "restore_state", "recording", "record", "snapshot", "terminate")
REPLIES = ("hello", "ok", "step", "arrays", "recording", "busy", "error")
ERROR_CODES = ("malformed", "version", "call", "sequence", "size", "shape", "dtype", "nonfinite",
               "state", "case", "auth", "session", "diverged", "value", "failed")


class ProtocolError(Exception):
    """A message that breaks the protocol (``code`` one of ``ERROR_CODES``)."""

    def __init__(self, code: str, message: str):
        self.code, self.message = code, message
        super().__init__(f"{code}: {message}")


@dataclass
class Message:
    call: str
    seq: int
    header: dict
    arrays: dict[str, np.ndarray]


def encode(call: str, seq: int, arrays: dict[str, np.ndarray] | None = None,
           **fields) -> list[bytes]:
    """Frames of one message (header + one float64 frame per array)."""
    arrays = arrays or {}
    data = [np.ascontiguousarray(a, dtype=WIRE) for a in arrays.values()]
    header = {"v": PROTOCOL_VERSION, "call": call, "seq": int(seq),
              "arrays": [[k, "f8", list(a.shape)] for k, a in zip(arrays, data, strict=True)],
              **fields}
    head = msgpack.packb(header, use_bin_type=True)
    if len(head) > MAX_HEADER:
        raise ProtocolError("size", f"header of {len(head)} bytes > {MAX_HEADER}")
    return [head, *(a.tobytes() for a in data)]


def error_frames(seq: int, code: str, message: str, **fields) -> list[bytes]:
    """An error reply."""
    return encode("error", seq, code=code, message=message[:4000], **fields)


def decode(frames: list[bytes], calls: tuple[str, ...], max_elements: int | None,
           finite: bool = True) -> Message:
    """Parse and check ``frames``: ``calls`` allowed, at most ``max_elements`` float64 values
    per array (None: no arrays allowed), values finite when ``finite``."""
    if not frames:
        raise ProtocolError("malformed", "empty message")
    head = frames[0]
    if len(head) > MAX_HEADER:
        raise ProtocolError("size", f"header of {len(head)} bytes > {MAX_HEADER}")
    try:
        h = msgpack.unpackb(head, raw=False, strict_map_key=True, max_array_len=MAX_ARRAYS,
                            max_map_len=MAX_ARRAYS)
    except Exception as exc:  # msgpack raises several types for bad bytes
        raise ProtocolError("malformed",
                            f"header is no msgpack map ({type(exc).__name__})") from None
    if not isinstance(h, dict):
        raise ProtocolError("malformed", "header is no msgpack map")
    if h.get("v") != PROTOCOL_VERSION:
        raise ProtocolError("version", f"protocol version {h.get('v')!r}; this peer speaks "
                            f"{PROTOCOL_VERSION}")
    call, seq, desc = h.get("call"), h.get("seq"), h.get("arrays", [])
    if call not in calls:
        raise ProtocolError("call", f"call {call!r} not allowed here; one of {list(calls)}")
    if not isinstance(seq, int) or isinstance(seq, bool) or seq < -1:  # -1: error of no request
        raise ProtocolError("malformed", f"seq {seq!r} is no integer >= -1")
    if not isinstance(desc, list):
        raise ProtocolError("malformed", "arrays is no list")
    if len(desc) != len(frames) - 1:
        raise ProtocolError("malformed", f"{len(desc)} arrays declared, {len(frames) - 1} "
                            "frames sent (truncated message?)")
    arrays = {}
    for d, frame in zip(desc, frames[1:], strict=False):
        name, arr = _array(d, frame, max_elements)
        if finite and not np.isfinite(arr).all():
            raise ProtocolError("nonfinite", f"array {name!r} has non-finite values")
        arrays[name] = arr
    return Message(call, seq, h, arrays)


def _array(d, frame: bytes, max_elements: int | None) -> tuple[str, np.ndarray]:
    if not (isinstance(d, list) and len(d) == 3 and isinstance(d[0], str)
            and isinstance(d[2], list) and all(isinstance(n, int) and n >= 0 for n in d[2])):
        raise ProtocolError("malformed", f"array descriptor {str(d)[:80]} is not "
                            "[name, dtype, [shape...]]")
    name, dtype, shape = d
    if dtype != "f8":
        raise ProtocolError("dtype", f"array {name!r}: dtype {dtype!r}; only 'f8'")
    n = math.prod(shape)
    if max_elements is None or n > max_elements:
        raise ProtocolError("size", f"array {name!r} of {n} values > the declared bound "
                            f"{max_elements}")
    if len(frame) != 8 * n:
        raise ProtocolError("shape", f"array {name!r}: {len(frame)} bytes for shape {shape}")
    return name, np.frombuffer(frame, dtype=WIRE).astype(float).reshape(shape)  # own copy


def finite_number(h: dict, key: str) -> float:
    """The finite float field ``key`` of a header."""
    v = h.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ProtocolError("nonfinite" if isinstance(v, float) else "malformed",
                            f"{key} must be a finite number, got {v!r}")
    return float(v)


def check_arrays(arrays: dict[str, np.ndarray], declared: dict[str, int], what: str,
                 prefix: str = "") -> dict[str, np.ndarray]:
    """The arrays named ``prefix + name`` with exactly the declared names and lengths."""
    got = {k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)}
    if set(got) != set(declared):
        raise ProtocolError("shape", f"{what}: names {sorted(got)}, declared {sorted(declared)}")
    for k, n in declared.items():
        if got[k].shape != (n,):
            raise ProtocolError("shape", f"{what} {k!r}: shape {list(got[k].shape)}, declared "
                                f"[{n}]")
    return got


# -- structured values -------------------------------------------------------------------------
REPORT_FIELDS = tuple(StepReport.__dataclass_fields__)


def encode_report(r: StepReport) -> dict:
    return {k: getattr(r, k) for k in REPORT_FIELDS}


def decode_report(d) -> StepReport:
    if not isinstance(d, dict) or set(d) != set(REPORT_FIELDS):
        raise ProtocolError("malformed", f"step report {str(d)[:80]}")
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in d.values()):
        raise ProtocolError("malformed", "step report fields must be integers")
    return StepReport(**d)


def _coordinate_values(values: np.ndarray) -> list:
    return [str(v) for v in values] if values.dtype.kind in "USO" else [float(v) for v in values]


def _attrs(attrs: dict) -> dict:
    """Attributes as plain numbers and strings."""
    return {str(k): v.item() if isinstance(v, np.generic) else v for k, v in attrs.items()}


def encode_recording(rec: Recording) -> dict:
    """The declaration as plain maps (coordinate values numbers or strings; msgpack or JSON)."""
    var = lambda v: {"name": v.name, "dims": list(v.dims), "units": v.units,  # noqa: E731
                     "long_name": v.long_name, "attrs": _attrs(v.attrs), "dtype": v.dtype}
    return {"coordinates": [{"name": c.name, "values": _coordinate_values(np.asarray(c.values)),
                             "units": c.units, "long_name": c.long_name, "dim": c.dim}
                            for c in rec.coordinates],
            "series": [var(v) for v in rec.series], "snapshots": [var(v) for v in rec.snapshots],
            "attrs": _attrs(rec.attrs)}


def decode_recording(d) -> Recording:
    try:
        coords = tuple(Coordinate(str(c["name"]), np.asarray(c["values"]), str(c["units"]),
                                  str(c["long_name"]), None if c.get("dim") is None
                                  else str(c["dim"])) for c in d["coordinates"])
        var = lambda v: Variable(str(v["name"]), tuple(str(x) for x in v["dims"]),  # noqa: E731
                                 str(v["units"]), str(v["long_name"]), dict(v["attrs"]),
                                 str(v.get("dtype", "f8")))
        return Recording(coords, tuple(var(v) for v in d["series"]),
                         tuple(var(v) for v in d["snapshots"]), dict(d.get("attrs", {})))
    except (KeyError, TypeError, ValueError) as exc:
        raise ProtocolError("malformed", f"recording declaration: {exc}") from None


def recording_shapes(rec: Recording) -> dict[str, dict[str, tuple[int, ...]]]:
    """Shapes of ``record()`` / ``snapshot()`` arrays from the declaration."""
    size = {c.name: len(c.values) for c in rec.coordinates}
    shape = lambda v: tuple(size.get(d, -1) for d in v.dims)  # noqa: E731
    return {"record": {v.name: shape(v) for v in rec.series},
            "snapshot": {v.name: shape(v) for v in rec.snapshots}}
