"""Protocol: round trips, and every kind of malformed message rejected with a structured error
by a real server process, which keeps serving."""
from __future__ import annotations

import msgpack
import numpy as np
import pytest

from railcosim.cosim.subsystem import StepReport
from railcosim.errors import SubsystemDiverged
from railcosim.transport.client import RemoteError, RemoteSubsystem
from railcosim.transport.protocol import (
    MAX_HEADER,
    PROTOCOL_VERSION,
    REQUESTS,
    ProtocolError,
    decode,
    decode_recording,
    decode_report,
    encode,
    encode_recording,
    encode_report,
)
from railcosim.transport.server import fields_hash
from transport_fake import FIELDS, Fake
from transport_util import Raw, fake_server, stop


def test_round_trip_arrays_and_fields():
    a = np.array([[1.0, -2.5e-300], [np.pi, 7.0]])
    msg = decode(encode("set_inputs", 3, {"values/u": a}, extra="x"), REQUESTS, 4)
    assert msg.call == "set_inputs" and msg.seq == 3 and msg.header["extra"] == "x"
    assert msg.arrays["values/u"].tobytes() == a.tobytes()  # bitwise


def test_recording_and_report_round_trip():
    rec = Fake().recording()
    back = decode_recording(msgpack.unpackb(msgpack.packb(encode_recording(rec))))
    assert list(back.coordinates[0].values) == ["a", "b"]
    assert np.array_equal(back.coordinates[1].values, [1.0, 2.0, 3.0])
    assert back.series == rec.series and back.snapshots == rec.snapshots
    r = StepReport(micro_steps=5, newton_iterations=2, rejected_steps=1, above_tolerance_steps=0)
    assert decode_report(encode_report(r)) == r


@pytest.mark.parametrize("frames, code", [
    ([b"\xc1garbage"], "malformed"),
    ([msgpack.packb([1, 2])], "malformed"),
    ([msgpack.packb({"v": 99, "call": "hello", "seq": 0})], "version"),
    ([msgpack.packb({"v": PROTOCOL_VERSION, "call": "exec", "seq": 0})], "call"),
    ([msgpack.packb({"v": PROTOCOL_VERSION, "call": "set_inputs", "seq": 1,
                     "arrays": [["values/u", "f8", [2]]]})], "malformed"),  # truncated
    ([msgpack.packb({"v": PROTOCOL_VERSION, "call": "set_inputs", "seq": 1,
                     "arrays": [["values/u", "i4", [2]]]}), b"\0" * 8], "dtype"),
    ([msgpack.packb({"v": PROTOCOL_VERSION, "call": "set_inputs", "seq": 1,
                     "arrays": [["values/u", "f8", [3]]]}), b"\0" * 16], "shape"),
    ([msgpack.packb({"v": PROTOCOL_VERSION, "call": "set_inputs", "seq": 1,
                     "arrays": [["values/u", "f8", [10**6]]]}), b""], "size"),
    ([b"\x80" + b"\0" * (MAX_HEADER + 1)], "size"),
    (encode("set_inputs", 1, {"values/u": np.array([1.0, np.nan])}), "nonfinite"),
])
def test_decode_rejects(frames, code):
    with pytest.raises(ProtocolError) as e:
        decode(frames, REQUESTS, 100)
    assert e.value.code == code


def _hello(seq=0, **over):
    h = {"side": "lower", "case_hash": fields_hash(FIELDS), "case_fields": FIELDS, **over}
    return encode("hello", seq, **h)


def test_server_rejects_malformed_and_keeps_serving(tmp_path):
    proc, address = fake_server(f"ipc://{tmp_path}/s")
    raw, other = Raw(address), Raw(address)
    try:
        assert raw.ask([b"\x00\xffnot msgpack"])["code"] == "malformed"
        assert raw.ask(encode("initialize", 1, t0=0.0))["code"] == "state"  # before hello
        assert raw.ask(_hello(case_hash="0" * 64, case_fields={"case": '"other"'}))["code"] == \
            "case"
        reply = raw.ask(_hello())
        assert reply["call"] == "hello" and reply["inputs"] == {"u": 2}
        assert other.ask(_hello())["code"] == "session"  # one master at a time
        # rejected before the sequence check: the sequence number is not consumed
        bad = [
            ([b"\xc1"], "malformed"),
            ([msgpack.packb({"v": 0, "call": "get_outputs", "seq": 1})], "version"),
            ([msgpack.packb({"v": PROTOCOL_VERSION, "call": "initialize", "seq": 1, "t0": 0.0,
                             "arrays": [["inputs/u", "f8", [2]]]})], "malformed"),  # truncated
            ([b"\x80" + b"\0" * (MAX_HEADER + 10)], "size"),
            (encode("initialize", 1, {"inputs/u": np.zeros(5000)}, t0=0.0), "size"),
            (encode("initialize", 1, {"inputs/u": np.array([0.0, np.inf])}, t0=0.0),
             "nonfinite"),
            (encode("initialize", 5, {"inputs/u": np.zeros(2)}, t0=0.0), "sequence"),
            # in order, rejected by the call: consumed
            (encode("initialize", 1, {"inputs/u": np.zeros(3)}, t0=0.0), "shape"),
            (encode("initialize", 2, {"inputs/u": np.zeros(2)}, t0=float("nan")), "nonfinite"),
            (encode("get_outputs", 3), "state"),  # before initialize
        ]
        for frames, code in bad:
            reply = raw.ask(frames)
            assert (reply["call"], reply["code"]) == ("error", code), (code, reply)
            assert reply["message"]
        # the session goes on: a valid call with the next sequence number works
        assert raw.ask(encode("initialize", 4, {"inputs/u": np.ones(2)}, t0=0.0))["call"] == "ok"
        assert raw.ask(encode("do_step", 5, t=0.0, H=0.5))["call"] == "step"
        assert raw.ask(encode("do_step", 6, t=0.5, H=-1.0))["code"] == "value"
        assert raw.ask(encode("restore_state", 7, {"state": np.zeros(3)}))["code"] == "shape"
        assert raw.ask(encode("terminate", 8))["call"] == "ok"
        assert proc.wait(10) == 0
    finally:
        raw.close()
        other.close()
        stop(proc)


def test_remote_equals_local_and_forwards_everything(tmp_path):
    proc, address = fake_server(f"ipc://{tmp_path}/s")
    try:
        remote, local = RemoteSubsystem(address, "lower", FIELDS, timeout=10), Fake()
        assert remote.recording().series == local.recording().series
        for s in (remote, local):
            s.initialize(0.0, {"u": np.array([1.0, -2.0])})
            s.set_inputs({"u": np.array([0.3, 0.1])}, {"u": np.array([1.0, 2.0])})
            s.start_step(0.0, 0.25)
            s.wait_step()
            s.do_step(0.25, 0.125)
        for call in ("get_outputs", "record", "snapshot"):
            a, b = getattr(remote, call)(), getattr(local, call)()
            assert a.keys() == b.keys()
            assert all(a[k].tobytes() == b[k].tobytes() for k in a), call
        saved = remote.save_state()
        assert saved.tobytes() == local.save_state().tobytes()
        remote.do_step(0.375, 1.0)
        remote.restore_state(saved)
        assert remote.get_outputs()["y"].tobytes() == local.get_outputs()["y"].tobytes()
        with pytest.raises(ValueError, match="lower"):
            remote.set_inputs({"u": np.zeros(3)})
        remote.set_inputs({"u": np.array([1e9, 0.0])})
        with pytest.raises(SubsystemDiverged) as e:
            remote.do_step(0.375, 1.0)
        assert e.value.subsystem == "fake" and e.value.quantity == "x"
        with pytest.raises(RemoteError, match="failed"):
            remote.do_step(7.0, 1.0)  # the fake's RuntimeError: the subsystem is unusable
        remote.terminate()
        assert proc.wait(10) == 0
        remote.terminate()  # harmless twice
    finally:
        stop(proc)


def test_client_checks_what_the_server_sends(tmp_path):
    """A server breaking its own declaration (bounds, shapes, sequence) is a clear error."""
    import threading

    import zmq
    address = f"ipc://{tmp_path}/rogue"
    ctx = zmq.Context()
    sock = ctx.socket(zmq.ROUTER)
    sock.bind(address)
    replies = [
        lambda s: encode("hello", s, name="rogue", side="lower", inputs={"u": 2},
                         outputs={"y": 2}, feedthrough=[], state_size=3, max_elements=4,
                         heartbeat=None, recording=encode_recording(Fake().recording())),
        lambda s: encode("arrays", s, {"y": np.zeros(50)}),  # above max_elements
        lambda s: encode("arrays", s, {"y": np.zeros(3)}),  # not the declared length
        lambda s: encode("arrays", s, {"state": np.zeros(2)}),  # save_state of another size
        lambda s: encode("arrays", s + 7, {"y": np.zeros(2)}),  # reply to another request
    ]

    def rogue():
        for reply in replies:
            peer, *frames = sock.recv_multipart()
            sock.send_multipart([peer, *reply(decode(frames, REQUESTS, 100).seq)])

    thread = threading.Thread(target=rogue, daemon=True)
    thread.start()
    try:
        r = RemoteSubsystem(address, "lower", FIELDS, timeout=5)
        for call, code in (("get_outputs", "size"), ("get_outputs", "shape"),
                           ("save_state", "shape"), ("get_outputs", "sequence")):
            with pytest.raises(RemoteError, match=code):
                getattr(r, call)()
        thread.join(5)
    finally:
        sock.close(linger=0)
        ctx.term()
