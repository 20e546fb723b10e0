"""Same answers in-process, against a server (`railcosim serve`) and in worker processes
(`cosim.processes`): every recorded value bitwise equal (the arithmetic is the same)."""
from __future__ import annotations

import sys

import numpy as np
import pytest
from transport_util import start, stop

from railcosim.io.case import load_case
from railcosim.io.results import open_result
from railcosim.runs import simulate

pytestmark = pytest.mark.slow  # real processes and runs: about 50 s

SHORT = ["solver.t_end=2e-3", "output.snapshot_times=[1e-3]"]


def _run(name: str, out, extra=()):
    simulate(load_case(f"paper/{name}", SHORT + list(extra)), out)
    with open_result(out) as ds:
        assert ds.attrs["status"] == "completed"
        return {k: ds[k].values for k in ds.data_vars if ds[k].dtype.kind == "f"}


def _same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), k
    assert a["contact_force"].size > 10 and np.all(a["contact_force"] > 0)


@pytest.mark.parametrize("name, side", [("wheel_rigid_cosim_WR_XT_GS", "lower"),
                                        ("wheel_rigid_cosim_RS_XX_J", "upper")])
def test_remote_side_equals_in_process(tmp_path, name, side):
    address = f"ipc://{tmp_path}/{side}"
    server, _ = start([sys.executable, "-m", "railcosim.cli", "serve", f"paper/{name}",
                       "--side", side, "--bind", address, *sum((["--set", s] for s in SHORT), [])])
    try:
        remote = _run(name, tmp_path / "remote.nc", [f'cosim.{side}.address="{address}"'])
        assert server.wait(20) == 0  # the master terminated it
    finally:
        stop(server)
    _same(_run(name, tmp_path / "local.nc"), remote)


@pytest.mark.parametrize("name, extra", [
    ("wheel_rigid_cosim_WR_XT_J", ["cosim.feedthrough='exchange'"]),
    ("wheel_rigid_cosim_RS_XT_GS", ["cosim.first='lower'"]),
])
def test_worker_processes_equal_in_process(tmp_path, name, extra):
    extra = [e.replace("'", '"') for e in extra]
    _same(_run(name, tmp_path / "local.nc", extra),
          _run(name, tmp_path / "procs.nc", extra + ["cosim.processes=true"]))
