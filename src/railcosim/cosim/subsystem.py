"""The subsystem contract every co-simulated part implements, in-process or behind a transport.

A subsystem is a black box for the master: it exchanges plain ``numpy`` float64 arrays, named in
:attr:`Subsystem.inputs` and :attr:`Subsystem.outputs`, and integrates itself over a macro step
``[t, t + H]`` with its inputs held (zero-order hold), varied linearly (``rates``, for
extrapolation) or, where :attr:`Subsystem.input_order` is 2, quadratically (``second``).
Nothing in this contract relies on shared Python objects, so a subsystem can live in another
process or on another machine behind the same calls (``railcosim.transport``).

States and call order (cf. FMI 2.0 co-simulation, libcosim's ``slave.hpp``)::

    constructed --initialize | start_from--> ready
    ready: set_inputs, get_outputs, record, snapshot, save_state, restore_state (any order);
           do_step(t, H)  (== start_step(t, H); wait_step())
    any state --terminate--> terminated   (no call after it; calling it twice is harmless)

* ``do_step(t, H)`` requires ``t`` to be the subsystem's current time; afterwards the time is
  ``t + H``.  Between ``start_step`` and ``wait_step`` no other call is allowed (a remote
  subsystem is busy stepping): the master uses the pair to step several subsystems concurrently.
* ``restore_state`` returns to a state obtained from ``save_state`` of the same subsystem,
  time and held inputs included; the saved array is independent of the live state (a copy).
* :meth:`recording` declares, once, what the subsystem records (coordinates, time series,
  snapshots); :meth:`record` and :meth:`snapshot` return those values at the current time.
  The run's one recorder writes them: nothing reaches into a concrete subsystem.

Errors: :class:`~railcosim.errors.SubsystemDiverged` when the state became non-finite or absurd
(the state is then undefined: restore a saved one or terminate); ``ValueError`` for inputs or
states of the wrong name or shape (the state is unchanged); any other exception leaves only
:meth:`terminate` allowed.

Sign convention (the whole of railcosim): vertical displacements, velocities and forces are
positive **downward**; displacements are measured from the unloaded geometry.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np


@dataclass(slots=True)
class StepReport:
    """What a subsystem did over one macro step."""

    micro_steps: int = 0
    newton_iterations: int = 0
    rejected_steps: int = 0
    above_tolerance_steps: int = 0  # adaptive: accepted above the tolerance at the finest step


@dataclass(frozen=True)
class Coordinate:
    """A fixed dimension of the result file and its coordinate values (numbers or labels); with
    ``dim``, an auxiliary coordinate along that (declared) dimension instead."""

    name: str
    values: np.ndarray
    units: str
    long_name: str
    dim: str | None = None


@dataclass(frozen=True)
class Variable:
    """A recorded variable over ``time`` (series) or ``snapshot_time`` (snapshot) and ``dims``;
    ``dtype`` ``"f8"`` or an integer type (``"i4"`` for counters, series only)."""

    name: str
    dims: tuple[str, ...]
    units: str
    long_name: str
    attrs: dict = field(default_factory=dict)
    dtype: str = "f8"


@dataclass(frozen=True)
class Recording:
    """What a subsystem records: coordinates, series (every output row), snapshots, and global
    attributes of the result file (numbers or strings, e.g. the soil's DOF count)."""

    coordinates: tuple[Coordinate, ...] = ()
    series: tuple[Variable, ...] = ()
    snapshots: tuple[Variable, ...] = ()
    attrs: dict = field(default_factory=dict)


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
    input_order : int
        Highest time derivative of the inputs :meth:`set_inputs` honours: 1 (``rates``) or 2
        (``second`` too; cf. FMI's input derivatives).
    """

    name: str
    inputs: dict[str, int]
    outputs: dict[str, int]
    feedthrough: tuple[str, ...] = ()
    input_order: int = 1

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
        self, values: dict[str, np.ndarray], rates: dict[str, np.ndarray] | None = None,
        second: dict[str, np.ndarray] | None = None,
    ) -> None:
        """Inputs from the current time ``t`` on: ``u(t + s) = values + s * rates
        + s^2 / 2 * second`` (``second``, the second derivatives, only where
        :attr:`input_order` is 2)."""

    @abstractmethod
    def do_step(self, t: float, H: float) -> StepReport:
        """Integrate from ``t`` to ``t + H`` (micro-steps of the subsystem's own choice)."""

    @abstractmethod
    def get_outputs(self) -> dict[str, np.ndarray]:
        """Outputs at the current time (copies)."""

    def set_inputs_flat(self, values: np.ndarray, rates: np.ndarray | None = None,
                        second: np.ndarray | None = None) -> None:
        """:meth:`set_inputs` with each argument one flat array, the inputs concatenated in
        the order of :attr:`inputs` (how the master holds them; read before the call
        returns).  By default split by name and passed to :meth:`set_inputs`."""
        where = getattr(self, "_input_spans", None)
        if where is None:
            where = self._input_spans = spans(self.inputs)

        def split(flat):
            return None if flat is None else {k: flat[sl] for k, sl in where.items()}
        if second is None:
            self.set_inputs(split(values), split(rates))
        else:
            self.set_inputs(split(values), split(rates), split(second))

    def get_outputs_flat(self) -> np.ndarray:
        """:meth:`get_outputs` concatenated in the order of :attr:`outputs` (the subsystem may
        return its own buffer, valid until its next call).  By default from
        :meth:`get_outputs`."""
        out = self.get_outputs()
        sizes = {k: int(np.size(out[k])) for k in self.outputs}
        if sizes != self.outputs:
            raise ValueError(f"{self.name}: outputs of sizes {sizes}, declared {self.outputs}")
        return np.concatenate([np.ravel(out[k]) for k in self.outputs] or [np.zeros(0)]
                              ).astype(float, copy=False)

    @abstractmethod
    def save_state(self) -> np.ndarray:
        """The full state as one float array (for iterations and restarts)."""

    @abstractmethod
    def restore_state(self, state: np.ndarray) -> None:
        """Return to a state obtained from :meth:`save_state`."""

    def dynamic_slice(self) -> slice | None:
        """The entries of :meth:`save_state` holding the displacements, velocities and
        accelerations (three equal blocks, in this order), for the linearised one-macro-step
        map (:mod:`railcosim.cosim.stability`); None: not available."""
        return None

    def start_step(self, t: float, H: float) -> None:
        """Begin :meth:`do_step` (a remote subsystem returns at once); finish with
        :meth:`wait_step`."""
        self._pending = (t, H)

    def wait_step(self) -> StepReport:
        """Finish the step begun by :meth:`start_step` and return its report."""
        t, H = self._pending
        del self._pending
        return self.do_step(t, H)

    def recording(self) -> Recording:
        """What this subsystem records (declared once; nothing by default)."""
        return Recording()

    def record(self) -> dict[str, np.ndarray]:
        """Values of the declared series at the current time (copies)."""
        return {}

    def snapshot(self) -> dict[str, np.ndarray]:
        """Values of the declared snapshots at the current time (copies)."""
        return {}

    def terminate(self) -> None:  # noqa: B027 (an optional hook: nothing to release by default)
        """Release resources (processes, files, factorisations); nothing by default."""


def spans(sizes: dict[str, int]) -> dict[str, slice]:
    """``name -> slice`` of arrays of ``sizes`` concatenated in their order (the flat inputs
    and outputs of :meth:`Subsystem.set_inputs_flat`, :meth:`Subsystem.get_outputs_flat`)."""
    pos = np.cumsum([0, *sizes.values()]).tolist()
    return {k: slice(a, b) for k, a, b in zip(sizes, pos, pos[1:], strict=False)}
