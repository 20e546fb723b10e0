"""The matrix-free stability map of a co-simulation against closed forms."""
import numpy as np
import pytest

from railcosim.cosim.master import Master
from railcosim.cosim.stability import StepMap
from test_coupling_exact import CONFIGS, converged_matrix, extrapolated_matrix, split, start
from test_master_exact import H, scheme_matrix


@pytest.mark.parametrize("order", [0, 1, 2])
@pytest.mark.parametrize("scheme, coupling, feedthrough", CONFIGS)
def test_two_mass_map_equals_closed_form(scheme, coupling, feedthrough, order):
    """Spectral radius of the finite-difference map of the master and its subsystems at the
    start = that of the closed-form amplification matrix (explicit, extrapolation 0, 1, 2)."""
    upper, lower = split(coupling)
    master = Master([upper, lower], scheme, feedthrough, extrapolation=order)
    start(master, coupling)
    got = StepMap(master, H).spectral_radius()[0]
    T = extrapolated_matrix(scheme_matrix(scheme, coupling, feedthrough), order)
    want = max(abs(np.linalg.eigvals(T)))
    assert got == pytest.approx(want, rel=1e-6)


def test_two_mass_iterated_map_equals_converged_closed_form():
    upper, lower = split("X-T")
    master = Master([upper, lower], "jacobi", "held", max_iterations=50, tolerance=1e-14)
    start(master, "X-T")
    got = StepMap(master, H).spectral_radius()[0]
    want = max(abs(np.linalg.eigvals(converged_matrix(scheme_matrix("jacobi", "X-T", "held")))))
    assert got == pytest.approx(want, rel=1e-5)


SHORT = ("solver.method='cosim'", "track.n_sleepers=31", "motion.reference_time=0.01",
         "solver.t_end=0.02", "cosim.feedthrough='held'", "output.snapshot_times=[]")


@pytest.mark.slow
def test_map_agrees_with_runs(monkeypatch, tmp_path):
    """W/R X-T 'held' at H = 1e-4 s on a 31-sleeper track: the map calls Jacobi unstable
    (rho > 1.01) and Gauss-Seidel stable; over 0.02 s the Jacobi run loses contact in some
    macro steps with force peaks above twice the static load, the Gauss-Seidel run keeps the
    contact force within 10 % of it.  The netCDF + PNG are written."""
    from helpers import case
    from railcosim.runs import stability as S
    from railcosim.runs.cosim import make_master
    from railcosim.runs.sides import build_sides, integration_order
    monkeypatch.setattr(S, "PAPER", [("wheel_rail", "X-T", "jacobi"),
                                     ("wheel_rail", "X-T", "gauss_seidel")])
    c = case(*SHORT)
    result = S.stability_map(c, [1e-4], positions=1)
    assert result.verdict().ravel().tolist() == [-1, 1] and result.rho[0, 0, 0] > 1.01
    nc, png = S.write_map(result, tmp_path / "map.nc")
    assert nc.stat().st_size > 0 and png.stat().st_size > 0 and result.status == "completed"
    static = c.static_wheel_load
    for scheme, chatters in (("jacobi", True), ("gauss_seidel", False)):
        cc = case(*SHORT, f"cosim.scheme='{scheme}'", "cosim.macro_step=1e-4")
        master = make_master(cc, integration_order(cc, *build_sides(cc)))
        master.initialize(0.0)
        f = []
        for _ in range(200):
            master.step(1e-4)
            f.append(master.coupling_values()["contact.force"][0])
        f = np.array(f)
        if chatters:
            assert np.any(f <= 0) and f.max() > 2 * static
        else:
            assert np.all(np.abs(f - static) < 0.1 * static)


@pytest.mark.parametrize("args, words", [
    (["--H", "1e-3:1e-6:3"], "--H"), (["--H", "0,1e-4"], "--H"),
    (["--extrapolation", "3"], "--extrapolation"), (["--positions", "0"], "--positions"),
    (["--feedthrough", "held,rates"], "--feedthrough"), (["--iterations", "0"], "--iterations"),
    (["--iterations", "2.5"], "--iterations"), (["--jobs", "0"], "--jobs"),
    (["--positions", "65"], "--positions")])
def test_stability_cli_refuses_bad_input(args, words, tmp_path):
    from typer.testing import CliRunner

    from railcosim.cli import app
    res = CliRunner().invoke(app, ["stability", *args, "-o", str(tmp_path / "s.nc")])
    assert res.exit_code == 2 and words in res.output and "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1, res.output  # one line, no usage block
    assert not (tmp_path / "s.nc").exists()


def test_configurations_sweep_feedthrough_and_iterations():
    """--feedthrough / --iterations: every combination with the paper's eight, labelled apart;
    those whose feed-throughs coincide (Gauss-Seidel, X-X) once, without the token."""
    from helpers import case
    from railcosim.runs.stability import configurations, label
    c = case()
    cases = configurations(c, [0, 1], ["held", "exchange", "held"], [1, 20])
    assert len(cases) == (6 + 2 * 2) * 2 * 2  # W/R and R/S X-T Jacobi under both
    keys = {(x.cosim.split, x.cosim.coupling, x.cosim.scheme, x.cosim.feedthrough,
             x.cosim.iterations.max, x.cosim.extrapolation) for x in cases}
    assert len(keys) == len(cases)
    names = [label(x, feedthrough=True) for x in cases]
    assert len(set(names)) == len(cases) and "W/R X-T J p1 held it<=20" in names
    assert "R/S X-T J p0 exchange" in names and "W/R X-T GS p1 it<=20" in names
    assert not [n for n in names if "GS" in n or "X-X" in n if "held" in n or "exchange" in n]
    assert {x.cosim.iterations.acceleration for x in cases} == {c.cosim.iterations.acceleration}


def test_configurations_interpolate_gauss_seidel_only():
    """A case's interpolation N: its Gauss-Seidel configurations with it (label ``iN``), the
    Jacobi ones without (a run refuses it)."""
    from helpers import case
    from railcosim.runs.stability import configurations, label
    cases = configurations(case("cosim.scheme='gauss_seidel'", "cosim.interpolation=1"))
    for x in cases:
        gs = x.cosim.scheme == "gauss_seidel"
        assert x.cosim.interpolation == int(gs) and label(x).endswith(" i1") == gs
    assert label(cases[1]) == "W/R X-X GS p0 i1"


def test_stability_cli_names_H_on_a_word(tmp_path):
    """``--H 1e-5,abc`` and ``--H a:b:c``: one line naming --H, exit 2."""
    from typer.testing import CliRunner

    from railcosim.cli import app
    for bad in ("1e-5,abc", "a:b:c"):
        res = CliRunner().invoke(app, ["stability", "--H", bad, "-o", str(tmp_path / "s.nc")])
        assert res.exit_code == 2 and "--H" in res.output and "Traceback" not in res.output


def test_summary_says_none_without_a_stable_H():
    from railcosim.runs.stability import LEGEND, StabilityMap, summary
    shape = (1, 2, 1)
    m = StabilityMap(["W/R X-T J p0"], np.array([1e-4, 2e-4]), np.zeros(1),
                     np.full(shape, 1.5), np.ones(shape, int), np.full(shape, 50.0),
                     np.full((1, 2), np.nan), np.full((1, 2), np.nan), 0.0, 0.25, 0.0)
    lines = summary(m)
    assert lines[0] == LEGEND and "none" in lines[2] and "nan" not in lines[2]


def test_interrupted_map_says_so_and_claims_nothing_unmapped(tmp_path):
    """A configuration not mapped (the map interrupted) is undetermined, not stable (its
    positions NaN would claim nothing), and the file's status says ``interrupted``."""
    import xarray as xr

    from railcosim.runs.stability import StabilityMap, write_map
    shape = (2, 1, 1)
    rho = np.array([0.999, np.nan]).reshape(shape)
    m = StabilityMap(["W/R X-X J p0", "W/R X-X GS p0"], np.array([1e-4]), np.zeros(1), rho,
                     np.full(shape, -1), np.where(np.isnan(rho), np.nan, 1.0),
                     np.full((2, 1), 1e-3), np.full((2, 1), np.nan), 0.0, 0.25, 0.0,
                     np.full((2, 1), np.nan), mapped=np.array([True, False]))
    assert m.verdict().ravel().tolist() == [1, 0] and m.status == "interrupted"
    nc, _ = write_map(m, tmp_path / "m.nc")
    with xr.open_dataset(nc) as ds:
        assert ds.attrs["status"] == "interrupted" and ds["mapped"].values.tolist() == [1, 0]
        assert np.isnan(ds["largest_stable_H"].values[1])
