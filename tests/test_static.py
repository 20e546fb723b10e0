"""Static equilibrium: exact load balance, independent transfer-matrix solution, Winkler."""
import numpy as np
import pytest

from helpers import case, rail_w, track_with_force
from railcosim.integrate.newmark import contact_vector, static_equilibrium
from railcosim.model.assembly import assemble
from railcosim.model.build import build_system
from railcosim.model.parameters import GRAVITY
from railcosim.verification.analytic import winkler_point_load

STATIC = ("motion.reference_time=0", "solver.t_end=1e-4", "output.snapshot_times=[]")


def monolithic_static(*overrides):
    c = case(*overrides)
    system = build_system(c)
    s = assemble(system, list(system.parts))
    x, f = static_equilibrium(s, s.load, np.zeros(len(s.contacts)), 0.0)
    return c, system, s, x, f


def test_wheel_static_contact_force_and_ballast_sum():
    c, system, s, x, f = monolithic_static()
    assert f[0] == pytest.approx(c.vehicle.mass * GRAVITY, rel=1e-12)
    ballast = c.track.ballast_stiffness * x[s.dofs("sleepers")]
    assert ballast.sum() == pytest.approx(system.total_weight(), rel=1e-9)
    # Hertz: compression (f/K)^(2/3)
    N, dofs, _ = contact_vector(s, 0, 0.0)
    delta = x[s.dofs("vehicle")[0]] - N @ x[dofs]
    assert delta == pytest.approx((f[0] / c.contact.hertz_constant) ** (2 / 3), rel=1e-9)


def test_halfcar_static_wheel_loads_equal_single_wheel():
    _, _, _, _, f_wheel = monolithic_static()
    c, system, s, x, f = monolithic_static("vehicle.type='halfcar'")
    assert np.allclose(f, f_wheel[0], rtol=1e-9, atol=0)
    ballast = c.track.ballast_stiffness * x[s.dofs("sleepers")]
    assert ballast.sum() == pytest.approx(system.total_weight(), rel=1e-9)


def transfer_matrix_deflection(n_sup, spacing, EI, k_sup, load_support, P):
    """Independent exact solution: free–free beam on springs, point load on a support.

    State ``[w, theta, M, V]`` (w down, theta = w', M = -EI w'', V = M'); a field of length L
    without load maps it by the exact cubic; a spring k at a support with load P jumps the
    shear by ``k w - P``.  The two unknowns ``w, theta`` at the left end (M = V = 0) follow from
    M = V = 0 at the right end.
    """
    L = spacing

    def field(z):
        w, th, M, V = z
        # EI w'''' = 0, M = -EI w'', V = dM/dx = -EI w'''
        return np.array([w + th * L - M * L**2 / (2 * EI) - V * L**3 / (6 * EI),
                         th - M * L / EI - V * L**2 / (2 * EI), M + V * L, V])

    def sweep(z):
        ws = []
        for j in range(n_sup):
            w = z[0]
            z = z.copy()
            z[3] += k_sup * w - (P if j == load_support else 0.0)
            ws.append(w)
            if j < n_sup - 1:
                z = field(z)
        return z, np.array(ws)

    base, _ = sweep(np.zeros(4))
    cols = [sweep(e)[0] - base for e in (np.array([1.0, 0, 0, 0]), np.array([0, 1.0, 0, 0]))]
    A = np.array([[cols[0][2], cols[1][2]], [cols[0][3], cols[1][3]]])
    w0, th0 = np.linalg.solve(A, -base[2:])
    return sweep(np.array([w0, th0, 0.0, 0.0]))[1]


def test_point_load_matches_transfer_matrix_solution():
    """Hermite elements are nodally exact for point loads: agreement to roundoff."""
    P = 100e3
    c, system, s = track_with_force("track.gravity=false", "track.elements_per_bay=3",
                                    "track.n_sleepers=21", *STATIC)
    x, _ = static_equilibrium(s, s.load, np.array([P]), 0.0)  # wheel at the middle sleeper
    t = c.track
    k_sup = t.railpad_stiffness * t.ballast_stiffness / (t.railpad_stiffness + t.ballast_stiffness)
    ref = transfer_matrix_deflection(t.n_sleepers, t.sleeper_spacing, t.rail.EI, k_sup,
                                     t.n_sleepers // 2, P)
    w = rail_w(s, x)[:: t.elements_per_bay]
    assert np.max(np.abs(w - ref)) < 1e-9 * np.max(np.abs(ref))


def test_densely_supported_rail_approaches_winkler():
    """Supports every 0.05 m (k = 1e8 N/m^2): within 0.05 % of the Winkler closed form."""
    spacing, k_w, P = 0.05, 1e8, 100e3
    c, system, s = track_with_force(
        "track.gravity=false", f"track.sleeper_spacing={spacing}", "track.n_sleepers=401",
        "track.elements_per_bay=1", "track.railpad_stiffness=1e11",
        f"track.ballast_stiffness={k_w * spacing}", "motion.reference_time=0.0",
        "motion.reference_position=10.0", *STATIC)
    x, _ = static_equilibrium(s, s.load, np.array([P]), 0.0)
    xn = system.rails["rail"].x_nodes
    ref = winkler_point_load(xn - 10.0, P, c.track.rail.EI, k_w)
    w = rail_w(s, x)
    near = np.abs(xn - 10.0) < 4.0
    assert np.max(np.abs(w - ref)[near]) < 5e-4 * ref.max()


def test_static_start_that_does_not_converge_is_a_divergence():
    """A static start that cannot converge is reported as a divergence (exit 3), not a crash."""
    from railcosim.cosim.master import Master
    from railcosim.errors import CoSimulationDiverged, SubsystemDiverged
    from railcosim.runs.sides import build_sides
    c = case()
    s = assemble(build_system(c), ["vehicle", "rail", "sleepers"])
    with pytest.raises(SubsystemDiverged, match="static equilibrium"):
        static_equilibrium(s, s.load, np.zeros(len(s.contacts)), 0.0, maxit=1)
    cc = case("solver.method='cosim'", "cosim.coupling='X-X'")
    with pytest.raises(CoSimulationDiverged, match="static start"):
        Master(build_sides(cc), "jacobi").initialize(0.0, maxit=1, tol=1e-300)
