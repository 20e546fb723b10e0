"""The subsystem interface every co-simulated part implements.

A subsystem is a black box for the master: it exchanges plain ``numpy`` float arrays, named in
:attr:`Subsystem.inputs` and :attr:`Subsystem.outputs`, and integrates itself over a macro step
``[t, t + H]`` with its inputs held (zero-order hold) or varied linearly (``rates``, for
extrapolation).  Nothing in this interface relies on shared Python objects, so a subsystem can
live in another process or on another machine behind the same calls (see ``railcosim.transport``).

Sign convention (the whole of railcosim): vertical displacements, velocities and forces are
positive **downward**; displacements are measured from the unloaded geometry.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np


@dataclass
class StepReport:
    """What a subsystem did over one macro step."""

    micro_steps: int = 0
    newton_iterations: int = 0
    rejected_steps: int = 0
    above_tolerance_steps: int = 0  # adaptive: accepted above the tolerance at the finest step


class SubsystemDiverged(RuntimeError):
    """Raised by a subsystem whose state became non-finite or absurd."""

    def __init__(self, subsystem: str, time: float, quantity: str, value: float | None = None):
        self.subsystem, self.time, self.quantity, self.value = subsystem, time, quantity, value
        what = quantity if value is None else f"{quantity} = {value:.4g}"
        super().__init__(f"subsystem '{subsystem}' diverged at t = {time:.7g} s: {what}")


class Subsystem(ABC):
    """Step-based subsystem (cf. FMI co-simulation, ``scipy.integrate.OdeSolver``).

    Attributes
    ----------
    name : str
        Name used in messages and result files.
    inputs, outputs : dict[str, int]
        Names of the coupling arrays and their lengths.
    feedthrough : tuple[str, ...]
        Outputs that depend on the current inputs (direct feed-through, e.g. the force an X
        side evaluates from the kinematics it receives); the master orders the exchange by it.
    """

    name: str
    inputs: dict[str, int]
    outputs: dict[str, int]
    feedthrough: tuple[str, ...] = ()

    @abstractmethod
    def initialize(self, t0: float, inputs: dict[str, np.ndarray]) -> None:
        """Set the state at ``t0`` (static equilibrium under the given inputs)."""

    def start_from(self, t0: float, inputs: dict[str, np.ndarray], x0: np.ndarray) -> None:
        """Start at rest from a given static displacement field ``x0`` (own DOF order).

        Used when a consistent static state of the whole system is known (for instance a
        subsystem receiving forces only, whose own static problem is singular).
        """
        raise NotImplementedError(f"{self.name}: no start from a given state")

    @abstractmethod
    def set_inputs(
        self, values: dict[str, np.ndarray], rates: dict[str, np.ndarray] | None = None
    ) -> None:
        """Inputs from the current time ``t`` on: ``u(t + s) = values + s * rates``."""

    @abstractmethod
    def do_step(self, t: float, H: float) -> StepReport:
        """Integrate from ``t`` to ``t + H`` (micro-steps of the subsystem's own choice)."""

    @abstractmethod
    def get_outputs(self) -> dict[str, np.ndarray]:
        """Outputs at the current time (copies)."""

    @abstractmethod
    def save_state(self) -> np.ndarray:
        """The full state as one float array (for iterations and restarts)."""

    @abstractmethod
    def restore_state(self, state: np.ndarray) -> None:
        """Return to a state obtained from :meth:`save_state`."""

    def probes(self) -> dict[str, np.ndarray]:
        """Extra quantities to record (not coupling variables); none by default."""
        return {}
