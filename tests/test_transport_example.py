"""The example server (examples/two_mass_server.py: pyzmq + msgpack, no railcosim) as the
vehicle side of a wheel/rail co-simulation with railcosim's track."""
from __future__ import annotations

import sys

import numpy as np
import pytest

from railcosim.io.case import load_case
from railcosim.io.results import open_result
from railcosim.runs import simulate
from transport_util import HERE, start, stop

CASE = "paper/wheel_rigid_cosim_WR_XT_GS"
SHORT = ["solver.t_end=2e-3", "output.snapshot_times=[]"]
EXAMPLE = str(HERE.parent / "examples" / "two_mass_server.py")


def _run(tmp_path, name, extra=()):
    out = tmp_path / f"{name}.nc"
    simulate(load_case(CASE, SHORT + list(extra)), out)
    with open_result(out) as ds:
        assert ds.attrs["status"] == "completed"
        return ds["contact_force"].values[:, 0], ds["sleeper_displacement"].values


@pytest.mark.parametrize("wheel, body", [(10000.0, 0.0), (2000.0, 8000.0)])
def test_example_vehicle_with_railcosim_track(tmp_path, wheel, body):
    address = f"ipc://{tmp_path}/vehicle"
    server, _ = start([sys.executable, EXAMPLE, address, "--wheel-mass", str(wheel),
                       "--body-mass", str(body)])
    try:
        f, sleepers = _run(tmp_path, "example", [f'cosim.upper.address="{address}"'])
        assert server.wait(10) == 0  # the master's terminate ends it
    finally:
        stop(server)
    weight = (wheel + body) * 9.81  # = the case's wheel weight: the track starts at rest
    assert abs(f[0] - weight) <= 1e-9 * weight
    f_ref, sleepers_ref = _run(tmp_path, "railcosim")
    if body == 0:  # the same single wheel, integrated by another program: same Newmark
        assert np.max(np.abs(f - f_ref)) <= 1e-6 * weight
        assert np.max(np.abs(sleepers - sleepers_ref)) <= 1e-6 * np.max(np.abs(sleepers_ref))
    else:  # a sprung body: another vehicle; the wheel/rail force differs but stays bounded
        assert 1e-4 * weight < np.max(np.abs(f - f_ref)) < 0.2 * weight


def test_example_declares_and_records_through_the_interface(tmp_path):
    from railcosim.runs.connect import side_fields
    from railcosim.transport.client import RemoteSubsystem
    address = f"ipc://{tmp_path}/vehicle"
    server, _ = start([sys.executable, EXAMPLE, address])
    try:
        r = RemoteSubsystem(address, "upper", side_fields(load_case(CASE, SHORT), "upper"))
        rec = r.recording()
        assert [v.name for v in rec.series] == ["contact_force", "contact_compression",
                                                "wheel_displacement", "vehicle_displacement"]
        r.initialize(0.0, {"contact.b.x": np.zeros(1)})
        values = r.record()
        assert values["contact_force"][0] == pytest.approx(1e4 * 9.81, rel=1e-12)
        assert values["vehicle_displacement"].shape == (2,)  # shapes checked against the coords
        r.terminate()
        assert server.wait(10) == 0
    finally:
        stop(server)
