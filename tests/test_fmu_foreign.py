"""A foreign FMU: examples/vehicle_fmu.py (pythonfmu, no railcosim) built into an FMU runs as
the vehicle on railcosim's track (W/R split, T-X) and agrees with railcosim's own in-process
co-simulation of the same single wheel."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from helpers import case
from railcosim.io.results import open_result
from railcosim.runs import simulate
from railcosim.runs.sides import build_side

pytest.importorskip("fmpy")
builder = pytest.importorskip("pythonfmu.builder")

EXAMPLE = Path(__file__).parents[1] / "examples" / "vehicle_fmu.py"
SETS = ("solver.method='cosim'", "solver.dt=1e-5", "solver.t_end=0.004", "output.dt=1e-4",
        "output.snapshot_times=[0.002]", "cosim.split='wheel_rail'", "cosim.coupling='T-X'",
        "output.checkpoint_interval=0")
# Same model, same Newmark rule and micro-step, arithmetic in another order: 1.4e-10 measured
RTOL = 1e-8


def test_example_does_not_import_railcosim():
    lines = EXAMPLE.read_text().splitlines()
    assert not [ln for ln in lines if ln.startswith(("import", "from")) and "railcosim" in ln]


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    """The example built once (pythonfmu's ``newargs`` fails on a second build in a process)."""
    c = case(*SETS)
    z0 = float(build_side(c, "upper").start[0])  # the wheel's static position on this track
    return builder.FmuBuilder.build_FMU(EXAMPLE, dest=tmp_path_factory.mktemp("w") / "wheel.fmu",
                                        newargs={"z0": z0, "dt": c.solver.dt},
                                        canGetAndSetFMUstate=True, canSerializeFMUstate=True)


@pytest.mark.parametrize("scheme", ["jacobi", "gauss_seidel"])
def test_foreign_vehicle_fmu_on_railcosim_track(tmp_path, fmu, scheme):
    c = case(*SETS, f"cosim.scheme='{scheme}'")
    ref = simulate(c, tmp_path / "ref.nc")
    with_fmu = case(*SETS, f"cosim.scheme='{scheme}'", f"cosim.upper.fmu='{fmu}'",
                    "cosim.upper.fmu_map={F='contact.force', z='contact.a.x'}")
    out = simulate(with_fmu, tmp_path / "fmu.nc")
    with open_result(ref) as a, open_result(out) as b:
        assert b.attrs["status"] == "completed"
        for k in ("contact_force", "coupling_contact_a_x", "coupling_contact_force",
                  "sleeper_displacement", "rail_deflection"):
            want, got = a[k].values, b[k].values
            assert np.ptp(want) > 0
            err = np.max(np.abs(got - want)) / np.max(np.abs(want))
            assert err <= RTOL, f"{k}: {err:.3g}"
