"""HHT-alpha on a single-DOF oscillator x'' + omega^2 x = 0."""
import numpy as np
import pytest
import scipy.sparse as sp

from railcosim.errors import SubsystemDiverged
from railcosim.integrate.hht import HHTAlpha

OMEGA = 2 * np.pi  # 1 Hz


def oscillator(dt, alpha=-0.05, c=0.0):
    one = sp.csr_matrix([[1.0]])
    return HHTAlpha(one, c * one, OMEGA ** 2 * one, dt, alpha=alpha)


def displacement_error(dt, t_end=1.0):
    """max |x - cos(omega t)| over [0, t_end] (the phase error, O(dt^2), dominates)."""
    integ = oscillator(dt)
    integ.set_state([1.0], [0.0], [-OMEGA ** 2], [0.0], 0.0)
    error = 0.0
    for _ in range(round(t_end / dt)):
        integ.step(np.zeros(1))
        error = max(error, abs(integ.x[0] - np.cos(OMEGA * integ.t)))
    return error


def test_default_parameters_are_the_papers():
    integ = oscillator(1e-3)
    assert (integ.alpha, integ.beta, integ.gamma) == pytest.approx((-0.05, 0.275625, 0.55))


def test_second_order_convergence():
    errors = np.array([displacement_error(dt) for dt in (0.01, 0.005, 0.0025, 0.00125)])
    ratios = errors[:-1] / errors[1:]
    np.testing.assert_allclose(ratios, 4.0, rtol=0.02)


def amplification_matrix(integ):
    """Columns: one step from the unit states (x, v, a) with zero load."""
    A = np.empty((3, 3))
    for j, e in enumerate(np.eye(3)):
        integ.set_state(e[:1], e[1:2], e[2:], [0.0], 0.0)
        integ.step(np.zeros(1))
        A[:, j] = [integ.x[0], integ.v[0], integ.a[0]]
    return A


@pytest.mark.parametrize("alpha", [-0.05, -0.1, -0.3])
def test_spectral_radius_at_infinity(alpha):
    rho = np.abs(np.linalg.eigvals(amplification_matrix(oscillator(1e4 / OMEGA, alpha)))).max()
    assert rho == pytest.approx((1 - abs(alpha)) / (1 + abs(alpha)), abs=1e-3)


def test_spectral_radius_low_frequency_is_nearly_one():
    rho = np.abs(np.linalg.eigvals(amplification_matrix(oscillator(1e-3)))).max()
    assert 1 - 1e-6 < rho <= 1.0


def test_damped_free_decay():
    """x'' + 2 xi omega x' + omega^2 x = 0: logarithmic decrement within 1 %."""
    xi = 0.05
    integ = oscillator(1e-3, c=2 * xi * OMEGA)
    integ.set_state([1.0], [0.0], [-OMEGA ** 2], [0.0], 0.0)
    for _ in range(2000):
        integ.step(np.zeros(1))
    wd = OMEGA * np.sqrt(1 - xi ** 2)
    exact = np.exp(-xi * OMEGA * 2.0) * (np.cos(wd * 2.0) + xi * OMEGA / wd * np.sin(wd * 2.0))
    assert integ.x[0] == pytest.approx(exact, rel=1e-2)


def test_divergence_is_reported():
    integ = oscillator(1e-3)
    integ.limit = 1.0
    integ.set_state([0.0], [0.0], [0.0], [0.0], 0.0)
    with pytest.raises(SubsystemDiverged):
        integ.step(np.array([1e12]))
    integ.set_state([0.0], [0.0], [0.0], [0.0], 0.0)
    with pytest.raises(SubsystemDiverged):
        integ.step(np.array([np.nan]))


def test_factorize_without_pardiso(monkeypatch):
    """Where pypardiso is missing (no MKL wheels, e.g. Apple silicon) SuperLU solves the same
    system, and the back-end says so."""
    import sys

    from railcosim.integrate import hht
    rng = np.random.default_rng(1)
    B = sp.random(60, 60, density=0.1, random_state=rng)
    A = (B @ B.T + 60 * sp.identity(60)).tocsr()
    b = rng.standard_normal(60)
    expected = hht.factorize(A)(b)
    monkeypatch.setitem(sys.modules, "pypardiso", None)  # import fails
    monkeypatch.setitem(sys.modules, "pypardiso.pardiso_wrapper", None)
    monkeypatch.setitem(sys.modules, "sksparse", None)
    monkeypatch.setitem(sys.modules, "sksparse.cholmod", None)
    assert hht.sparse_backend() == "SuperLU (scipy)"
    np.testing.assert_allclose(hht.factorize(A)(b), expected, rtol=1e-10)
    np.testing.assert_allclose(A @ hht.factorize(A)(b), b, rtol=1e-10)


def test_background_factorisation():
    """Factorised in a background thread: the same steps; a failed factorisation raises at the
    first step."""
    one = sp.csr_matrix([[1.0]])
    ahead = HHTAlpha(one, 0 * one, OMEGA ** 2 * one, 1e-3, background=True)
    now = oscillator(1e-3)
    for integ in (ahead, now):
        integ.set_state([1.0], [0.0], [-OMEGA ** 2], [0.0], 0.0)
        for _ in range(10):
            integ.step(np.zeros(1))
    np.testing.assert_allclose(ahead.x, now.x, rtol=1e-14)
    broken = HHTAlpha(one, 0 * one, OMEGA ** 2 * one, 1e-3, background=True)
    broken.solve = type(broken.solve)(lambda: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        broken.step(np.zeros(1))
