"""Same answers in-process, against a server (`railcosim serve`) and in worker processes
(`cosim.processes`): every recorded value bitwise equal (the arithmetic is the same)."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from railcosim.io.case import load_case
from railcosim.io.results import open_result
from railcosim.runs import simulate
from transport_util import HERE, SRC, start, stop

pytestmark = pytest.mark.slow  # real processes and runs: about 70 s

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


SOIL = ["track.n_sleepers=21", "foundation.radius=8", "foundation.target_frequency=10",
        "motion.reference_time=0.002", "solver.t_end=0.005", "output.snapshot_times=[]"]


def _soil_steps(extra: list[str], n: int = 4) -> list[dict]:
    """Coupling values and both sides' full states over ``n`` macro steps of the sleeper/soil
    split (at the master's level: the soil run driver still reads the soil's size from the
    soil object)."""
    from railcosim.cosim.master import Master
    from railcosim.runs.connect import connect_sides
    from railcosim.runs.sides import start_guess
    case = load_case("paper/wheel_medium_J", SOIL + extra)
    upper, lower = connect_sides(case)
    try:
        m = Master([upper, lower], case.cosim.scheme, case.cosim.feedthrough)
        m.initialize(0.0, start_guess(case))
        rows = []
        for _ in range(n):
            m.step(case.cosim.macro_step)
            rows.append({**m.coupling_values(), "upper": upper.save_state(),
                         "lower": lower.save_state()})
        return rows
    finally:
        upper.terminate()
        lower.terminate()


def check_soil(scheme: str) -> None:
    extra = [f'cosim.scheme="{scheme}"']
    local, procs = _soil_steps(extra), _soil_steps(extra + ["cosim.processes=true"])
    for a, b in zip(local, procs, strict=True):
        assert a.keys() == b.keys() and "ballast.force" in a
        for k in a:
            assert np.array_equal(a[k], b[k]), k
    assert np.max(np.abs(local[-1]["ballast.b.x"])) > 0  # the soil moved


@pytest.mark.parametrize("scheme", ["jacobi"])  # Gauss-Seidel passes too (24 s more)
def test_soil_split_in_worker_processes_equals_in_process(scheme):
    """Bitwise with MKL on one thread in its reproducible mode: multithreaded PARDISO solves
    differ from run to run by about 1e-10 relative, in-process as well."""
    env = {**os.environ, "MKL_NUM_THREADS": "1", "MKL_CBWR": "COMPATIBLE",
           "PYTHONPATH": os.pathsep.join([SRC, os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-c", "import test_transport_runs as t; "
                        f"t.check_soil({scheme!r})"], cwd=HERE, env=env, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
