"""The variables every run writes (monolithic, co-simulated, two-step), in one place.

Series (``time``): ``contact_force`` (N, compression positive), ``contact_compression`` (m),
``wheel_displacement`` (m), ``vehicle_displacement`` (m or rad), ``sleeper_displacement`` (m).
With a soil: ``soil_displacement(time, probe)`` (m, down).
Snapshots (``snapshot_time``): ``rail_deflection(x)`` at the rail nodes and
``sleeper_deflection(sleeper)``.  Displacements are positive downward from the unloaded geometry.
"""
from __future__ import annotations

import numpy as np

from ..model.system import System
from ..io.results import ResultWriter


class SystemRecorder:
    """Declares the standard variables of ``system`` in ``writer`` and writes them."""

    def __init__(self, writer: ResultWriter, system: System, extra: dict | None = None,
                 soil_probes: list[str] | None = None):
        self.w = writer
        veh = system.parts["vehicle"]
        self.wheel_dofs = np.array([c.wheel.dofs[0] for c in system.contacts])
        rail = system.rails["rail"]
        sleepers = system.parts["sleepers"]
        writer.add_coordinate("contact", np.arange(len(system.contacts)), "1", "wheel/contact index")
        writer.add_coordinate("vehicle_dof", np.array(veh.labels), "1", "vehicle degree of freedom")
        writer.add_coordinate("sleeper", np.arange(sleepers.n), "1", "sleeper index")
        writer.add_coordinate("x", rail.x_nodes, "m", "position of the rail nodes along the track")
        writer.add_series("contact_force", ("contact",), "N", "wheel/rail contact force",
                          positive="compression")
        writer.add_series("contact_compression", ("contact",), "m", "Hertz compression")
        writer.add_series("wheel_displacement", ("contact",), "m", "wheel vertical displacement",
                          positive="down")
        writer.add_series("vehicle_displacement", ("vehicle_dof",), "m (rad for pitch)",
                          "vehicle DOFs", positive="down (pitch: nose down)")
        writer.add_series("sleeper_displacement", ("sleeper",), "m", "sleeper displacement",
                          positive="down")
        if soil_probes:
            writer.add_coordinate("probe", np.array(soil_probes), "1", "soil surface point")
            writer.add_series("soil_displacement", ("probe",), "m",
                              "vertical soil displacement at the probe points", positive="down")
        for name, (dims, units, long_name) in (extra or {}).items():
            writer.add_series(name, dims, units, long_name)
        writer.add_snapshot("rail_deflection", ("x",), "m", "rail deflection along the track")
        writer.add_snapshot("sleeper_deflection", ("sleeper",), "m", "sleeper deflections")

    def rows(self, t, contact_force, contact_compression, vehicle, sleepers, **extra) -> None:
        """Many time rows at once (arrays with a leading time axis)."""
        self.w.append_block(t, {
            "contact_force": contact_force, "contact_compression": contact_compression,
            "wheel_displacement": vehicle[:, self.wheel_dofs], "vehicle_displacement": vehicle,
            "sleeper_displacement": sleepers, **extra})

    def snapshot(self, t: float, rail_w: np.ndarray, sleepers: np.ndarray) -> None:
        self.w.write_snapshot(t, {"rail_deflection": rail_w, "sleeper_deflection": sleepers})
