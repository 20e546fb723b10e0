"""Explicit central differences: stable step of a small soil mesh vs eigenvalues (dense)."""
import numpy as np
import pytest
import scipy.linalg

from railcosim.errors import SubsystemDiverged
from railcosim.integrate.explicit import CentralDifference, stable_time_step
from railcosim.model.soil import SOIL_PRESETS, soil_model


@pytest.fixture(scope="module")
def model():
    params = SOIL_PRESETS["medium"].with_(radius=4.0, target_frequency=60.0,
                                          footing_width=0.5, size_growth=0.5)
    return soil_model(params, np.array([-0.6, 0.0, 0.6]))


def omega_max(model):
    """sqrt(lambda_max(M^-1 K)), dense: the largest eigenvalue of M^-1/2 K M^-1/2 (the lumped M
    is diagonal), only that one computed."""
    s = 1.0 / np.sqrt(model.m_lumped)
    A, n = s[:, None] * model.K.toarray() * s[None, :], model.n_dofs
    return np.sqrt(scipy.linalg.eigh(A, eigvals_only=True, subset_by_index=[n - 1, n - 1])[0])


def test_stable_step_matches_eigenvalue(model):
    assert 200 < model.n_dofs < 3000
    w = omega_max(model)
    dt = stable_time_step(model.m_lumped, 0 * model.C, model.K, safety=1.0)
    assert dt == pytest.approx(2 / w, rel=1e-3)
    beta = 4e-4  # Rayleigh damping: (2 / w) (sqrt(1 + xi^2) - xi), xi = beta w / 2
    xi = beta * w / 2
    dt = stable_time_step(model.m_lumped, 0 * model.C, model.K, rayleigh_beta=beta, safety=1.0)
    assert dt == pytest.approx(2 / w * (np.sqrt(1 + xi ** 2) - xi), rel=1e-3)


def run(model, factor, beta, steps=3000):
    m = model.m_lumped
    dt = factor * stable_time_step(m, 0 * model.C, model.K, rayleigh_beta=beta, safety=1.0)
    integ = CentralDifference(m, 0 * model.C, model.K, dt, rayleigh_beta=beta, limit=1e3)
    x0 = np.random.default_rng(0).standard_normal(model.n_dofs) * 1e-3
    integ.set_state(x0, 0 * x0, 0 * x0, 0 * x0, 0.0)
    integ.consistent_acceleration()
    for _ in range(steps):
        integ.step(0 * x0)
    return np.abs(integ.x).max()


@pytest.mark.parametrize("beta", [0.0, 4e-4])
def test_blow_up_above_bound_bounded_below(model, beta):
    with pytest.raises(SubsystemDiverged):
        run(model, 1.02, beta)
    assert run(model, 0.98, beta) < 1e-2


def test_default_step_uses_safety(model):
    integ = CentralDifference(model.m_lumped, model.C, model.K, rayleigh_beta=4e-4, safety=0.9)
    with_dashpots = stable_time_step(model.m_lumped, model.C, model.K, 4e-4, safety=1.0)
    assert integ.dt == pytest.approx(0.9 * with_dashpots, rel=1e-6)
