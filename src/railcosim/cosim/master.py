"""The co-simulation master: Jacobi and Gauss–Seidel schemes over macro steps (paper §3, Fig. 5).

Two subsystems exchange coupling variables, connected by name (an output of one is the
input of the same name of the other), every macro step ``H``; each integrates over
``[t, t + H]`` with its inputs held (zero-order hold; no iteration, no extrapolation — the
paper's schemes).

* **Jacobi**: both subsystems step from the values at ``t`` — every ``start_step`` is issued
  before the first ``wait_step``, so subsystems in separate processes step concurrently — then
  exchange.
* **Gauss–Seidel**: the first subsystem steps with the values at ``t``; the second with the
  first's outputs at ``t + H``.

Direct feed-through (X–T): the X side's force output depends on the kinematics it receives.
``feedthrough="held"`` evaluates it with the kinematics held over the last macro step (outputs
are all read before any input is set); ``"exchange"`` first passes the partner's kinematics at
the exchange time, then evaluates the force.  The two coincide for Gauss–Seidel and for X–X.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import CoSimulationDiverged, SubsystemDiverged
from .subsystem import StepReport, Subsystem

SCHEMES = ("jacobi", "gauss_seidel")
FEEDTHROUGH = ("held", "exchange")


@dataclass
class MacroReport:
    t: float
    reports: list[StepReport] = field(default_factory=list)


class Master:
    """Drive ``subsystems`` (two, connected by input/output names) with a scheme.

    Parameters
    ----------
    subsystems : [first, second]
        For Gauss–Seidel the order of integration.
    scheme : "jacobi" | "gauss_seidel"
    feedthrough : "held" | "exchange"
    config : str
        Description used in divergence messages (scheme, split, type, H).
    """

    def __init__(self, subsystems: list[Subsystem], scheme: str = "jacobi",
                 feedthrough: str = "exchange", config: str = ""):
        if scheme not in SCHEMES:
            raise ValueError(f"scheme: unknown {scheme!r}; one of {SCHEMES}")
        if feedthrough not in FEEDTHROUGH:
            raise ValueError(f"feedthrough: unknown {feedthrough!r}; one of {FEEDTHROUGH}")
        if len(subsystems) != 2:
            raise ValueError("the master couples exactly two subsystems")
        self.subs = subsystems
        self.scheme, self.feedthrough, self.config = scheme, feedthrough, config
        for i, sub in enumerate(subsystems):
            other = subsystems[1 - i]
            missing = set(sub.inputs) - set(other.outputs)
            if missing:
                raise ValueError(f"{sub.name}: inputs {sorted(missing)} are no output of {other.name}")
        self.t = 0.0

    # -- helpers -----------------------------------------------------------------------------
    def _pass(self, src: int, t: float) -> None:
        """Hand the outputs of ``src`` at time ``t`` to the other subsystem (checked finite)."""
        out = self.subs[src].get_outputs()
        for k, v in out.items():
            if not math.isfinite(v.sum()):
                raise CoSimulationDiverged(
                    SubsystemDiverged(self.subs[src].name, t, f"coupling variable {k}"), self.config)
        dst = self.subs[1 - src]
        self._inputs[1 - src].update({k: v for k, v in out.items() if k in dst.inputs})

    # -- public ------------------------------------------------------------------------------
    def initialize(self, t0: float, guess: list[dict[str, np.ndarray]] | None = None,
                   states: list[np.ndarray] | None = None, tol: float = 1e-11,
                   maxit: int = 500) -> int:
        """Consistent static start.

        With ``states`` (static displacement fields of both subsystems, e.g. from the
        monolithic static solution) and matching ``guess`` inputs, the subsystems start from
        them.  Otherwise each subsystem's static equilibrium is solved under the other's
        outputs until the coupling variables agree (fixed point, Aitken-accelerated), starting
        from ``guess``.  Returns the number of fixed-point iterations (0 with ``states``).
        """
        self.t = float(t0)
        inputs = [dict(g) for g in guess] if guess else [
            {k: np.zeros(n) for k, n in s.inputs.items()} for s in self.subs]
        self._inputs = inputs
        if states is not None:
            for sub, inp, x0 in zip(self.subs, inputs, states):
                sub.start_from(t0, inp, x0)
            return 0
        names0 = sorted(self.subs[0].inputs)
        prev_r, omega = None, 1.0
        for it in range(1, maxit + 1):
            self.subs[0].initialize(t0, inputs[0])
            self._pass(0, t0)
            self.subs[1].initialize(t0, inputs[1])
            y = self.subs[1].get_outputs()
            new = np.concatenate([y[k] for k in names0])
            old = np.concatenate([inputs[0][k] for k in names0])
            r = new - old
            if np.max(np.abs(r)) <= tol * max(np.max(np.abs(new)), 1e-300):
                inputs[0].update({k: y[k] for k in names0})
                break
            if prev_r is not None:
                dr = r - prev_r
                omega = -omega * float(prev_r @ dr) / float(dr @ dr) if dr @ dr > 0 else omega
            prev_r = r
            relaxed = old + omega * r
            pos = 0
            for k in names0:
                n = self.subs[0].inputs[k]
                inputs[0][k] = relaxed[pos:pos + n]
                pos += n
        else:
            raise RuntimeError(f"co-simulation static start did not converge in {maxit} iterations")
        self.subs[0].initialize(t0, inputs[0])
        self._pass(0, t0)
        self.subs[1].initialize(t0, inputs[1])
        self._pass(1, t0)
        for i, s in enumerate(self.subs):
            s.set_inputs(inputs[i])
        return it

    def step(self, H: float) -> MacroReport:
        """One macro step ``t -> t + H``."""
        t, subs = self.t, self.subs
        rep = MacroReport(t + H)
        try:
            if self.scheme == "gauss_seidel":
                rep.reports.append(subs[0].do_step(t, H))
                self._pass(0, t + H)
                subs[1].set_inputs(self._inputs[1])
                rep.reports.append(subs[1].do_step(t, H))
                self._pass(1, t + H)
                subs[0].set_inputs(self._inputs[0])
            else:
                for s in subs:  # all steps under way (concurrent when remote) before any wait
                    s.start_step(t, H)
                rep.reports = [s.wait_step() for s in subs]
                if self.feedthrough == "held":
                    for i in (0, 1):
                        self._pass(i, t + H)
                    for i in (0, 1):
                        subs[i].set_inputs(self._inputs[i])
                else:  # kinematics first, then the forces that depend on them
                    for i in sorted((0, 1), key=lambda i: bool(subs[i].feedthrough)):
                        self._pass(i, t + H)
                        subs[1 - i].set_inputs(self._inputs[1 - i])
        except CoSimulationDiverged:
            raise
        except SubsystemDiverged as exc:
            raise CoSimulationDiverged(exc, self.config) from exc
        self.t = t + H
        return rep

    def save_state(self) -> dict[str, np.ndarray]:
        """The master's own state (time, the inputs each subsystem holds) and every subsystem's
        :meth:`~railcosim.cosim.subsystem.Subsystem.save_state`, as named float arrays."""
        out = {"t": np.array([self.t])}
        for i, (sub, inputs) in enumerate(zip(self.subs, self._inputs)):
            out[f"state/{i}"] = np.asarray(sub.save_state(), float).copy()
            out.update({f"inputs/{i}/{k}": np.array(v, float) for k, v in inputs.items()})
        return out

    def restore_state(self, state: dict[str, np.ndarray]) -> None:
        """Return the master and its subsystems to a :meth:`save_state` (e.g. a checkpoint)."""
        for i, sub in enumerate(self.subs):
            sub.restore_state(np.asarray(state[f"state/{i}"], float))
            for k in self._inputs[i]:
                self._inputs[i][k] = np.array(state[f"inputs/{i}/{k}"], float)
        self.t = float(state["t"][0])

    def coupling_values(self) -> dict[str, np.ndarray]:
        """The inputs each subsystem holds for the next macro step (``name -> array``)."""
        return {k: v.copy() for inp in self._inputs for k, v in inp.items()}


class OneWay(Master):
    """One-way coupling, the *two-step model*: the first subsystem never hears back.

    Each macro step the first subsystem steps with its inputs at their initial values (for the
    vehicle/track: footings held at rest, i.e. the rigid foundation), then the second steps with
    the first's outputs interpolated linearly between ``t`` and ``t + H``.
    """

    def __init__(self, subsystems: list[Subsystem], config: str = ""):
        super().__init__(subsystems, "gauss_seidel", "held", config)

    def step(self, H: float) -> MacroReport:
        t, (first, second) = self.t, self.subs
        rep = MacroReport(t + H)
        old = {k: v.copy() for k, v in self._inputs[1].items()}
        try:
            rep.reports.append(first.do_step(t, H))
            self._pass(0, t + H)
            new = self._inputs[1]
            second.set_inputs(old, {k: (new[k] - old[k]) / H for k in new})
            rep.reports.append(second.do_step(t, H))
        except SubsystemDiverged as exc:
            raise CoSimulationDiverged(exc, self.config) from exc
        self.t = t + H
        return rep

    def initialize(self, t0: float, guess: list[dict[str, np.ndarray]], states=None,
                   tol: float = 1e-11, maxit: int = 500) -> int:
        """Statics in sequence: the first under its initial inputs (``guess[0]``), the second
        under its outputs."""
        self.t = float(t0)
        self._inputs = [dict(g) for g in guess]
        self.subs[0].initialize(t0, self._inputs[0])
        self._pass(0, t0)
        self.subs[1].initialize(t0, self._inputs[1])
        return 1
