"""Dynamics: moving load vs Frýba, Newmark order, energy conservation, divergence detection."""
import re

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from helpers import case, energy, rail_w, track_with_force
from railcosim.errors import SubsystemDiverged
from railcosim.integrate.newmark import Newmark, static_equilibrium
from railcosim.io.results import open_result
from railcosim.model.assembly import assemble
from railcosim.model.build import build_system
from railcosim.model.system import System
from railcosim.model.track import add_track
from railcosim.runs.cosim import run_cosim
from railcosim.runs.monolithic import run_monolithic
from railcosim.verification.analytic import critical_speed, moving_load_steady_state


def test_moving_load_approaches_fryba_steady_state():
    """Constant load at 200 m/s (0.39 v_cr) on a finely supported rail (k = 1e7 N/m^2,
    c = 0.3 critical): after the start transient the profile around the load is within 0.1 %
    of the peak of the steady-state solution, and clearly not the static one."""
    s_sup, k, P, v = 0.1, 1e7, 100e3, 200.0
    ms = 0.01
    c0, system, s = track_with_force(
        "track.gravity=false", f"track.sleeper_spacing={s_sup}", "track.n_sleepers=321",
        "track.elements_per_bay=1", "track.railpad_stiffness=1e10", "track.railpad_damping=0",
        f"track.sleeper_mass={ms}", f"track.ballast_stiffness={k * s_sup}",
        "motion.reference_time=0", "motion.reference_position=10.0", f"motion.speed={v}",
        "solver.t_end=0.06", "output.snapshot_times=[]")
    rail = c0.track.rail
    m = rail.mass_per_length + ms / s_sup
    c = 0.3 * 2 * np.sqrt(k * m)
    system = build_system(c0.model_copy(update={"track": c0.track.model_copy(
        update={"ballast_damping": c * s_sup})}))
    s = assemble(system, ["rail", "sleepers"], {"contact": "T"})
    x0, _ = static_equilibrium(s, s.load, np.array([P]), 0.0)
    nm = Newmark(s, 2e-5)
    nm.set_state(0.0, x0, np.zeros(s.n), np.zeros(s.n))
    nm.c_p0[:] = P
    nm.advance(0.06)
    xl = 10.0 + v * 0.06
    xn = system.rails["rail"].x_nodes
    near = np.abs(xn - xl) < 5.0
    w = rail_w(s, nm.x)[near]
    ref = moving_load_steady_state(xn[near] - xl, P, v, rail.EI, m, k, c)
    static = moving_load_steady_state(xn[near] - xl, P, 1e-3, rail.EI, m, k, c)
    assert v / critical_speed(rail.EI, m, k) == pytest.approx(0.39, abs=0.01)
    err = np.max(np.abs(w - ref)) / ref.max()
    assert err < 1e-3
    assert np.max(np.abs(w - static)) / ref.max() > 4 * err


def wheel_state(dt, t_end=0.004):
    c = case("solver.t_end=0.01", "output.snapshot_times=[]")
    system = build_system(c)
    s = assemble(system, list(system.parts))
    x0, f0 = static_equilibrium(s, s.load, np.zeros(1), 0.0)
    nm = Newmark(s, dt)
    nm.set_state(0.0, x0, np.zeros(s.n), np.zeros(s.n), f0)
    nm.advance(t_end)
    return nm.x[s.dofs("vehicle")[0]], nm.c_force[0]


def test_newmark_second_order_on_wheel_displacement():
    """Error of the wheel displacement at t = 4 ms against dt = 2.5 us: ratio 4 per halving.

    (Below dt ~ 5 us the error reaches a floor of ~1e-11 m set by the rail's unresolved
    high-frequency modes, so the study uses 80, 40, 20 us.)"""
    ref, _ = wheel_state(2.5e-6)
    errs = [abs(wheel_state(dt)[0] - ref) for dt in (8e-5, 4e-5, 2e-5)]
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert all(3.6 < r < 4.6 for r in ratios), ratios


def test_energy_conserved_undamped_contact_free_track():
    c, _, loaded = track_with_force(
        "track.gravity=false", "track.railpad_damping=0", "track.ballast_damping=0",
        *("motion.reference_time=0", "solver.t_end=1e-4", "output.snapshot_times=[]"))
    x0, _ = static_equilibrium(loaded, loaded.load, np.array([1e5]), 0.0)  # deflected rail ...
    system = System()
    add_track(system, c.track)
    s = assemble(system, list(system.parts))  # ... released: no wheel, no contact
    nm = Newmark(s, 1e-5)
    a0 = spla.spsolve(s.M.tocsc(), -(s.K @ x0))  # consistent initial acceleration
    nm.set_state(0.0, x0, np.zeros(s.n), a0)
    e0 = energy(s, x0, np.zeros(s.n))
    nm.advance(1.0)  # 1e5 steps
    assert int(nm.clock[2]) == 100_000
    assert abs(energy(s, nm.x, nm.v) - e0) < 1e-9 * e0
    assert np.max(np.abs(nm.v)) > 1e-3  # it did move


def test_divergence_is_reported_with_time_and_quantity(tmp_path):
    c = case("solver.t_end=0.01", "output.snapshot_times=[]", "solver.force_limit_factor=1.01",
             "output.flush_rows=10")
    out = tmp_path / "div.nc"
    with pytest.raises(SubsystemDiverged) as info:
        run_monolithic(c, out)
    assert "contact force" in str(info.value) and info.value.time > 0
    with open_result(out) as ds:
        assert ds.attrs["status"] == "diverged"
        assert "contact force" in ds.attrs["status_message"]
        assert ds.sizes["time"] > 1 and float(ds["time"][-1]) <= info.value.time + 1e-12
        assert np.isfinite(ds["contact_force"].values).all()


def test_adaptive_step_error_follows_tolerance():
    """Adaptive Newmark (dt_max = 1e-4 s) on the wheel case over 20 ms, against dt = 1e-6 s:
    tightening atol from 1e-8 to 1e-12 m cuts the contact-force error >= 10x, with fewer steps
    than the fixed fine run, and atol = 1e-8 m beats the fixed step dt_max."""
    c = case("output.snapshot_times=[]")
    system = build_system(c)
    s = assemble(system, list(system.parts))
    x0, f0 = static_equilibrium(s, s.load, np.zeros(1), 0.0)

    def run(dt, **kw):
        nm = Newmark(s, dt, levels=12, rtol=0.0, **kw)
        nm.set_state(0.0, x0, 0 * x0, 0 * x0, f0)
        nm.advance(0.02)
        return nm.c_force[0], nm.clock.copy()

    ref, _ = run(1e-6)
    loose, clock_loose = run(1e-4, adaptive=True, atol=1e-8)
    tight, clock_tight = run(1e-4, adaptive=True, atol=1e-12)
    fixed, _ = run(1e-4)
    assert abs(tight - ref) * 10 < abs(loose - ref)
    assert clock_loose[2] < clock_tight[2] < 20_000
    assert clock_tight[1] > 0  # some steps were rejected and halved
    assert abs(loose - ref) < abs(fixed - ref)


@pytest.mark.parametrize("method", ["monolithic", "cosim"])
@pytest.mark.parametrize("atol, warned", [(1e-15, True), (1e-3, False)])
def test_steps_above_tolerance_at_the_finest_level_are_reported(tmp_path, atol, warned, method):
    """With one level the adaptive mode cannot halve: the steps it must accept above the
    tolerance are counted and named in the result's status."""
    c = case("solver.t_end=0.005", "output.snapshot_times=[]", "solver.dt=1e-5",
             "solver.adaptive=true", "solver.levels=1", f"solver.atol={atol}", "solver.rtol=0.0",
             f"solver.method='{method}'", "cosim.macro_step=1e-4")
    out = tmp_path / "tol.nc"
    (run_monolithic if method == "monolithic" else run_cosim)(c, out)
    with open_result(out) as ds:
        msg = ds.attrs["status_message"]
        assert ds.attrs.get("warning", "") == (msg.split("; ")[-1] if warned else "")
    found = re.search(r"(\d+) steps accepted above the tolerance", msg)
    assert bool(found) == warned and ("solver.levels" in msg) == warned, msg
    if warned:  # all 500 steps (of the track, for the co-simulation; the lone wheel under a
        # force constant over the macro step has no error and is not counted)
        assert 500 <= int(found.group(1)) <= (500 if method == "monolithic" else 1000)


@pytest.mark.parametrize("n", [20, 33, 34, 101, 404])
def test_banded_solve_matches_sparse_direct(n):
    """The kernel's L D L^T solve (twisted from n >= 32) against SuperLU, to roundoff."""
    from railcosim.integrate.banded import cholesky_band
    from railcosim.integrate.newmark_kernel import band_solve

    c = case()
    system = build_system(c)
    s = assemble(system, list(system.parts))
    A = (s.K + 4e12 * s.M + 2e6 * s.C).tocsc()[:n, :n]
    lrow, lcol = cholesky_band(A, 4)
    rhs = np.random.default_rng(n).normal(size=n)
    out = np.zeros(n)
    band_solve(lrow, lcol, rhs, out)
    ref = spla.spsolve(A, rhs)
    assert np.max(np.abs(out - ref)) < 1e-12 * np.max(np.abs(ref))
