"""Vehicle/track/soil: co-simulation (sleeper/soil split) approaches the monolithic solution.

A short track (21 sleepers) on a small soil mesh (radius 12 m, ~12k DOFs); the monolithic
vehicle/track/soil reference uses Newmark on the whole sparse system, the co-simulation the
banded Newmark for the track and HHT with alpha = 0 (= Newmark) for the soil, all at
dt = 0.2 ms, so that the difference comes from the coupling alone; over T = 0.02 s (100 steps).
Measured errors at H = dt, 2 dt, 4 dt: Gauss-Seidel 0.05 %, 0.7 %, 2.0 %, Jacobi 1.2 %, 1.7 %,
2.9 %, two-step 2.3 % (over 0.04 s: 0.06 %, 0.6 %, 1.8 %; 1.1 %, 1.7 %, 2.7 %).
"""
import numpy as np
import pytest

from helpers import case, shared_soil
from railcosim.cosim.master import Master, OneWay
from railcosim.cosim.rename import Renamed
from railcosim.cosim.soil import SoilSubsystem
from railcosim.model.build import build_system
from railcosim.reference.monolithic_soil import run_track_soil
from railcosim.runs.sides import SOIL_NAMES, track_subsystem
from railcosim.runs.sides import start_guess as _start

pytestmark = pytest.mark.usefixtures("mkl_one_thread")  # conftest.py

DT, T = 2e-4, 0.02
BASE = ("track.n_sleepers=21", "motion.reference_time=0", "motion.reference_position=4.0",
        f"solver.t_end={T}", "output.snapshot_times=[]", "output.dt=1e-3",
        "foundation.type='soil'", "foundation.radius=12", "foundation.target_frequency=15",
        "foundation.hht_alpha=0", f"solver.dt={DT}", f"foundation.dt={DT}",
        "solver.method='cosim'", "cosim.split='sleeper_soil'", "cosim.coupling='X-T'")


@pytest.fixture(scope="module")
def setup():
    c = case(*BASE)
    x = c.track.centred_sleeper_x
    model = shared_soil(c)
    probes = [("under", float(x[10]), 0.0)]
    return c, x, model, probes, run_track_soil(c, model, probes, DT, T)


@pytest.fixture(scope="module")
def runs(setup):
    """``runs(H, scheme, one_way=False)``: :func:`cosim` over T, each run once for the tests
    that share it (the Gauss-Seidel run at H = dt: three of them)."""
    done = {}

    def get(H, scheme, one_way=False):
        if (H, scheme, one_way) not in done:
            done[H, scheme, one_way] = cosim(setup, H, scheme, one_way)
        return done[H, scheme, one_way]
    return get


def cosim(setup, H, scheme, one_way=False, t_end=T):
    """Soil displacement at the first probe every H until ``t_end``."""
    c0, x, model, probes, _ = setup
    c = case(*BASE, f"cosim.macro_step={H}", f"cosim.scheme='{scheme}'")
    up = track_subsystem(c, build_system(c, foundation="soil"))
    soil = Renamed(SoilSubsystem(c.foundation.soil_params(), x, probes, dt=DT, model=model,
                                 alpha=0.0), SOIL_NAMES)
    master = OneWay([up, soil]) if one_way else Master([up, soil], scheme, "exchange")
    master.initialize(0.0, _start(c))
    w = [soil.record()["soil_displacement"][0]]
    for _ in range(int(round(t_end / H))):
        master.step(H)
        w.append(soil.record()["soil_displacement"][0])
    return np.array(w)


def soil_error(setup, w, H):
    ref = setup[4]["soil_displacement"][:: int(round(H / DT)), 0]
    return np.max(np.abs(w - ref)) / np.max(np.abs(ref))


def test_static_start_matches_monolithic(setup, runs):
    w = runs(DT, "gauss_seidel")
    ref = setup[4]["soil_displacement"][0, 0]
    assert w[0] == pytest.approx(ref, rel=1e-6)


@pytest.mark.parametrize("scheme", ["gauss_seidel", "jacobi"])
def test_cosim_converges_to_monolithic_track_soil(setup, runs, scheme):
    errs = [soil_error(setup, runs(H, scheme), H) for H in (DT, 2 * DT, 4 * DT)]
    assert errs[0] < errs[1] < errs[2], errs
    assert errs[0] < 0.02


def test_two_step_differs_from_coupled_solution(setup, runs):
    """The two-step model neglects the soil's feedback: on this soft-ish medium soil its error is
    larger than the Gauss–Seidel co-simulation's at the same H."""
    e_ts = soil_error(setup, runs(DT, "gauss_seidel", one_way=True), DT)
    e_gs = soil_error(setup, runs(DT, "gauss_seidel"), DT)
    assert e_ts > 2 * e_gs


@pytest.mark.parametrize("method", ["two_step", "cosim"])
def test_run_soil_case_writes_probes_and_paraview_snapshots(tmp_path, method):
    import meshio
    from typer.testing import CliRunner

    from railcosim.cli import app
    from railcosim.io.results import open_result

    out = tmp_path / "soil.nc"
    sets = [s for s in BASE if not s.startswith(("solver.method", "foundation.hht_alpha",
                                                 "foundation.dt", "solver.dt"))]
    sets += [f"solver.method='{method}'", "solver.dt=1e-5", "cosim.macro_step=1e-3",
             "foundation.target_frequency=8", "foundation.snapshot_times=[0.01, 0.02]",
             "solver.t_end=0.02"]
    args = ["run", "paper/wheel_medium_GS.toml", "-o", str(out), "--no-plot"]
    for s in sets:
        args += ["--set", s]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    with open_result(out) as ds:
        assert ds.attrs["status"] == "completed"
        w = ds["soil_displacement"].values
        assert w.shape == (21, 3) and np.all(np.isfinite(w)) and w[:, 0].max() > 0  # 20 m > R
    pvd = tmp_path / "soil_soil" / "surface.pvd"
    assert pvd.exists() and pvd.read_text().count("<DataSet") == 2
    mesh = meshio.read(tmp_path / "soil_soil" / "surface_0001.vtu")
    assert mesh.point_data["displacement"].shape[1] == 3


def test_case_file_probes(tmp_path):
    """Probes named in the case (x along the rail): the one at sleeper 10's position records
    the footing's displacement that the soil returns to the track."""
    from railcosim.io.results import open_result
    from railcosim.runs.soil import run_soil_cosim

    spacing = case(*BASE).track.sleeper_spacing
    c = case(*BASE, "cosim.scheme='gauss_seidel'", "cosim.macro_step=1e-3", "solver.t_end=0.01",
             f"foundation.probes=[{{name='at10', x={10 * spacing}}}, {{name='side', x=6.0, y=3}}]")
    out = run_soil_cosim(c, tmp_path / "p.nc")
    with open_result(out) as ds:
        assert list(ds["probe"].values) == ["at10", "side"]
        w = ds["soil_displacement"].values
        footing = ds["coupling_ballast_b_x"].values[:, 10]
    np.testing.assert_allclose(w[1:, 0], footing[1:], rtol=1e-9)
    assert np.all(w[1:, 0] > w[1:, 1]) and np.all(w[1:, 1] > 0)  # 3 m away: less, same sign
