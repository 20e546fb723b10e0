"""An independent master: FMPy's container FMU couples the two exported FMUs of a split and
reproduces railcosim's own Jacobi run with the same H (issue 12, requirement 3)."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from helpers import case
from railcosim.io.results import open_result
from railcosim.runs import simulate
from railcosim.runs.sides import build_side, static_inputs
from railcosim.transport.fmu_export import export_fmu

pytest.importorskip("fmpy.container_fmu")
pytest.importorskip("pythonfmu")

EXAMPLE = Path(__file__).parents[1] / "examples" / "fmu_container.py"
SHORT = ("solver.method='cosim'", "solver.dt=1e-5", "solver.t_end=0.002", "output.dt=1e-4",
         "output.snapshot_times=[0.001]", "cosim.macro_step=1e-4", "cosim.scheme='jacobi'",
         "cosim.feedthrough='exchange'", "output.checkpoint_interval=0")
RTOL = 1e-9  # issue 12, requirement 3


def example():
    spec = importlib.util.spec_from_file_location("fmu_container", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("split,coupling,probe", [
    ("wheel_rail", "X-T", ("upper", "record.wheel_displacement[1]", "wheel_displacement", 0)),
    ("rail_sleeper", "X-X", ("lower", "record.sleeper_displacement[3]",  # sleeper 40, the 3rd
                             "sleeper_displacement", 2)),  # recorded (output.sleepers 'every 20')
])
def test_fmpy_container_reproduces_railcosim_jacobi(tmp_path, split, coupling, probe):
    from fmpy import simulate_fmu
    from fmpy.validation import validate_fmu

    c = case(*SHORT, f"cosim.split='{split}'", f"cosim.coupling='{coupling}'")
    start = static_inputs(c)
    fmus = {side: export_fmu(c.model_dump(mode="json"), side, build_side(c, side),
                             tmp_path / f"{side}.fmu", start=start) for side in ("upper", "lower")}
    H = c.cosim.macro_step
    side, fmu_name, series, index = probe
    cont = example().container(fmus, tmp_path / "container.fmu", H, ((side, fmu_name),))
    assert validate_fmu(str(cont)) == []
    r = simulate_fmu(str(cont), stop_time=c.solver.t_end, step_size=H, output_interval=H)
    ref = simulate(c, tmp_path / "ref.nc")
    with open_result(ref) as ds:
        np.testing.assert_allclose(r["time"], ds["time"].values, rtol=0, atol=1e-12)
        pairs = [(ds[series].values[:, [index]], r[f"{side}.{fmu_name}"][:, None])]
        for k in ds.data_vars:
            if k.startswith("coupling_"):  # every coupling variable, every entry
                name = k.removeprefix("coupling_")
                cols = [[n for n in r.dtype.names if n.endswith(f".{name}[{i + 1}]")]
                        for i in range(ds[k].shape[1])]
                assert all(len(col) == 1 for col in cols), (k, cols)
                pairs.append((ds[k].values, np.stack([r[col[0]] for col in cols], axis=1)))
    assert len(pairs) >= 3
    for want, got in pairs:
        assert np.ptp(want) > 0  # the runs move
        assert np.max(np.abs(got - want)) <= RTOL * np.max(np.abs(want))
