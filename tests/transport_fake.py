"""A small subsystem for the transport tests, and its server: ``python transport_fake.py BIND
[--sleep S] [--heartbeat H] [--timeout T] [--parent PID] [--token TOK] [--server-key F
--client-keys DIR] [--allow-remote]``.

State: x' = u (two channels), outputs y = x; records the series ``x`` over the string
coordinate ``probe`` and the snapshot ``field`` over the numeric coordinate ``mode``.
Diverges when |x| > 1e6; each step sleeps ``sleep`` seconds (a slow solver).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from railcosim.cosim.subsystem import Coordinate, Recording, StepReport, Subsystem, Variable  # noqa: E402
from railcosim.errors import SubsystemDiverged  # noqa: E402
from railcosim.transport.security import ServerAuth  # noqa: E402
from railcosim.transport.server import serve  # noqa: E402

FIELDS = {"case": '"fake"'}


class Fake(Subsystem):
    name = "fake"
    inputs = {"u": 2}
    outputs = {"y": 2}

    def __init__(self, sleep: float = 0.0):
        self.sleep = sleep
        self.t, self.x = 0.0, np.zeros(2)
        self.u, self.r = np.zeros(2), np.zeros(2)

    def initialize(self, t0, inputs):
        self.t, self.x = float(t0), np.zeros(2)
        self.set_inputs(inputs)

    def start_from(self, t0, inputs, x0):
        if np.asarray(x0).shape != (2,):
            raise ValueError("x0 must have 2 values")
        self.initialize(t0, inputs)
        self.x = np.array(x0, float)

    def set_inputs(self, values, rates=None):
        if np.asarray(values["u"]).shape != (2,):
            raise ValueError("u must have 2 values")
        self.u = np.array(values["u"], float)
        self.r = np.zeros(2) if rates is None else np.array(rates["u"], float)

    def do_step(self, t, H):
        if abs(t - self.t) > 1e-12:
            raise RuntimeError(f"step from {t}, state at {self.t}")
        if self.sleep:
            time.sleep(self.sleep)
        self.x = self.x + H * self.u + 0.5 * H * H * self.r
        self.u = self.u + H * self.r
        self.t = t + H
        if np.max(np.abs(self.x)) > 1e6:
            raise SubsystemDiverged(self.name, self.t, "x", float(np.max(np.abs(self.x))))
        return StepReport(micro_steps=1)

    def get_outputs(self):
        return {"y": self.x.copy()}

    def save_state(self):
        return np.concatenate([[self.t], self.x, self.u, self.r])

    def restore_state(self, state):
        self.t, self.x, self.u, self.r = state[0], state[1:3].copy(), state[3:5].copy(), \
            state[5:7].copy()

    def recording(self):
        return Recording(
            (Coordinate("probe", np.array(["a", "b"]), "1", "probe"),
             Coordinate("mode", np.array([1.0, 2.0, 3.0]), "1", "mode")),
            (Variable("x", ("probe",), "m", "state", {"note": "fake"}),),
            (Variable("field", ("mode",), "m", "field"),))

    def record(self):
        return {"x": self.x.copy()}

    def snapshot(self):
        return {"field": np.array([self.x[0], self.x[1], self.t])}

    def probes(self):
        return {"x": self.x.copy()}


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("bind")
    p.add_argument("--sleep", type=float, default=0.0)
    p.add_argument("--heartbeat", type=float, default=0.0)
    p.add_argument("--timeout", type=float, default=60.0)
    p.add_argument("--parent", type=int, default=None)
    p.add_argument("--token", default=None)
    p.add_argument("--server-key", default=None)
    p.add_argument("--client-keys", default=None)
    p.add_argument("--allow-remote", action="store_true")
    a = p.parse_args()
    auth = (ServerAuth(a.server_key and Path(a.server_key), a.client_keys and Path(a.client_keys),
                       a.token) if a.token or a.server_key else None)
    why = serve(Fake(a.sleep), a.bind, side="lower", case_fields=FIELDS, auth=auth,
                timeout=a.timeout, heartbeat=a.heartbeat or None, parent=a.parent,
                allow_remote=a.allow_remote,
                ready=lambda addr: print("ready", addr, flush=True))
    print("ended", why, flush=True)
