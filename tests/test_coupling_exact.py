"""Extrapolation and iterations checked exactly on the two-mass oscillator of test_master_exact.

One Newmark micro-step per macro step sees an input only at the end of the step, so with
extrapolation of order p the explicit scheme's map is the zero-order-hold map ``T0`` of
:func:`test_master_exact.scheme_matrix` applied to the extrapolated end values
``sum_j c_j U(t - jH)`` (uniform Lagrange weights), with the history of the exchanged values in
the state.  Coupling iterations to convergence have the fixed point ``U = T0_Uz z + T0_UU U`` of
that map; that is the monolithic Newmark step of the whole oscillator (both ends of every cut
element at ``t + H``), which a monolithic run checks independently.
"""
import numpy as np
import pytest

from railcosim.cosim.acceleration import make_acceleration, qr_filter
from railcosim.cosim.master import Master
from railcosim.cosim.structural import StructuralSubsystem
from railcosim.integrate.newmark import Newmark
from railcosim.model.assembly import assemble
from test_master_exact import H, k, scheme_matrix, two_mass

WEIGHTS = {0: [1.0], 1: [2.0, -1.0], 2: [3.0, -3.0, 1.0]}  # u(t + H) from u(t), u(t - H), ...
X0 = (0.01, -0.02)


def split(coupling):
    system = two_mass()
    lower_role = "X" if coupling == "X-X" else "T"
    return (StructuralSubsystem("upper", system, ("m1",), "spring", "X", lower_role, dt_max=H),
            StructuralSubsystem("lower", system, ("m2",), "spring", lower_role, "X", dt_max=H))


def start(master, coupling):
    """Both masses displaced at rest; the held inputs consistent with them."""
    x0 = [np.array([X0[0]]), np.array([X0[1]])]
    u1 = {"spring.b.x": x0[1], "spring.b.v": np.zeros(1)}
    u2 = ({"spring.a.x": x0[0], "spring.a.v": np.zeros(1)} if coupling == "X-X"
          else {"spring.force": np.array([k * (X0[0] - X0[1])])})
    master.initialize(0.0, [u1, u2], states=x0)
    held = [X0[1], 0.0] + ([X0[0], 0.0] if coupling == "X-X" else [k * (X0[0] - X0[1])])
    return np.array([X0[0], 0, 0, X0[1], 0, 0]), np.array(held)


def extrapolated_matrix(T0, order):
    """Map of w = (z, U(t), U(t - H), ..., U(t - order H)): T0 on the extrapolated U."""
    nu = T0.shape[0] - 6
    c = WEIGHTS[order]
    n = 6 + nu * len(c)
    pred = np.zeros((6 + nu, n))
    pred[:6, :6] = np.eye(6)
    for j, cj in enumerate(c):
        pred[6:, 6 + j * nu:6 + (j + 1) * nu] = cj * np.eye(nu)
    step = T0 @ pred
    T = np.zeros((n, n))
    T[:6 + nu] = step
    T[6 + nu:, 6:n - nu] = np.eye(nu * (len(c) - 1))  # the history shifts
    return T


def converged_matrix(T0):
    """Map of z under iterations to convergence: the fixed point of the held inputs."""
    Z, U = slice(0, 6), slice(6, None)
    nu = T0.shape[0] - 6
    G = np.linalg.solve(np.eye(nu) - T0[U, U], T0[U, Z])
    return T0[Z, Z] + T0[Z, U] @ G


CONFIGS = [("jacobi", "X-X", "held"), ("jacobi", "X-T", "held"), ("jacobi", "X-T", "exchange"),
           ("gauss_seidel", "X-X", "held"), ("gauss_seidel", "X-T", "exchange")]


@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("scheme, coupling, feedthrough", CONFIGS)
def test_extrapolation_matches_closed_form(scheme, coupling, feedthrough, order):
    upper, lower = split(coupling)
    master = Master([upper, lower], scheme, feedthrough, extrapolation=order)
    z, held = start(master, coupling)
    T = extrapolated_matrix(scheme_matrix(scheme, coupling, feedthrough), order)
    w = np.concatenate([z, np.tile(held, order + 1)])
    for _ in range(40):
        master.step(H)
        w = T @ w
        got = [upper.integ.x[0], upper.integ.v[0], lower.integ.x[0], lower.integ.v[0]]
        assert np.allclose(got, w[[0, 1, 3, 4]], rtol=1e-10, atol=1e-13)


def rho(T):
    return max(abs(np.linalg.eigvals(T)))


def test_extrapolation_helps_and_hurts(monkeypatch):
    """Spectral radii of the closed forms (checked against the master above): at H = 0.02 s
    extrapolation of order 1 makes the unstable zero-order hold of Jacobi X-T 'exchange'
    stable; at H = 0.04 s it makes Jacobi X-T 'held' less stable, order 2 more stable."""
    import test_master_exact
    J_exch, J_held = ("jacobi", "X-T", "exchange"), ("jacobi", "X-T", "held")
    assert rho(scheme_matrix(*J_exch)) > 1 > rho(extrapolated_matrix(scheme_matrix(*J_exch), 1))
    monkeypatch.setattr(test_master_exact, "H", 0.04)
    r = [rho(extrapolated_matrix(scheme_matrix(*J_held), p)) for p in (0, 1, 2)]
    assert r[1] > r[0] > r[2] > 1, r
    assert rho(converged_matrix(scheme_matrix(*J_held))) < 1


def monolithic_newmark(n_steps):
    """The whole oscillator by Newmark, dt = H, from the same start: (x1, v1, x2, v2) rows."""
    s = assemble(two_mass(), ["m1", "m2"], {})
    nm = Newmark(s, H)
    x = np.array(X0)
    nm.set_state(0.0, x, np.zeros(2), np.zeros(2))  # at rest, a = 0: as the subsystems start
    rows = []
    for _ in range(n_steps):
        nm.advance(H)
        rows.append([nm.x[0], nm.v[0], nm.x[1], nm.v[1]])
    return np.array(rows), s


@pytest.mark.parametrize("acceleration, reuse, mean_passes", [
    ("iqn-ils", 4, 2.5), ("iqn-ils", 0, 5.0), ("aitken", 0, 20.0), ("constant", 0, 45.0)])
@pytest.mark.parametrize("scheme, coupling, feedthrough", [("jacobi", "X-T", "held"),
                                                           ("gauss_seidel", "X-X", "held")])
def test_iterations_converge_to_monolithic(scheme, coupling, feedthrough, acceleration, reuse,
                                           mean_passes):
    """At H = 0.02 s the explicit Jacobi X-T 'held' map is unstable (test_master_exact);
    iterated to 1e-12 every scheme follows the closed-form fixed point and the monolithic
    Newmark run to 1e-9, within the stated mean passes per macro step (IQN-ILS without reuse:
    at most n + 2 on this linear problem of n <= 3 unknowns; with reuse about 2)."""
    upper, lower = split(coupling)
    acc = make_acceleration(acceleration, 0.5, reuse)
    master = Master([upper, lower], scheme, feedthrough, max_iterations=100, tolerance=1e-12,
                    acceleration=acc)
    z, _ = start(master, coupling)
    M = converged_matrix(scheme_matrix(scheme, coupling, feedthrough))
    assert max(abs(np.linalg.eigvals(scheme_matrix("jacobi", "X-T", "held")))) > 1
    assert max(abs(np.linalg.eigvals(M))) <= 1 + 1e-12  # Newmark: unconditionally stable
    n = 40
    mono, _ = monolithic_newmark(n)
    passes = []
    for i in range(n):
        rep = master.step(H)
        passes.append(rep.iterations)
        assert rep.residual <= 1e-12
        z = M @ z
        got = [upper.integ.x[0], upper.integ.v[0], lower.integ.x[0], lower.integ.v[0]]
        scale = np.max(np.abs(mono), axis=0)
        assert np.allclose(got, z[[0, 1, 3, 4]], rtol=0, atol=1e-9 * scale.max())
        assert np.all(np.abs(np.array(got) - mono[i]) <= 1e-9 * scale)
    assert np.mean(passes) <= mean_passes, passes


def test_qr_filter_drops_nearly_dependent_reused_columns():
    """QR2 filter: a reused column within 0.1 % of the span of the kept ones goes, an
    independent one stays, this macro step's columns stay even when dependent."""
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(2, 6))
    near = 2 * a - b + 1e-3 * np.linalg.norm(a) * rng.normal(size=6) / np.sqrt(6)
    V = np.column_stack([a, b, near, rng.normal(size=6), a])
    assert qr_filter(V, 1e-2).tolist() == [0, 1, 3]
    assert qr_filter(V, 1e-5).tolist() == [0, 1, 2, 3]
    assert qr_filter(V, 1e-2, kept=5).tolist() == [0, 1, 2, 3, 4]


@pytest.mark.parametrize("m, kept, dependent", [(40, 3, False), (40, 3, True), (5, 2, False)])
def test_least_squares_in_the_filter_basis_equals_lstsq(m, kept, dependent):
    """IQN-ILS's least squares from the QR2 filter's factor (back substitution, or lstsq on R
    when a kept column is dependent or the columns outnumber the rows) equals numpy's lstsq on
    the kept columns themselves."""
    from railcosim.cosim.acceleration import _least_squares
    rng = np.random.default_rng(7)
    V = rng.normal(size=(m, 9))
    if dependent:  # this macro step's third column a combination of its first two: lstsq
        V[:, 2] = 0.5 * V[:, 0] - 2 * V[:, 1]
    b = rng.normal(size=m)
    keep, c = _least_squares(V, b, 1e-2, kept, 1e-10)
    assert np.flatnonzero(keep).tolist() == qr_filter(V, 1e-2, kept).tolist()
    ref = np.linalg.lstsq(V[:, keep], b, rcond=1e-10)[0]
    fit, fit_ref = V[:, keep] @ c, V[:, keep] @ ref
    assert np.allclose(fit, fit_ref, rtol=0, atol=1e-10 * np.linalg.norm(b))
    if not dependent and m > 9:  # full column rank: the coefficients themselves agree
        assert np.allclose(c, ref, rtol=1e-9, atol=1e-12)
