"""Tests of railcosim.verification.analytic against independent computations.

Every reference below is computed here from a different formula, a limit,
an integral identity or a separate numerical method -- never copied from
the output of the function under test.
"""

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.integrate import quad
from scipy.optimize import minimize_scalar
from scipy.sparse.linalg import spsolve
from scipy.special import j0

from railcosim.verification.analytic import (
    boussinesq_surface,
    critical_speed,
    lamb_vertical_step,
    moving_load_steady_state,
    newmark_amplification,
    pekeris_vertical_step,
    rigid_circular_footing,
    spectral_radius,
    wave_speeds,
    winkler_point_load,
    winkler_point_moment,
)

# UIC60-like rail on a soft bed
EI, M, K, P = 6.4e6, 300.0, 5.0e7, 1.0e5
BETA = (K / (4 * EI)) ** 0.25
VCR = critical_speed(EI, M, K)


# ----------------------------------------------------------------- Winkler
def test_winkler_equilibrium_and_beam_equation():
    w = lambda x: winkler_point_load(x, P, EI, K)
    # global equilibrium: the foundation carries the whole load
    total = 2 * quad(lambda x: K * w(x), 0, 60 / BETA, limit=200)[0]
    assert total == pytest.approx(P, rel=1e-10)
    # M = -EI w'' and M'' = -EI w'''' = k w (beam equation for x != 0)
    x, h = np.linspace(0.05, 8.0, 60), 1e-4
    w2 = (w(x + h) - 2 * w(x) + w(x - h)) / h**2
    Mx = winkler_point_moment(x, P, EI, K)
    assert np.allclose(Mx, -EI * w2, rtol=0, atol=2e-6 * P / BETA)
    m2 = (winkler_point_moment(x + h, P, EI, K) - 2 * Mx
          + winkler_point_moment(x - h, P, EI, K)) / h**2
    assert np.allclose(m2, K * w(x), rtol=0, atol=2e-5 * P * BETA)
    # shear force jump P at the load: V(0+) = M'(0+) = -P/2
    v0 = (winkler_point_moment(h, P, EI, K) - winkler_point_moment(0.0, P, EI, K)) / h
    assert v0 == pytest.approx(-P / 2, rel=1e-3)


# ------------------------------------------------------------ moving load
def fryba_undamped(xi, alpha):
    """Frýba's closed form, c = 0, alpha = v/v_cr < 1 (derived independently)."""
    a, b = np.sqrt(1 - alpha**2), np.sqrt(1 + alpha**2)
    s = BETA * np.abs(xi)
    return P * BETA / (2 * K * a) * np.exp(-a * s) * (np.cos(b * s) + a / b * np.sin(b * s))


def test_moving_load_quasi_static_limit():
    x = np.linspace(-15, 15, 301)
    for c in (0.0, 2e5):  # damping lag c v / k = 1.4e-12 m here
        w = moving_load_steady_state(x, P, 1e-10 * VCR, EI, M, K, c=c)
        assert np.allclose(w, winkler_point_load(x, P, EI, K), rtol=0,
                           atol=1e-9 * P * BETA / K)


@pytest.mark.parametrize("alpha", [0.3, 0.7, 0.95])
def test_moving_load_undamped_subcritical_closed_form(alpha):
    x = np.linspace(-20, 20, 401)
    w = moving_load_steady_state(x, P, alpha * VCR, EI, M, K)
    assert np.allclose(w, fryba_undamped(x, alpha), rtol=0, atol=1e-10 * P * BETA / K)
    assert np.allclose(w, w[::-1], rtol=0, atol=1e-12 * P * BETA / K)  # symmetric
    amp = w.max() / winkler_point_load(0.0, P, EI, K)
    assert amp == pytest.approx(1 / np.sqrt(1 - alpha**2), rel=1e-10)


def test_critical_speed_is_minimum_phase_speed():
    vph = lambda kap: np.sqrt((EI * kap**4 + K) / (M * kap**2))
    res = minimize_scalar(vph, bounds=(0.1 * BETA, 10 * BETA), method="bounded",
                          options={"xatol": 1e-10})
    assert res.fun == pytest.approx(VCR, rel=1e-8)
    with pytest.raises(ValueError):
        moving_load_steady_state(0.0, P, VCR, EI, M, K)


@pytest.mark.parametrize("alpha,c", [(0.5, 3e5), (1.0, 3e5), (1.6, 1e6)])
def test_moving_load_damped_integral_identities(alpha, c):
    """Integrating the moving-frame ODE: k∫w = P and k∫ξw = -c v ∫w."""
    v = alpha * VCR
    w = lambda x: moving_load_steady_state(x, P, v, EI, M, K, c)
    L = 400 / BETA
    f0 = lambda fn: quad(fn, -L, 0, limit=800)[0] + quad(fn, 0, L, limit=800)[0]
    area = f0(w)
    first = f0(lambda x: x * w(x))
    assert K * area == pytest.approx(P, rel=1e-6)
    assert first == pytest.approx(-c * v * P / K**2, rel=1e-5)
    assert first < 0  # damping makes the deflection lag behind the load


@pytest.mark.parametrize("alpha,c", [(0.8, 2e5), (1.3, 5e5)])
def test_moving_load_matches_finite_differences(alpha, c):
    """Solve EI w'''' + m v² w'' - c v w' + k w = P δ(ξ) by central differences."""
    v = alpha * VCR
    h, L = 0.01, 60.0
    x = np.arange(-L, L + h / 2, h)
    n = x.size
    e = np.ones(n)
    d4 = sp.diags([e, -4 * e, 6 * e, -4 * e, e], [-2, -1, 0, 1, 2], (n, n)) / h**4
    d2 = sp.diags([e, -2 * e, e], [-1, 0, 1], (n, n)) / h**2
    d1 = sp.diags([-e, e], [-1, 1], (n, n)) / (2 * h)
    A = (EI * d4 + M * v**2 * d2 - c * v * d1 + K * sp.identity(n)).tocsc()
    rhs = np.zeros(n)
    rhs[n // 2] = P / h
    w_fd = spsolve(A, rhs)
    sel = np.abs(x) < 15
    w = moving_load_steady_state(x[sel], P, v, EI, M, K, c)
    assert np.max(np.abs(w - w_fd[sel])) < 2e-4 * np.max(np.abs(w))


def test_moving_load_undamped_supercritical_is_vanishing_damping_limit():
    x = np.linspace(-10, 10, 201)
    v = 1.4 * VCR
    w0 = moving_load_steady_state(x, P, v, EI, M, K, c=0.0)
    w_eps = moving_load_steady_state(x, P, v, EI, M, K, c=1.0)
    assert np.max(np.abs(w0 - w_eps)) < 1e-4 * np.max(np.abs(w0))


# ----------------------------------------------------------- elastostatics
E_S, NU_S = 80e6, 0.3


def test_rigid_footing_from_boussinesq_superposition():
    """Boussinesq kernel * rigid-punch pressure gives a uniform settlement."""
    a = 1.5
    w_ref = rigid_circular_footing(P, a, E_S, NU_S)
    # s w_B(s): the 1/s kernel times the polar area element (finite at s = 0)
    sw = lambda s: boussinesq_surface(max(s, 1e-300), 1.0, E_S, NU_S) * max(s, 1e-300)
    # centre: ∫ p(r) w_B(r) 2πr dr; weight (a - r)^(-1/2) taken by QAWS
    wc = quad(lambda r: sw(r) * 2 * np.pi * P / (2 * np.pi * a * np.sqrt(a + r)),
              0, a, weight="alg", wvar=(0, -0.5))[0]
    assert wc == pytest.approx(w_ref, rel=1e-10)
    # off-centre points, polar coordinates (s, φ) centred on the point:
    # a² - r'² = (s₊ - s)(s - s₋), s± = -ρ cos φ ± √(a² - ρ² sin² φ)
    for rho in (0.3 * a, 0.8 * a):
        def inner(phi, rho=rho):
            root = np.sqrt(a**2 - rho**2 * np.sin(phi) ** 2)
            sp_, sm = -rho * np.cos(phi) + root, -rho * np.cos(phi) - root
            g = lambda s: sw(s) * P / (2 * np.pi * a * np.sqrt(s - sm))
            return quad(g, 0, sp_, weight="alg", wvar=(0, -0.5))[0]
        w = quad(inner, 0, 2 * np.pi, limit=200, epsabs=0, epsrel=1e-10)[0]
        assert w == pytest.approx(w_ref, rel=1e-8)


def test_boussinesq_uniform_disk_centre():
    """Centre settlement of a uniform pressure q on a disc: 2 q a (1-ν²)/E."""
    a, q = 0.8, 2e5
    w = quad(lambda r: boussinesq_surface(r, q, E_S, NU_S) * 2 * np.pi * r, 0, a)[0]
    assert w == pytest.approx(2 * q * a * (1 - NU_S**2) / E_S, rel=1e-12)


# ---------------------------------------------------------- Lamb / Pekeris
def rayleigh_x(nu):
    """(c_R/c_s)² from the standard cubic x³-8x²+(24-16η²)x-16(1-η²)=0."""
    e2 = (1 - 2 * nu) / (2 * (1 - nu))
    x = np.roots([1, -8, 24 - 16 * e2, -16 * (1 - e2)])
    x = x[(abs(x.imag) < 1e-12) & (x.real > 0) & (x.real < 1)].real
    assert x.size == 1
    return x[0]


def test_wave_speeds():
    """Against hand values: E = 2.6e8 Pa, rho = 2000 kg/m^3, nu = 0.3 -> G = 1e8 Pa,
    c_s = sqrt(5e4) m/s, c_p / c_s = sqrt(2 (1 - nu) / (1 - 2 nu)) = sqrt(3.5); c_R / c_s
    tabulated (Achenbach, Wave Propagation in Elastic Solids, Fig. 5.2: 0.9274 at nu = 0.3),
    exactly sqrt(2 - 2 / sqrt(3)) at nu = 0.25 (Pekeris); and the Rayleigh equation."""
    cp, cs, cR = wave_speeds(2.6e8, 0.3, 2000.0)
    assert cs == pytest.approx(223.60680, rel=1e-7)
    assert cp / cs == pytest.approx(1.8708287, rel=1e-7)
    assert cR / cs == pytest.approx(0.9274, abs=1e-4)
    assert np.sqrt(rayleigh_x(0.25)) == pytest.approx(np.sqrt(2 - 2 / np.sqrt(3)), rel=1e-12)
    for nu in (0.0, 0.2, 0.35, 0.49):
        x, k2 = rayleigh_x(nu), 2 * (1 - nu) / (1 - 2 * nu)  # x = (c_R / c_s)^2, k2 = (c_p/c_s)^2
        assert 0 < x < 1
        assert x**3 - 8 * x**2 + (24 - 16 / k2) * x - 16 * (1 - 1 / k2) == pytest.approx(
            0, abs=1e-10)
        # Viktorov's approximation c_R / c_s = (0.862 + 1.14 nu) / (1 + nu), within 1.5 %
        assert np.sqrt(x) == pytest.approx((0.862 + 1.14 * nu) / (1 + nu), rel=1.5e-2)
    assert np.sqrt(rayleigh_x(0.0)) == pytest.approx(0.8740, abs=1e-4)  # tabulated, nu = 0


def test_pekeris_equals_general_nu_closed_form():
    E, rho, r = 1e8, 2000.0, 7.0
    cs = np.sqrt(E / 2.5 / rho)  # G = E / (2 (1 + nu)), nu = 0.25
    cR = cs * np.sqrt(2 - 2 / np.sqrt(3))
    t = np.linspace(0, 3 * r / cs, 3001)
    t = t[np.abs(t - r / cR) > 1e-6 * r / cs]
    wp = pekeris_vertical_step(t, r, P, E, rho)
    wl = lamb_vertical_step(t, r, P, E, 0.25, rho)
    assert np.allclose(wl, wp, rtol=1e-10, atol=1e-12 * P / (E * r))


@pytest.mark.parametrize("nu", [0.0, 0.15, 0.25, 0.3, 0.45])
def test_lamb_arrivals_and_static_limit(nu):
    E, rho, r = 1e8, 2000.0, 5.0
    cp, cs, cR = wave_speeds(E, nu, rho)  # checked in test_wave_speeds
    tp, ts, tR = r / cp, r / cs, r / cR
    fn = pekeris_vertical_step if nu == 0.25 else (
        lambda t, r, P, E, rho: lamb_vertical_step(t, r, P, E, nu, rho))
    w = lambda t: fn(np.asarray(t, float), r, P, E, rho)
    w_static = P * (1 - nu**2) / (np.pi * E * r)
    # nothing before the P wave, motion right after it
    assert np.all(w(np.linspace(0, tp * (1 - 1e-9), 50)) == 0)
    assert abs(w(tp * (1 + 5e-2))) > 1e-4 * w_static
    # Boussinesq value exactly, once the Rayleigh wave has passed
    t_late = tR * np.array([1 + 1e-6, 1.01, 2, 10, 1e4])
    assert np.allclose(w(t_late), w_static, rtol=1e-10)
    assert np.allclose(w(t_late), boussinesq_surface(r, P, E, nu), rtol=1e-10)
    # Rayleigh singularity ∝ (t_R - t)^(-1/2), upward, at the independent t_R
    w1, w2 = w(tR * (1 - 1e-5)), w(tR * (1 - 1e-7))
    assert w2 < -10 * w_static
    assert w2 / w1 == pytest.approx(10.0, rel=2e-2)
    # S arrival: kink (jump of the slope) at t_s
    h = 1e-6 * ts
    left = (w(ts - h) - w(ts - 2 * h)) / h
    right = (w(ts + 2 * h) - w(ts + h)) / h
    assert abs(right - left) > 1e-2 * w_static / ts


@pytest.mark.parametrize("nu", [0.1, 0.3, 0.42])
def test_lamb_matches_theta_integral_before_rayleigh(nu):
    """Direct quadrature of the Mooney/Verruijt integral (no pole, τ < γ)."""
    e2 = (1 - 2 * nu) / (2 * (1 - nu))
    gam = 1 / np.sqrt(rayleigh_x(nu))
    Q = lambda u: 1 - 8 * u + 8 * (3 - 2 * e2) * u**2 - 16 * (1 - e2) * u**3

    def wbar(tau):
        u1 = lambda th: e2 + (tau**2 - e2) * np.sin(th) ** 2
        tot = quad(lambda th: (1 - 2 * u1(th)) ** 2 * (u1(th) - e2) / Q(u1(th)),
                   0, np.pi / 2, epsabs=0, epsrel=1e-12)[0]
        if tau > 1:
            u2 = lambda th: 1 + (tau**2 - 1) * np.sin(th) ** 2
            tot += quad(lambda th: 4 * u2(th) * (u2(th) - e2) * (u2(th) - 1) / Q(u2(th)),
                        0, np.pi / 2, epsabs=0, epsrel=1e-12)[0]
        return -tot / np.pi**2

    G, rho, r = 1.0, 1.0, 1.0  # c_s = 1 so t = τ
    taus = np.concatenate([np.linspace(np.sqrt(e2) * 1.001, 0.999, 7),
                           np.linspace(1.001, gam * 0.999, 7)])
    ref = np.array([wbar(t) for t in taus]) * P / (G * r)
    got = lamb_vertical_step(taus, r, P, 2 * (1 + nu) * G, nu, rho)
    assert np.allclose(got, ref, rtol=1e-9, atol=1e-12 * P)


@pytest.mark.parametrize("nu", [0.1, 0.25, 0.4])
def test_lamb_laplace_transform_against_hankel_solution(nu):
    """Laplace transform of w(t) vs the transform-domain solution.

    Independent derivation (potentials, Hankel transform, k = s p), G = c_s = r = 1:
    W(s) = 1/(2π) ∫_0^∞ p √(p²+η²) J0(s p) / R(p) dp,
    R = (2p²+1)² - 4p²√(p²+η²)√(p²+1). The integrand tends to C = 1/(2(1-η²)),
    whose part C/s is added analytically.
    """
    e2 = (1 - 2 * nu) / (2 * (1 - nu))
    C = 1 / (2 * (1 - e2))
    xg, wg = np.polynomial.legendre.leggauss(16)
    edges = np.linspace(0, 600, 4001)
    mid, hw = (edges[1:] + edges[:-1]) / 2, (edges[1:] - edges[:-1]) / 2
    p = (mid[:, None] + hw[:, None] * xg).ravel()
    wq = (hw[:, None] * wg).ravel()
    ea, eb = np.sqrt(p**2 + e2), np.sqrt(p**2 + 1)
    f = p * ea / ((2 * p**2 + 1) ** 2 - 4 * p**2 * ea * eb) - C

    E, rho, r = 2 * (1 + nu), 1.0, 1.0
    tp, ts, tR = np.sqrt(e2), 1.0, 1 / np.sqrt(rayleigh_x(nu))
    w = lambda t: float(lamb_vertical_step(t, r, 1.0, E, nu, rho))
    w_static = (1 - nu) / (2 * np.pi)
    for s in (0.3, 1.0, 3.0):
        W_hankel = (C / s + np.sum(wq * f * j0(s * p))) / (2 * np.pi)
        W_time = (quad(lambda t, s=s: w(t) * np.exp(-s * t), tp, ts, limit=200)[0]
                  + quad(lambda t, s=s: w(t) * np.exp(-s * t), ts, tR, limit=200)[0]
                  + w_static * np.exp(-s * tR) / s)
        assert abs(W_time - W_hankel) < 1e-6 * w_static / s


# ------------------------------------------------------- Newmark / HHT-α
def direct_step(x, v, a, h, om, beta, gamma, alpha, xi):
    """One HHT-α step in the usual predictor/effective-mass form."""
    xp = x + h * v + h**2 * (0.5 - beta) * a
    vp = v + h * (1 - gamma) * a
    c, k = 2 * xi * om, om**2
    meff = 1 + (1 + alpha) * (c * gamma * h + k * beta * h**2)
    an = (-(1 + alpha) * (c * vp + k * xp) + alpha * (c * v + k * x)) / meff
    return xp + beta * h**2 * an, vp + gamma * h * an, an


@pytest.mark.parametrize("beta,gamma,alpha,xi", [
    (0.25, 0.5, 0.0, 0.0), (0.3025, 0.6, 0.0, 0.1), (0.0, 0.5, 0.0, 0.02),
    ((1.1**2) / 4, 0.6, -0.1, 0.05)])
def test_amplification_matrix_reproduces_direct_step(beta, gamma, alpha, xi):
    rng = np.random.default_rng(1)
    h, om = 0.01, 37.0
    x, v = rng.normal(size=2)
    a = -(2 * xi * om * v + om**2 * x)  # consistent initial acceleration
    A = newmark_amplification(om * h, beta, gamma, alpha, xi)
    y = np.array([x, h * v, h**2 * a])
    for _ in range(5):
        x, v, a = direct_step(x, v, a, h, om, beta, gamma, alpha, xi)
        y = A @ y
        assert np.allclose(y, [x, h * v, h**2 * a], rtol=1e-12, atol=1e-14)


def test_trapezoidal_rule_is_non_dissipative():
    W = np.logspace(-3, 4, 200)
    assert np.allclose(spectral_radius(W, 0.25, 0.5), 1.0, atol=1e-12)


def test_central_difference_stability_limit():
    # β = 0, γ = 1/2: stable iff Ω ≤ 2
    assert np.allclose(spectral_radius(np.linspace(0.01, 1.999, 50), 0.0, 0.5), 1, atol=1e-12)
    assert np.all(spectral_radius(np.linspace(2.001, 10, 50), 0.0, 0.5) > 1 + 1e-3)


@pytest.mark.parametrize("alpha,tol", [(-0.05, 1e-6), (-0.1, 1e-6), (-0.2, 1e-6),
                                       (-1 / 3, 1e-4)])  # α = -1/3: triple root at ∞
def test_hht_asymptotic_spectral_radius_and_stability(alpha, tol):
    beta, gamma = (1 - alpha) ** 2 / 4, 0.5 - alpha
    rho_inf = (1 - abs(alpha)) / (1 + abs(alpha))
    assert rho_inf == pytest.approx((1 + alpha) / (1 - alpha), rel=1e-15)
    assert spectral_radius(1e7, beta, gamma, alpha) == pytest.approx(rho_inf, rel=tol)
    rho = spectral_radius(np.logspace(-3, 5, 300), beta, gamma, alpha)
    assert np.all(rho <= 1 + 1e-12)
    assert np.all(np.diff(rho) <= 1e-12)  # dissipation grows with Ω


@pytest.mark.parametrize("beta,gamma,alpha,order", [
    (0.25, 0.5, 0.0, 2), ((1.05**2) / 4, 0.55, -0.05, 2),
    ((1.3**2) / 4, 0.8, -0.3, 2), (0.3025, 0.6, 0.0, 1)])
def test_order_of_accuracy(beta, gamma, alpha, order):
    """Principal eigenvalue vs exp(zΩ): local error O(Ω^(order+1))."""
    xi = 0.05
    z = -xi + 1j * np.sqrt(1 - xi**2)

    def err(W):
        lam = np.linalg.eigvals(newmark_amplification(W, beta, gamma, alpha, xi))
        return np.min(np.abs(lam - np.exp(z * W)))

    ratio = err(0.02) / err(0.01)
    assert np.log2(ratio) == pytest.approx(order + 1, abs=0.05)
