"""A railcosim subsystem as an FMI 3.0 co-simulation FMU (pythonfmu3, optional).

The slave of :mod:`.fmu_export` (same resources, variables, initialization and state handling)
on pythonfmu3's ``Fmi3Slave``: scalar ``Float64`` variables with the same structured names,
``ModelStructure/Output`` with the feed-through ``dependencies`` (value references),
``canGetAndSetFMUState`` and ``canSerializeFMUState``.
"""
from __future__ import annotations

from pythonfmu3 import Float64, Fmi3Causality, Fmi3Slave, Fmi3Variability
from pythonfmu3.enums import Fmi3Status
from pythonfmu3.fmi3slave import Fmi3StepResult

from .fmu_export import SideSlave


class SubsystemSlave3(SideSlave, Fmi3Slave):
    """FMI 3.0 co-simulation slave (pythonfmu3) of a railcosim subsystem."""

    _real, _causality, _variability = Float64, Fmi3Causality, Fmi3Variability

    def __init__(self, **kwargs):
        Fmi3Slave.__init__(self, **kwargs)
        self._setup()
        self._time = 0.0  # FMI 3.0: one independent variable, after the blocks
        self._time_ref = len(self.vars)
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous,
                                       getter=lambda: self._time), nested=False)

    def set_float64(self, vrs, values):
        self._set_values(vrs, values)

    def get_float64(self, vrs):
        if self._time_ref in vrs:
            return [self._time if vr == self._time_ref else self._get_values([vr])[0]
                    for vr in vrs]
        return self._get_values(vrs)

    def setup_experiment(self, start_time, *args, **kwargs):
        super().setup_experiment(start_time)
        self._time = float(start_time)

    def do_step(self, current_time, step_size):
        ok = self._step(current_time, step_size, Fmi3Status.error)
        self._time = float(current_time) + float(step_size) if ok else self._time
        return Fmi3StepResult(status=Fmi3Status.ok if ok else Fmi3Status.error)

    def to_xml(self, model_options=dict()):  # noqa: B006 - pythonfmu3's signature
        """pythonfmu3's description with the feed-through of each ``Output`` and
        ``InitialUnknown`` (value references of the inputs it depends on)."""
        root = super().to_xml(model_options)
        inputs = " ".join(str(vr) for vr, v in self.vars.items()
                          if v.causality == Fmi3Causality.input)
        for unknown in root.find("ModelStructure"):
            if unknown.tag in ("Output", "InitialUnknown"):
                var = self.vars[int(unknown.get("valueReference"))]
                unknown.set("dependencies", inputs if var.feedthrough else "")
        return root
