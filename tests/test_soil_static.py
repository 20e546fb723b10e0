"""Static verification of the soil kernel against half-space solutions (E = 155 MPa, nu = 0.25).

* Boussinesq point load: surface settlement w(r) = P (1 - nu^2) / (pi E r).
* Smooth rigid circular footing of radius a: w = P (1 - nu^2) / (2 a E).

Hemisphere R = 20 m with the weak boundary springs (a_N = 2, a_T = 1), symmetry plane y = 0
(the half model carries P / 2).  Measured errors: point load P2 < 1 % at r = 1, 2, 4 m
(P1 about 6 %); footing P1 -15 % (a/h = 5) and -11 % (a/h = 10), P2 -3 % (a/h = 5),
-1.6 % (a/h = 10).
"""
import numpy as np
import pytest

from railcosim.integrate.hht import factorize
from railcosim.model.soil import SOIL_PRESETS, Footprint, build_model, hemisphere_mesh
from railcosim.model.soil.boundary import basis_dofs

pytestmark = pytest.mark.usefixtures("mkl_one_thread")  # conftest.py

PARAMS = SOIL_PRESETS["medium"].with_(radius=20.0, rayleigh_beta=0.0)
NU, E = PARAMS.poisson_ratio, PARAMS.young_modulus


def point_load_settlement(order, h_near, h_far, growth, r):
    params = PARAMS.with_(element_order=order)
    mesh = hemisphere_mesh(params.radius, h_far, h_near, growth, (0.0, 0.0, 0.0),
                           symmetry=True, points=[(0.0, 0.0)])
    model = build_model(params, [], mesh)
    b = model.basis
    doflocs, comp = basis_dofs(b)
    load = np.flatnonzero((comp == 2) & (np.linalg.norm(doflocs, axis=0) < 1e-9))
    assert load.size == 1
    f_full = np.zeros(b.N)
    f_full[load] = -0.5  # P = 1 N downward, half on the symmetric half model
    q = factorize(model.K)(model.T.T @ f_full)
    P = model.probe_matrix(np.c_[r / np.sqrt(2), r / np.sqrt(2)])
    return -(P @ q)


@pytest.mark.parametrize("order, h_near, h_far, growth, tol",
                         [(1, 0.1, 3.0, 0.25, 0.08), (2, 0.2, 4.0, 0.3, 0.02)])
def test_boussinesq_point_load(order, h_near, h_far, growth, tol):
    r = np.array([1.0, 2.0, 4.0])
    w = point_load_settlement(order, h_near, h_far, growth, r)
    w_exact = (1 - NU ** 2) / (np.pi * E * r)
    np.testing.assert_allclose(w, w_exact, rtol=tol)


def rigid_disk_settlement(order, a, h_near, h_far, growth):
    params = PARAMS.with_(element_order=order)
    footprints = [Footprint(-a, a, -a, a, disk=True)]
    mesh = hemisphere_mesh(params.radius, h_far, h_near, growth, (-a, a, a), footprints, True)
    model = build_model(params, footprints, mesh)
    f = np.zeros(model.n_dofs)
    f[model.footing] = -0.5
    return -factorize(model.K)(f)[model.footing[0]]


@pytest.mark.parametrize("order, h_coarse, h_fine, tol",
                         [(1, 0.1, 0.05, 0.13), (2, 0.1, 0.05, 0.02)])
def test_rigid_circular_footing(order, h_coarse, h_fine, tol):
    a = 0.5
    exact = (1 - NU ** 2) / (2 * a * E)
    h_far, growth = (3.0, 0.25) if order == 1 else (4.0, 0.3)
    coarse = rigid_disk_settlement(order, a, h_coarse, h_far, growth)
    fine = rigid_disk_settlement(order, a, h_fine, h_far, growth)
    assert abs(fine / exact - 1) < tol
    assert abs(fine - exact) < abs(coarse - exact)  # converges under refinement
