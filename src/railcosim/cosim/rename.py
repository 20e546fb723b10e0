"""A subsystem seen under other input/output names (to connect independently named programs)."""
from __future__ import annotations

import numpy as np

from .subsystem import Recording, StepReport, Subsystem


class Renamed(Subsystem):
    """``sub`` with inputs and outputs renamed: ``names[own_name] = new_name``."""

    def __init__(self, sub: Subsystem, names: dict[str, str]):
        self.sub, self.names = sub, dict(names)
        self.back = {v: k for k, v in self.names.items()}
        self.name = sub.name
        self.inputs = {self.names.get(k, k): n for k, n in sub.inputs.items()}
        self.outputs = {self.names.get(k, k): n for k, n in sub.outputs.items()}
        self.feedthrough = tuple(self.names.get(k, k) for k in sub.feedthrough)

    def _in(self, d):
        return None if d is None else {self.back.get(k, k): v for k, v in d.items()}

    def initialize(self, t0: float, inputs) -> None:
        self.sub.initialize(t0, self._in(inputs))

    def start_from(self, t0: float, inputs, x0: np.ndarray) -> None:
        self.sub.start_from(t0, self._in(inputs), x0)

    @property
    def input_order(self) -> int:
        return self.sub.input_order

    def set_inputs(self, values, rates=None, second=None) -> None:
        if second is None:
            self.sub.set_inputs(self._in(values), self._in(rates))
        else:
            self.sub.set_inputs(self._in(values), self._in(rates), self._in(second))

    def do_step(self, t: float, H: float) -> StepReport:
        return self.sub.do_step(t, H)

    def get_outputs(self) -> dict[str, np.ndarray]:
        return {self.names.get(k, k): v for k, v in self.sub.get_outputs().items()}

    def save_state(self) -> np.ndarray:
        return self.sub.save_state()

    def restore_state(self, state: np.ndarray) -> None:
        self.sub.restore_state(state)

    def dynamic_slice(self) -> slice | None:
        return self.sub.dynamic_slice()

    def start_step(self, t: float, H: float) -> None:
        self.sub.start_step(t, H)

    def wait_step(self) -> StepReport:
        return self.sub.wait_step()

    def recording(self) -> Recording:
        return self.sub.recording()

    def record(self) -> dict[str, np.ndarray]:
        return self.sub.record()

    def snapshot(self) -> dict[str, np.ndarray]:
        return self.sub.snapshot()

    def terminate(self) -> None:
        self.sub.terminate()
