"""Coupling iterations and predictors on the railway case: restored states are independent of
the live ones (a shallow copy in ``save_state`` is a known pitfall of coupling adapters), the
order of accuracy in H of extrapolation 0, 1, 2, and the recorded iterations of a run."""
import numpy as np
import pytest

from helpers import case
from railcosim.cosim.soil import SoilSubsystem
from railcosim.io.results import open_result
from railcosim.runs import simulate
from railcosim.runs.cosim import make_master
from railcosim.runs.sides import build_sides, integration_order
from test_cosim_convergence import DT, T, monolithic_rail
from test_soil_subsystem import PARAMS, PROBES, SLEEPERS, model  # noqa: F401 (fixture)


def steps_again_identically(sub, inputs, H, n=3):
    """save -> step, mutate -> restore -> step: the same outputs and state, and the saved
    array untouched by the stepping and by writes into the live state."""
    sub.set_inputs(*inputs)
    saved = sub.save_state()
    frozen = saved.copy()
    t0 = float(saved[0])
    for i in range(n):
        sub.do_step(t0 + i * H, H)
    first = sub.save_state(), sub.get_outputs()
    assert np.array_equal(saved, frozen)
    sub.restore_state(saved)
    live = sub.save_state()
    assert np.array_equal(live, frozen)
    saved[:] = np.nan  # the restored state owns its data
    for i in range(n):
        sub.do_step(t0 + i * H, H)
    again = sub.save_state(), sub.get_outputs()
    # to roundoff (the soil's threaded MKL substitution is not bitwise reproducible)
    np.testing.assert_allclose(again[0], first[0], rtol=1e-10, atol=1e-12 * np.abs(first[0]).max())
    for k in first[1]:
        np.testing.assert_allclose(again[1][k], first[1][k], rtol=1e-10, atol=0)


@pytest.mark.parametrize("sets", [
    ("cosim.split='wheel_rail'", "cosim.coupling='X-T'"),
    ("cosim.split='rail_sleeper'", "cosim.coupling='X-X'")])
def test_structural_restore_is_independent(sets):
    c = case("solver.dt=1e-6", "solver.method='cosim'", *sets)
    subs = build_sides(c)
    master = make_master(c, subs)
    master.initialize(0.0)  # consistent static inputs, then 1 % off, changing 1 % per 1e-4 s
    held = master.coupling_values()
    for sub in subs:
        values = {k: 1.01 * held[k] for k in sub.inputs}
        rates = {k: 100.0 * held[k] for k in sub.inputs}
        steps_again_identically(sub, (values, rates), 1e-5)


def test_soil_restore_is_independent(model):  # noqa: F811
    soil = SoilSubsystem(PARAMS, SLEEPERS, probes=PROBES, model=model)
    soil.initialize(0.0, {"ballast_force": np.full(5, 20e3)})
    steps_again_identically(soil, ({"ballast_force": np.full(5, 30e3)},
                                   {"ballast_force": np.full(5, 1e6)}), 1e-3)


@pytest.fixture(scope="module")
def reference():
    return monolithic_rail()


def iterated_rail(H, *sets):
    """Rail deflection at T of a W/R X-T run iterated to 1e-12, and its master."""
    c = case(f"solver.dt={DT}", "solver.method='cosim'", f"cosim.macro_step={H}",
             "cosim.split='wheel_rail'", "cosim.coupling='X-T'", "cosim.iterations.max=50",
             "cosim.iterations.tolerance=1e-12", *sets)
    sides = build_sides(c)
    master = make_master(c, integration_order(c, *sides))
    master.initialize(0.0)
    for _ in range(int(round(T / H))):
        master.step(H)
    snaps = [sub.snapshot() for sub in sides]
    return next(s["rail_deflection"] for s in snaps if "rail_deflection" in s), master


def test_iterated_gauss_seidel_reaches_iterated_jacobi(reference):
    """Converged, Gauss-Seidel and Jacobi reach one fixed point: GS's later subsystem takes the
    earlier one's outputs linear over the step when iterating (held at t + H it converged to
    another, first-order one: 7x the contact-force error).  At H = 1e-4 s the two agree to
    1e-8 of the deflection, 100x closer than either is to the monolithic run."""
    H = 1e-4
    w_j, _ = iterated_rail(H, "cosim.scheme='jacobi'")
    w_gs, m = iterated_rail(H, "cosim.scheme='gauss_seidel'")
    scale = np.max(np.abs(reference))
    gap, err = np.max(np.abs(w_gs - w_j)) / scale, np.max(np.abs(w_j - reference)) / scale
    assert gap < 1e-8 and gap < err / 100, (gap, err)  # measured 1.4e-11, 1.2e-6
    assert m.interpolation == 1


def rail_error(ref, H, *sets):
    """Relative error of the rail deflection at T (``make_master``: predictors, iterations)
    and the mean coupling passes per macro step."""
    c = case(f"solver.dt={DT}", "solver.method='cosim'", f"cosim.macro_step={H}", *sets)
    sides = build_sides(c)
    master = make_master(c, integration_order(c, *sides))
    master.initialize(0.0)
    passes = np.mean([master.step(H).iterations for _ in range(int(round(T / H)))])
    rail = sides[0].snapshot().get("rail_deflection", sides[1].snapshot().get("rail_deflection"))
    return np.max(np.abs(rail - ref)) / np.max(np.abs(ref)), passes


@pytest.mark.parametrize("sets, orders", [
    (("cosim.split='wheel_rail'", "cosim.coupling='X-T'"), [(0.8, 1.2), (1.7, 2.3), (2.3, 3.3)]),
    (("cosim.split='rail_sleeper'", "cosim.coupling='X-X'", "cosim.scheme='gauss_seidel'",
      "cosim.interpolation=1"), [(0.8, 1.2), (1.7, 2.3), (1.7, 2.3)]),
])
def test_order_of_accuracy_of_extrapolation(reference, sets, orders):
    """Errors at H = 1e-5, 2e-5, 4e-5 s (micro-step 1e-6 s): the measured orders
    log2(e(2H) / e(H)) of extrapolation 0, 1, 2 lie in the stated ranges (order 2 passes a
    chord, so its order is 2 at least, not 3: the subsystems take linear inputs) and each
    order is more accurate than the one below it at every H."""
    errors = []
    for p, (lo, hi) in enumerate(orders):
        e = [rail_error(reference, H, *sets, f"cosim.extrapolation={p}")[0]
             for H in (1e-5, 2e-5, 4e-5)]
        measured = np.log2(np.array(e[1:]) / e[:-1])
        assert np.all((lo < measured) & (measured < hi)), (p, e, measured)
        errors.append(e)
    assert np.all(np.diff(errors, axis=0) < 0), errors


def test_run_records_iterations(tmp_path):
    """An iterated run records passes and residuals per macro step; converged macro steps have
    a residual below the tolerance."""
    c = case("solver.method='cosim'", "solver.dt=1e-5", "solver.t_end=0.002", "output.dt=1e-4",
             "output.snapshot_times=[]", "cosim.macro_step=1e-4", "cosim.iterations.max=20",
             "cosim.iterations.tolerance=1e-9", "cosim.extrapolation=1")
    out = simulate(c, tmp_path / "it.nc")
    with open_result(out) as ds:
        passes, res = ds["coupling_iterations"].values, ds["coupling_residual"].values
        assert "iqn-ils iterations" in ds.attrs["cosim"]
    assert passes[0] == 0 and np.all((passes[1:] >= 1) & (passes[1:] <= 20))
    assert np.all(res[1:][passes[1:] < 20] <= 1e-9)


def test_iqn_ils_reaches_monolithic_where_explicit_fails(reference):
    """W/R X-T Jacobi 'held' at H = 2e-4 s: the explicit scheme is off by more than 30 % at T
    (the contact chatters); IQN-ILS iterations to 1e-9 are within 1e-4 of the monolithic run
    (micro-step 1e-6 s) in at most 6 passes per macro step on average."""
    sets = ("cosim.split='wheel_rail'", "cosim.coupling='X-T'", "cosim.feedthrough='held'")
    explicit, _ = rail_error(reference, 2e-4, *sets)
    iterated, passes = rail_error(reference, 2e-4, *sets, "cosim.iterations.max=30",
                                  "cosim.iterations.tolerance=1e-9")
    assert explicit > 0.3 and iterated < 1e-4 and passes <= 6, (explicit, iterated, passes)


def test_the_summary_gives_the_mean_passes(tmp_path):
    """``coupling_passes_mean`` counts every accepted macro step: with a row per macro step it
    is the mean of the recorded ``coupling_iterations``."""
    from railcosim.io.case import load_case
    c = load_case("paper/wheel_rigid_cosim_WR_XT_J", [
        "solver.t_end=0.005", "output.dt=1e-4", "output.snapshot_times=[]",
        "cosim.iterations.max=20", "cosim.iterations.acceleration='iqn-ils'"])
    with open_result(simulate(c, tmp_path / "r.nc")) as ds:
        passes = ds["coupling_iterations"].values[1:]  # row 0: the start, no macro step
        assert len(passes) == 50 and passes.min() >= 2
        assert ds.attrs["coupling_passes_mean"] == pytest.approx(passes.mean(), rel=1e-12)
        assert f"{passes.mean():.2f} coupling passes per macro step" in ds.attrs["status_message"]
