"""A two-mass vehicle served over the railcosim protocol (docs/protocol.md) — pyzmq and msgpack
only, no railcosim: what a solver in another language would implement.

The vehicle is the *upper* side of a wheel/rail split with X–T coupling: it receives the rail
displacement under the wheel (``contact.b.x``, m, down) and returns the Hertz contact force
(``contact.force``, N, compression positive).  Wheel (mass m_w) and car body (m_b) are joined
by a suspension (k, c); positive downward, displacements from the unloaded geometry::

    m_b a_b + c (v_b - v_w) + k (x_b - x_w)        = m_b g
    m_w a_w + c (v_w - v_b) + k (x_w - x_b) + f_c  = m_w g,   f_c = K_H max(x_w - u, 0)^1.5

integrated by Newmark's average acceleration (Newton on each micro-step dt).  ``--body-mass 0``
leaves the wheel alone.  Usage::

    python examples/two_mass_server.py tcp://127.0.0.1:5556 --wheel-mass 2000 --body-mass 8000
"""
from __future__ import annotations

import argparse
import math
import struct

import msgpack
import zmq

VERSION, G = 1, 9.81
IN, OUT = "contact.b.x", "contact.force"


class TwoMass:
    def __init__(self, m_w, m_b, k, c, k_h, dt):
        self.m_w, self.m_b, self.k, self.c, self.k_h, self.dt = m_w, m_b, k, c, k_h, dt
        self.state = [0.0] * 10  # t, x_w, x_b, v_w, v_b, a_w, a_b, u0, rate, t_set
        self.last = (0.0, 0.0)

    def u(self, t):
        s = self.state
        return s[7] + s[8] * (t - s[9])

    def force(self, x_w, t):
        return self.k_h * max(x_w - self.u(t), 0.0) ** 1.5

    def initialize(self, t0, u0):
        """Static equilibrium under the rail displacement ``u0``."""
        load = (self.m_w + self.m_b) * G
        x_w = u0 + (load / self.k_h) ** (2 / 3)
        x_b = x_w + (self.m_b * G / self.k if self.m_b else 0.0)
        self.state = [t0, x_w, x_b, 0.0, 0.0, 0.0, 0.0, u0, 0.0, t0]
        self.last = (load, x_w - u0)  # contact force and compression of the last micro-step

    def set_inputs(self, u0, rate):
        self.state[7:10] = [u0, rate, self.state[0]]

    def residual(self, x, v, a, t):
        x_w, x_b = x
        f_s = self.k * (x_w - x_b) + self.c * (v[0] - v[1]) if self.m_b else 0.0
        r_w = self.m_w * a[0] + f_s + self.force(x_w, t) - self.m_w * G
        return [r_w, self.m_b * a[1] - f_s - self.m_b * G if self.m_b else 0.0]

    def micro_step(self, h):
        s = self.state
        t1 = s[0] + h
        x0, v0, a0 = [s[1], s[2]], [s[3], s[4]], [s[5], s[6]]
        x = [x0[i] + h * v0[i] + h * h / 4 * a0[i] for i in (0, 1)]  # a_{n+1} = a_n guess
        for _ in range(50):
            a = [4 / h**2 * (x[i] - x0[i] - h * v0[i]) - a0[i] for i in (0, 1)]
            v = [v0[i] + h / 2 * (a0[i] + a[i]) for i in (0, 1)]
            r = self.residual(x, v, a, t1)
            delta = x[0] - self.u(t1)
            kc = 1.5 * self.k_h * math.sqrt(delta) if delta > 0 else 0.0
            ks = (self.k + 2 / h * self.c) if self.m_b else 0.0
            j = [[4 / h**2 * self.m_w + ks + kc, -ks],
                 [-ks, 4 / h**2 * self.m_b + ks if self.m_b else 1.0]]
            det = j[0][0] * j[1][1] - j[0][1] * j[1][0]
            dx = [(r[0] * j[1][1] - r[1] * j[0][1]) / det, (j[0][0] * r[1] - j[1][0] * r[0]) / det]
            x = [x[0] - dx[0], x[1] - dx[1]]
            if abs(dx[0]) + abs(dx[1]) <= 1e-15 + 1e-13 * abs(x[0]):
                break
        a = [4 / h**2 * (x[i] - x0[i] - h * v0[i]) - a0[i] for i in (0, 1)]
        v = [v0[i] + h / 2 * (a0[i] + a[i]) for i in (0, 1)]
        s[0:7] = [t1, x[0], x[1], v[0], v[1], a[0], a[1]]

    def do_step(self, t, H):
        n = max(math.ceil(H / self.dt - 1e-9), 1)
        for _ in range(n):
            self.micro_step(H / n)
        self.state[0] = t + H
        self.last = (self.force(self.state[1], self.state[0]), self.state[1] - self.u(t + H))
        if not all(math.isfinite(q) for q in self.state):
            raise ArithmeticError("state not finite")
        return n


def frames(call, seq, arrays=(), **fields):
    """A protocol message: msgpack header + raw little-endian float64 frames."""
    header = {"v": VERSION, "call": call, "seq": seq,
              "arrays": [[name, "f8", [len(vals)]] for name, vals in arrays], **fields}
    return [msgpack.packb(header)] + [struct.pack(f"<{len(v)}d", *v) for _, v in arrays]


def array(header, data, name):
    for (n, dtype, shape), frame in zip(header.get("arrays", []), data, strict=False):
        if n == name and dtype == "f8" and len(frame) == 8 * math.prod(shape):
            return list(struct.unpack(f"<{len(frame) // 8}d", frame))
    raise ValueError(f"array {name!r} missing or malformed")


def recording(vehicle):
    """What the vehicle records (railcosim's names: its recorder writes them)."""
    var = lambda name, dim, units, long_name: {"name": name, "dims": [dim], "units": units,  # noqa: E731
                                               "long_name": long_name, "attrs": {}}
    dofs = ["wheel", "body"] if vehicle.m_b else ["wheel"]
    return {"coordinates": [
                {"name": "contact", "values": [0], "units": "1", "long_name": "contact index"},
                {"name": "vehicle_dof", "values": dofs, "units": "1", "long_name": "vehicle DOF"}],
            "series": [var("contact_force", "contact", "N", "wheel/rail contact force"),
                       var("contact_compression", "contact", "m", "Hertz compression"),
                       var("wheel_displacement", "contact", "m", "wheel displacement"),
                       var("vehicle_displacement", "vehicle_dof", "m", "vehicle DOFs")],
            "snapshots": [], "attrs": {}}


def handle(vehicle, h, data):
    """Reply (call, arrays, fields) to one request."""
    call, s = h["call"], vehicle.state
    if call == "hello":
        fields = h.get("case_fields", {})
        if h.get("side") != "upper" or fields.get("cosim.split") != '"wheel_rail"' or \
                fields.get("cosim.coupling") != '"X-T"':
            return "error", [], {"code": "case", "message": "this server is the upper side "
                                 "of a wheel_rail X-T split"}
        return "hello", [], {"name": "two-mass vehicle", "side": "upper", "inputs": {IN: 1},
                             "outputs": {OUT: 1}, "feedthrough": [OUT], "state_size": 10,
                             "max_elements": 10, "heartbeat": None,
                             "recording": recording(vehicle)}
    if call == "initialize":
        vehicle.initialize(h["t0"], array(h, data, "inputs/" + IN)[0])
    elif call == "set_inputs" or (call == "do_step" and data):
        rates = array(h, data, "rates/" + IN)[0] if any(
            d[0] == "rates/" + IN for d in h["arrays"]) else 0.0
        vehicle.set_inputs(array(h, data, "values/" + IN)[0], rates)
    if call == "do_step":
        n = vehicle.do_step(h["t"], h["H"])
        report = {"micro_steps": n, "newton_iterations": 0, "rejected_steps": 0,
                  "above_tolerance_steps": 0}
        return "step", [("outputs/" + OUT, [vehicle.force(s[1], s[0])])], {"report": report}
    if call == "get_outputs":
        return "arrays", [(OUT, [vehicle.force(s[1], s[0])])], {}
    if call == "save_state":
        return "arrays", [("state", list(s))], {}
    if call == "restore_state":
        vehicle.state = array(h, data, "state")
    if call == "record":  # the contact of the last micro-step, as railcosim's structures do
        dofs = [s[1], s[2]] if vehicle.m_b else [s[1]]
        return "arrays", [("contact_force", [vehicle.last[0]]),
                          ("contact_compression", [vehicle.last[1]]),
                          ("wheel_displacement", [s[1]]), ("vehicle_displacement", dofs)], {}
    if call == "snapshot":
        return "arrays", [], {}
    if call == "recording":
        return "recording", [], {"recording": recording(vehicle)}
    if call not in ("initialize", "set_inputs", "restore_state", "terminate"):
        return "error", [], {"code": "call", "message": f"{call} not supported"}
    return "ok", [], {}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("bind")
    p.add_argument("--wheel-mass", type=float, default=2000.0, help="kg")
    p.add_argument("--body-mass", type=float, default=8000.0, help="kg (0: the wheel alone)")
    p.add_argument("--stiffness", type=float, default=1e6, help="suspension k [N/m]")
    p.add_argument("--damping", type=float, default=2e4, help="suspension c [N s/m]")
    p.add_argument("--hertz", type=float, default=92.86e9, help="K_H [N/m^1.5]")
    p.add_argument("--dt", type=float, default=1e-6, help="micro-step [s]")
    p.add_argument("--timeout", type=float, default=60.0, help="exit after this silence [s]")
    a = p.parse_args()
    vehicle = TwoMass(a.wheel_mass, a.body_mass, a.stiffness, a.damping, a.hertz, a.dt)
    sock = zmq.Context().socket(zmq.ROUTER)
    sock.bind(a.bind)
    print("ready", sock.getsockopt_string(zmq.LAST_ENDPOINT), flush=True)
    expected = 0
    while sock.poll(int(a.timeout * 1000)):
        peer, head, *data = sock.recv_multipart()
        try:
            h = msgpack.unpackb(head)
            if not isinstance(h, dict) or h.get("v") != VERSION:
                raise ValueError("version")
            if h.get("seq") != expected:
                raise ValueError(f"sequence: expected {expected}")
            expected += 1
            call, arrays, fields = handle(vehicle, h, data)
            seq = h["seq"]
        except ArithmeticError as exc:
            call, arrays, seq = "error", [], h["seq"]
            fields = {"code": "diverged", "message": str(exc), "subsystem": "two-mass vehicle",
                      "time": vehicle.state[0], "quantity": "state", "value": None}
        except Exception as exc:  # every failure is an error reply, never a crash
            call, arrays, fields, seq = "error", [], {"code": "malformed", "message": str(exc)}, -1
        sock.send_multipart([peer] + frames(call, seq, arrays, **fields))
        if call == "ok" and h.get("call") == "terminate":
            break
    sock.close(linger=1000)


if __name__ == "__main__":
    main()
