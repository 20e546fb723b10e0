"""railcosim's errors: a case that cannot be run, and a simulation that diverged.

Both are ordinary exceptions with the facts a user needs in their attributes; the command line
prints them as one line each (exit code 2 for :class:`CaseError`, 3 for a divergence).
"""
from __future__ import annotations


class CaseError(ValueError):
    """A case file that cannot be run; ``errors`` lists ``field: message`` lines."""

    def __init__(self, errors: list[str]):
        self.errors = errors
        super().__init__("\n".join(errors))


class SubsystemDiverged(RuntimeError):
    """Raised by a subsystem whose state became non-finite or absurd."""

    def __init__(self, subsystem: str, time: float, quantity: str, value: float | None = None):
        self.subsystem, self.time, self.quantity, self.value = subsystem, time, quantity, value
        what = quantity if value is None else f"{quantity} = {value:.4g}"
        super().__init__(f"subsystem '{subsystem}' diverged at t = {time:.7g} s: {what}")


class CoSimulationDiverged(SubsystemDiverged):
    """A divergence with the co-simulation configuration in its message."""

    def __init__(self, cause: SubsystemDiverged, config: str):
        self.cause, self.config = cause, config
        RuntimeError.__init__(self, f"{cause} [{config}]")
        self.subsystem, self.time, self.quantity, self.value = (
            cause.subsystem, cause.time, cause.quantity, cause.value)
