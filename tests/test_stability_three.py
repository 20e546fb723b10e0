"""The stability map of the split in three (vehicle | track | soil) on tiny soil meshes:
ARPACK and the power iteration against the dense one-step matrix, the map's verdicts against
runs, and the limit of a rigid soil against the wheel/rail split's map."""
import numpy as np
import pytest

from helpers import case
from railcosim.cosim.stability import EPS
from railcosim.runs import stability as S

SOIL = ("foundation.type='soil'", "foundation.target_frequency=5",
        "foundation.elements_per_wavelength=1", "foundation.footing_length=0.5",
        "foundation.footing_width=0.5", "solver.method='cosim'", "output.snapshot_times=[]",
        "solver.dt=1e-5", "motion.reference_time=0")
THREE = ("cosim.split='wheel_rail+sleeper_soil'",)
# 2 sleepers (605 unknowns in the map), the contact on the first one (the rail's end)
TINY = (*SOIL, *THREE, "track.n_sleepers=2", "foundation.radius=1",
        "motion.reference_position=0", "solver.t_end=0.001")
# 4 sleepers: runs of 0.015 s from x = 0.3 m stay off the rail's ends
SHORT = (*SOIL, *THREE, "track.n_sleepers=4", "foundation.radius=1.5",
         "motion.reference_position=0.3", "solver.t_end=0.015")
HS = [2e-4, 3e-4, 5e-4]  # s: the map's and the runs' macro steps on SHORT
SCHEMES = ["jacobi", "gauss_seidel"]


def _step(c, H, eps=EPS, t=0.0):
    master, _, starts = S._started(c, [t], None)
    master.restore_state(starts[0])
    return S.StepMap(master, H, eps)


def test_configurations_of_the_split_in_three():
    """Its Jacobi and Gauss-Seidel with the case's contact coupling (X-X too) and order."""
    for coupling in ("X-T", "X-X"):
        cases = S.configurations(case(*TINY, f"cosim.coupling='{coupling}'",
                                      "cosim.first='lower'"), [0, 1])
        assert [S.label(c) for c in cases] == [
            f"W/R+S/S {coupling} {s} p{p}" for s in ("J", "GS") for p in (0, 1)]
        assert {c.cosim.first for c in cases} == {"lower"}


@pytest.mark.slow
@pytest.mark.parametrize("scheme, H, verdict", [("jacobi", 1e-4, -1),
                                                ("gauss_seidel", 5e-5, 1)])
def test_map_equals_dense_matrix(scheme, H, verdict):
    """Reference: the eigenvalues of the dense one-step matrix (``StepMap.matrix``, 605
    applications) at eps = 1e-6, the linearisation to ~1e-5 (the forward difference's Hertz
    error scales with eps: 4.8e-4 at the map's 1e-4 with unit columns, 4.7e-6 at 1e-6).
    ARPACK on the same operator: the 4 largest magnitudes within 2e-5.  The map's own numbers
    at its eps: its verdict; where it grows (Jacobi at 0.1 ms, rho = 1.119) its ARPACK from
    the growth test's direction within 1e-4 (measured 1e-5) and the growth test's rate within
    1e-2 (measured 3e-3: a complex pair); where it does not (Gauss-Seidel at 0.05 ms), its
    bound on rho (``GROWTH_STABLE^(2/n)``) above the dense rho <= 1 (+ 1e-5, the
    difference's accuracy: measured 1 + 3e-6, a lightly damped track mode)."""
    c = [x for x in S.configurations(case(*TINY)) if x.cosim.scheme == scheme][0]
    fine = _step(c, H, eps=1e-6)
    assert fine.n > 600  # the whole vehicle, track and soil state, no reduction
    dense = np.sort(np.abs(np.linalg.eigvals(fine.matrix())))[::-1]
    import scipy.sparse.linalg as spla
    op = spla.LinearOperator((fine.n, fine.n), matvec=fine.apply, dtype=float)
    vals = spla.eigs(op, k=4, which="LM", tol=1e-8, maxiter=300, return_eigenvectors=False)
    np.testing.assert_allclose(np.sort(np.abs(vals))[::-1], dense[:4], rtol=2e-5)
    m = S.stability_map(case(*TINY, f"cosim.scheme='{scheme}'"), [H], positions=1)
    i = m.labels.index(S.label(c))
    assert m.verdict()[i, 0] == verdict
    if verdict == -1:
        assert dense[0] > 1.1 and m.source[i, 0, 0] == 1
        assert m.rho[i, 0, 0] == pytest.approx(dense[0], rel=1e-4)
        step = _step(c, H)
        rate = step.growth(S.growth_steps(H))[1]
        assert rate == pytest.approx(dense[0], rel=1e-2)
    else:
        assert dense[0] <= 1 + 1e-5 < m.rho[i, 0, 0]


@pytest.fixture(scope="module")
def short_map(tmp_path_factory):
    """``railcosim stability`` on the 4-sleeper case at H = 0.2, 0.3 and 0.5 ms."""
    from typer.testing import CliRunner

    from railcosim.cli import app
    out = tmp_path_factory.mktemp("three") / "three.nc"
    args = ["stability", "--H", ",".join(map(str, HS)), "--positions", "2", "-o", str(out)]
    for o in SHORT:
        args += ["--set", o]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    return out, res.output


def test_map_from_the_command_line(short_map):
    """Both schemes mapped (NaN accuracy: no monolithic reference over the soil), the largest
    stable H named, netCDF + PNG written."""
    import xarray as xr
    out, text = short_map
    with xr.open_dataset(out) as ds:
        assert list(ds.configuration.values) == ["W/R+S/S X-T J p0", "W/R+S/S X-T GS p0"]
        assert ds.verdict.values.tolist() == [[1, -1, -1], [1, -1, -1]]
        assert ds.largest_stable_H.values.tolist() == [2e-4, 2e-4]
        assert np.isnan(ds.accuracy.values).all()
    assert out.with_suffix(".png").stat().st_size > 0
    assert any(line.startswith("W/R+S/S X-T GS p0") and "0.0002" in line
               for line in text.splitlines())


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("H", HS)
def test_map_agrees_with_runs(tmp_path, short_map, scheme, H):
    """Where the map calls the split in three stable (0.2 ms) its 0.015 s run is stable by
    the runs' criterion (railcosim.runs.watch.verdict: the contact never opens, no growing
    swing) and ``run_warning`` is silent; where unstable (0.3, 0.5 ms) the contact opens
    (measured in 6 % / 2 % of the macro steps at 0.3 ms, 93 % / 60 % at 0.5 ms, Jacobi /
    Gauss-Seidel) and the run is warned of."""
    import xarray as xr

    from railcosim.io.results import open_result
    from railcosim.runs import simulate
    from railcosim.runs.watch import verdict
    with xr.open_dataset(short_map[0]) as ds:
        mapped = int(ds.verdict.values[SCHEMES.index(scheme), HS.index(H)])
    assert mapped in (1, -1)
    stable = mapped == 1
    c = case(*SHORT, f"cosim.scheme='{scheme}'", f"cosim.macro_step={H}", f"output.dt={H}")
    note = S.run_warning(c)
    assert (note is None) == stable, note
    if not stable:
        assert f"unstable at H = {H:g} s" in note
    with open_result(simulate(c, tmp_path / "r.nc")) as ds:
        word, why = verdict(dict(ds.attrs))
    assert (word == "stable") == stable, why


def test_run_warns_from_the_command_line(tmp_path):
    from typer.testing import CliRunner

    from railcosim.cli import app
    args = ["run", "-o", str(tmp_path / "r.nc"), "--no-plot"]
    # the run's 30 macro steps compound the growth (a run of a few steps is not warned)
    for o in (*SHORT, "cosim.macro_step=5e-4", "output.dt=5e-4"):
        args += ["--set", o]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert res.output.index("warning: the stability map") < res.output.index("wrote")


@pytest.mark.parametrize("scheme", ["jacobi", "gauss_seidel"])
def test_rigid_soil_limit_is_the_wheel_rail_map(scheme):
    """A soil of E = 1e12 Pa (its footings settle 2e-7 m under the 99 kN the track's 4.4 mm
    static deflection puts on them) leaves the track on a rigid foundation: the split in
    three's spectral radius (ARPACK) = the rigid W/R split's (dense) at both contact positions
    and an unstable H = 0.3 ms (rho 5.59 and 1.43 for Jacobi, 2.52 and 1.42 for Gauss-Seidel;
    measured within 4e-5), to 1e-4, and at 0.05 ms both stable.  At eps = 1e-6: at the map's
    1e-4 the dense matrix's unit columns carry the Hertz error of the difference (3.5e-3 for
    Gauss-Seidel, 2.5125 against 2.5212).  (Before the master passed kinematics before the
    forces per output, the Jacobi 'exchange' of the split in three was 'held' at the contact:
    2.14.)"""
    stiff = ("foundation.young_modulus=1e12", f"cosim.scheme='{scheme}'")
    three = [x for x in S.configurations(case(*TINY, *stiff)) if x.cosim.scheme == scheme][0]
    rigid = case(*[o for o in TINY if "split" not in o and not o.startswith("foundation")],
                 "cosim.split='wheel_rail'", "cosim.coupling='X-T'", *stiff[1:])
    times = S.contact_times(rigid, [0.0, 0.5])
    statics = S.Statics.solve(rigid, times)
    for H in (5e-5, 3e-4):
        got, want = [], []
        for (c, st), out in (((three, None), got), ((rigid, statics), want)):
            master, _, starts = S._started(c, times, st)
            for start in starts:
                master.restore_state(start)
                out.append(S.StepMap(master, H, 1e-6).spectral_radius(k=4, tol=1e-6,
                                                                      restarts=100)[0])
        np.testing.assert_allclose(got, want, rtol=1e-4)
        assert (max(want) > 1.1) == (H == 3e-4), want
