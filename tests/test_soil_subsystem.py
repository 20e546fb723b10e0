"""SoilSubsystem: interface, static start, symmetry / load factor, state, snapshots."""
import os

import meshio
import numpy as np
import pytest

from railcosim.cosim.soil import SoilSubsystem
from railcosim.errors import SubsystemDiverged
from railcosim.io.vtu import SurfaceSeries
from railcosim.model.soil import SOIL_PRESETS, SoilParams, default_probes, soil_model

SLEEPERS = (np.arange(5) - 2) * 0.6
PARAMS = SOIL_PRESETS["stiff"].with_(radius=6.0, target_frequency=60.0, size_growth=0.3)
PROBES = [("centre", 0.0, 0.0), ("side", 0.0, 3.0)]


@pytest.fixture(scope="module")
def model():
    return soil_model(PARAMS, SLEEPERS)


def make(model, **kw):
    soil = SoilSubsystem(PARAMS, SLEEPERS, probes=PROBES, model=model, **kw)
    soil.initialize(0.0, {"ballast_force": np.full(5, 20e3)})
    return soil


@pytest.mark.parametrize("field, value, words", [
    ("young_modulus", -1.0, "young_modulus"), ("poisson_ratio", 0.5, "[0, 0.5)"),
    ("element_order", 3, "element_order"), ("rayleigh_beta", -1e-4, "rayleigh_beta"),
    ("radius", 1.0, "smaller than radius")])
def test_params_validation(field, value, words):
    with pytest.raises(ValueError, match=words.replace("[", r"\[").replace(")", r"\)")):
        SOIL_PRESETS["soft"].with_(**{field: value})


def test_presets():
    """Each shipped soil case states E in its title: the preset it names must have that E;
    the derived speeds follow from E, nu and rho; a full model carries both rails."""
    import re

    from railcosim.io.case import load_case, shipped_cases
    soil_cases = [(n, t) for n, t in shipped_cases() if re.search(r"_(soft|medium|stiff)_", n)]
    assert len([n for n, _ in soil_cases if n.startswith("paper/")]) == 18
    for name, title in soil_cases:
        e_title = float(re.search(r"E = (\d+) MPa", title).group(1)) * 1e6
        f = load_case(name).foundation
        assert f.young_modulus is None and SOIL_PRESETS[f.soil].young_modulus == e_title, name
    moduli = [SOIL_PRESETS[k].young_modulus for k in ("soft", "medium", "stiff")]
    assert moduli == sorted(moduli)
    for p in SOIL_PRESETS.values():
        G = p.young_modulus / (2 * (1 + p.poisson_ratio))
        assert p.shear_wave_speed == pytest.approx(np.sqrt(G / p.density), rel=1e-12)
    assert SoilParams(1e8, symmetry=False).load_factor == 2 * SoilParams(1e8).load_factor


def test_static_start_stays_at_rest(model):
    soil = make(model)
    w0 = soil.get_outputs()["footing_displacement"]
    assert np.all(w0 > 0)  # downward under downward forces
    for k in range(5):
        soil.do_step(k * 1e-3, 1e-3)
    out = soil.get_outputs()
    np.testing.assert_allclose(out["footing_displacement"], w0, rtol=1e-9)
    assert np.abs(out["footing_velocity"]).max() < 1e-9 * w0.max() / 1e-3


def test_static_start_factorises_once(model, monkeypatch):
    """The co-simulation start calls initialize once per fixed-point iteration: one factor for
    the model's static response, none for a second subsystem on the same model; the response
    equals a direct solve of (K + K_b) q = f."""
    import dataclasses

    import scipy.sparse.linalg as spla

    import railcosim.cosim.soil as module

    calls = []
    real = module.factorize
    monkeypatch.setattr(module, "factorize", lambda A, *a: calls.append(A.shape) or real(A, *a))
    fresh = dataclasses.replace(model, static=None)
    soil = make(fresh)
    w = [soil.get_outputs()["footing_displacement"].copy()]
    forces = np.array([40e3, 30e3, 50e3, 20e3, 10e3])
    soil.initialize(0.0, {"ballast_force": forces})
    w.append(soil.get_outputs()["footing_displacement"])
    make(fresh)
    assert len(calls) == 1
    np.testing.assert_allclose(make(fresh).get_outputs()["footing_displacement"], w[0],
                               rtol=1e-12)
    f = np.zeros(model.n_dofs)
    f[model.footing] = -PARAMS.load_factor * forces
    q = spla.spsolve(model.K.tocsc(), f)
    np.testing.assert_allclose(-q[model.footing], w[1], rtol=1e-8)
    np.testing.assert_allclose(soil.save_state()[1:1 + model.n_dofs], q, rtol=1e-8,
                               atol=1e-8 * np.abs(q).max())


def test_probes(model):
    soil = make(model)
    coords = {c.name: c for c in soil.recording().coordinates}
    assert coords["probe"].values.tolist() == ["centre", "side"]
    assert coords["probe_x"].dim == coords["probe_y"].dim == "probe"
    assert coords["probe_y"].values.tolist() == [p[2] for p in PROBES]
    w = soil.record()["soil_displacement"]
    assert w[0] == pytest.approx(soil.get_outputs()["footing_displacement"][2])
    assert 0 < w[1] < w[0]
    names = [p[0] for p in default_probes((np.arange(81) - 40) * 0.6)]
    assert names == ["sleeper20", "lateral5m", "lateral10m", "lateral20m"]


def test_symmetry_matches_full_model():
    """Half sleeper carrying F (symmetry) == whole sleeper carrying 2 F, within 3 %."""
    out = {}
    for symmetry in (True, False):
        params = PARAMS.with_(symmetry=symmetry)
        soil = SoilSubsystem(params, [0.0], probes=[("side", 0.0, -2.0)])
        soil.initialize(0.0, {"ballast_force": np.array([50e3])})
        out[symmetry] = (soil.get_outputs()["footing_displacement"][0],
                         soil.record()["soil_displacement"][0])
    np.testing.assert_allclose(out[True], out[False], rtol=0.03)


def test_save_restore_and_micro_steps(model):
    soil = make(model, dt=4e-4)  # does not divide H = 1e-3 -> 3 steps of H / 3
    soil.set_inputs({"ballast_force": np.full(5, 60e3)}, {"ballast_force": np.full(5, 1e6)})
    state = soil.save_state()
    assert soil.do_step(0.0, 1e-3).micro_steps == 3
    first = soil.get_outputs()
    soil.do_step(1e-3, 1e-3)
    soil.restore_state(state)
    soil.do_step(0.0, 1e-3)
    again = soil.get_outputs()
    for key in first:  # to roundoff: MKL's threaded substitution is not bitwise reproducible
        np.testing.assert_allclose(first[key], again[key], rtol=1e-12, atol=0)
    assert np.all(first["footing_velocity"] > 0)


def test_explicit_matches_hht(model):
    """Step force response at the centre footing after 20 ms: HHT (H = 0.1 ms) vs explicit, 1 %."""
    result = []
    for method in ("hht", "explicit"):
        soil = make(model, method=method)
        soil.set_inputs({"ballast_force": np.full(5, 20e3) + np.array([0, 0, 50e3, 0, 0])})
        for k in range(200):
            soil.do_step(k * 1e-4, 1e-4)
        result.append(soil.get_outputs()["footing_displacement"][2])
    assert result[1] == pytest.approx(result[0], rel=0.01)


def test_divergence_is_reported(model):
    soil = make(model)
    soil.set_inputs({"ballast_force": np.full(5, np.nan)})
    with pytest.raises(SubsystemDiverged):
        soil.do_step(0.0, 1e-3)


def test_surface_snapshots(model, tmp_path):
    soil = make(model, snapshot_times=[0.0015, 0.003], snapshots=SurfaceSeries(str(tmp_path)))
    for k in range(4):
        soil.do_step(k * 1e-3, 1e-3)
    files = sorted(os.listdir(tmp_path))
    assert files == ["surface.pvd", "surface_0000.vtu", "surface_0001.vtu"]
    snap = meshio.read(tmp_path / "surface_0000.vtu")
    assert np.allclose(snap.points[:, 2], 0.0)
    u = snap.point_data["displacement"]
    assert u.shape == (len(snap.points), 3) and u[:, 2].min() < 0


@pytest.mark.parametrize("order", [1, 2])
def test_lumped_mass_positive_and_total(model, order):
    from railcosim.model.soil.assembly import elastic_basis, lumped_mass, mass_matrix

    basis = elastic_basis(model.basis.mesh, order)
    m = lumped_mass(mass_matrix(basis, PARAMS))
    volume = basis.dx.sum()
    assert np.all(m > 0)  # HRZ: positive also for P2, where row sums are not
    assert m.sum() == pytest.approx(3 * PARAMS.density * volume, rel=1e-10)
    assert volume == pytest.approx(np.pi * PARAMS.radius ** 3 / 3, rel=0.05)  # quarter ball


def test_meshing_keeps_the_openmp_thread_count():
    """gmsh sets the process-wide OpenMP thread count to 1 when meshing; MKL (PARDISO, sparse
    products) must keep its threads afterwards."""
    from railcosim.model.soil.mesh import _openmp_runtimes

    pytest.importorskip("pypardiso")
    from pypardiso.pardiso_wrapper import PyPardisoSolver

    mkl = PyPardisoSolver().libmkl
    before = mkl.MKL_Get_Max_Threads(), [lib.omp_get_max_threads() for lib in _openmp_runtimes()]
    soil_model(PARAMS, SLEEPERS)
    after = mkl.MKL_Get_Max_Threads(), [lib.omp_get_max_threads() for lib in _openmp_runtimes()]
    assert after == before


@pytest.mark.parametrize("order", [1, 2])
def test_estimated_dofs_match_the_mesh(model, order):
    """The estimate made before meshing (case validation, ``railcosim check``) within 25 %."""
    from railcosim.model.soil import estimated_dofs

    params = PARAMS.with_(element_order=order)
    actual = model.n_dofs if order == 1 else soil_model(params, SLEEPERS).n_dofs
    assert estimated_dofs(params, SLEEPERS) == pytest.approx(actual, rel=0.25)


def test_closed_form_p1_matrices_equal_quadrature():
    """The closed-form P1 stiffness and mass equal scikit-fem's quadrature on a distorted mesh."""
    from skfem import BilinearForm, CellBasis, MeshTet1, asm
    from skfem.helpers import ddot, dot, sym_grad, trace

    from railcosim.model.soil.assembly import elastic_basis, mass_matrix, stiffness_matrix
    mesh = MeshTet1().refined(2)
    rng = np.random.default_rng(3)
    interior = np.all((mesh.p > 1e-9) & (mesh.p < 1 - 1e-9), axis=0)
    p = mesh.p * np.array([[3.0], [2.0], [1.5]])
    p[:, interior] += 0.05 * rng.standard_normal((3, interior.sum()))
    mesh = MeshTet1(p, mesh.t)
    params = SOIL_PRESETS["soft"]
    basis = elastic_basis(mesh, 1)
    lam, mu, rho = params.lame_lambda, params.shear_modulus, params.density

    @BilinearForm
    def elasticity(u, v, w):
        return lam * trace(sym_grad(u)) * trace(sym_grad(v)) + 2 * mu * ddot(sym_grad(u),
                                                                              sym_grad(v))

    @BilinearForm
    def mass(u, v, w):
        return rho * dot(u, v)

    K0 = asm(elasticity, CellBasis(mesh, basis.elem, intorder=0))
    M0 = asm(mass, CellBasis(mesh, basis.elem, intorder=2))
    for A, A0 in ((stiffness_matrix(basis, params), K0), (mass_matrix(basis, params), M0)):
        assert abs(A - A0).max() <= 1e-12 * abs(A0).max()


@pytest.mark.parametrize("order", [1, 2])
def test_probe_matrix_equals_the_basis_probes(model, order):
    """The probe matrix, made without the whole basis, is scikit-fem's ``probes`` (u_z rows)."""
    from railcosim.model.soil.model import build_model

    m = model if order == 1 else build_model(PARAMS.with_(element_order=2), model.footprints,
                                             model.mesh)
    xy = np.array([[0.0, 0.0], [0.3, 1.0], [1.0, 3.0], [0.11, -2.0]])
    pts = np.vstack([xy[:, 0], np.abs(xy[:, 1]), np.zeros(len(xy))])
    n = len(xy)
    expected = (m.basis.probes(pts).tocsr()[2 * n:3 * n] @ m.T).tocsr()
    got = m.probe_matrix(xy)
    assert got.shape == expected.shape and (got != expected).nnz == 0


def test_closed_form_p1_model_equals_scikit_fem(model):
    """The P1 model built without a basis (closed-form boundary, DOFs, relabelled reduction)
    equals scikit-fem's facet quadrature and the products T^T A T, to roundoff."""
    from railcosim.model.soil.assembly import elastic_basis, elastic_matrices
    from railcosim.model.soil.boundary import (
        basis_dofs,
        boundary_matrices,
        footing_dofs,
        reduction,
        symmetry_dofs,
        tolerance,
    )

    basis = elastic_basis(model.mesh, 1)
    doflocs, comp = basis_dofs(basis)
    tol = tolerance(model.mesh.p)
    T = reduction(basis.N, symmetry_dofs(doflocs, comp, tol),
                  footing_dofs(doflocs, comp, tol, model.footprints))
    assert (T != model.T).nnz == 0
    (K, M), (C_b, K_b) = elastic_matrices(basis, PARAMS), boundary_matrices(basis, PARAMS)
    for A, R in ((K + K_b, model.K), (M, model.M), (C_b, model.C)):
        expected = T.T @ A @ T
        assert abs(R - expected).max() <= 1e-13 * abs(expected).max()
    # only the rows of the dashpots' vertices: the others are roundoff in scikit-fem's sum
    assert np.flatnonzero(np.diff(model.C.indptr)).size < model.n_dofs / 2


def test_hht_reuses_the_static_factorisation_ordering(model):
    """The HHT matrix is factorised with the ordering of K's factorisation (same pattern): the
    same step as with its own ordering, to roundoff; a wrong ordering is refused."""
    pytest.importorskip("pypardiso")
    from railcosim.cosim.soil import static_response
    from railcosim.integrate.hht import HHTAlpha

    static_response(model)
    n = model.n_dofs
    assert np.array_equal(np.sort(model.ordering), np.arange(1, n + 1))
    f = np.zeros(n)
    f[model.footing] = -1e4
    x = []
    for ordering in (None, model.ordering):
        hht = HHTAlpha(model.M, model.C, model.K, 1e-3, ordering=ordering)
        hht.step(f)
        x.append(hht.x)
    np.testing.assert_allclose(x[1], x[0], rtol=1e-12, atol=1e-12 * np.abs(x[0]).max())
    with pytest.raises(ValueError, match="permutation"):
        HHTAlpha(model.M, model.C, model.K, 1e-3, ordering=model.ordering[::2])


def test_macro_step_factorised_in_the_background(model):
    """Given the macro step, the HHT matrix is factorised from the first initialisation on:
    the same steps as when factorised at the first step."""
    ahead, later = make(model, macro_step=1e-3), make(model)
    assert list(ahead._integrators) == [1e-3] and not later._integrators
    for k in range(3):
        for soil in (ahead, later):
            soil.do_step(k * 1e-3, 1e-3)
    np.testing.assert_allclose(ahead.get_outputs()["footing_displacement"],
                               later.get_outputs()["footing_displacement"], rtol=1e-12)
