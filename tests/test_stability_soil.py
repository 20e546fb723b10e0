"""The stability map of the sleeper/soil split: ARPACK on the matrix-free map against the
dense eigenvalues of the same map, on a tiny soil mesh (190 DOFs, 2 sleepers)."""
import numpy as np
import pytest

from helpers import case
from railcosim.runs import stability as S

TINY = ("track.n_sleepers=2", "foundation.type='soil'", "foundation.radius=1",
        "foundation.target_frequency=5", "foundation.elements_per_wavelength=1",
        "foundation.footing_length=0.5", "foundation.footing_width=0.5",
        "motion.reference_time=0", "motion.reference_position=0", "solver.t_end=0.001",
        "solver.method='cosim'", "cosim.split='sleeper_soil'", "output.snapshot_times=[]",
        "solver.dt=1e-4")


@pytest.fixture(scope="module")
def jacobi_map():
    """The linearised one-macro-step map of S/S X-T Jacobi at H = 1 ms (10 track micro-steps,
    one soil HHT step), the contact on the first sleeper."""
    c = S.configurations(case(*TINY))[0]
    master, _, _ = S._started(c, [0.0], None)
    return S.StepMap(master, 1e-3)


@pytest.mark.slow
def test_arpack_equals_dense(jacobi_map):
    """The 4 largest eigenvalue magnitudes from ARPACK (LinearOperator, one application = one
    macro step of both linearised subsystems) = those of the dense map built column by column
    (to 1e-5: the forward difference's Hertz curvature, ~EPS, differs between the directions)."""
    step = jacobi_map
    assert step.n > 500  # the whole track and soil state, no reduction
    dense = np.sort(np.abs(np.linalg.eigvals(step.matrix())))[::-1]
    rho, ok = step.spectral_radius(k=4, tol=1e-8, restarts=300)
    assert ok and rho == pytest.approx(dense[0], rel=1e-5)
    import scipy.sparse.linalg as spla
    op = spla.LinearOperator((step.n, step.n), matvec=step.apply, dtype=float)
    vals = spla.eigs(op, k=4, which="LM", tol=1e-8, maxiter=300, return_eigenvectors=False)
    np.testing.assert_allclose(np.sort(np.abs(vals))[::-1], dense[:4], rtol=1e-5)
    assert dense[0] < 1  # the soil's HHT damping and the track's: a stable split here


def test_soil_map_from_the_command_line(tmp_path):
    """``railcosim stability`` over the soil maps both schemes of the S/S split (no
    monolithic reference: the accuracy is NaN), calls H = 0.1 ms stable (the growth test) and
    writes its netCDF + PNG."""
    import xarray as xr
    from typer.testing import CliRunner

    from railcosim.cli import app
    out = tmp_path / "soil.nc"
    args = ["stability", "--H", "1e-4", "--positions", "1", "-o", str(out)]
    for o in TINY:
        args += ["--set", o]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    with xr.open_dataset(out) as ds:
        assert list(ds.configuration.values) == ["S/S X-T J p0", "S/S X-T GS p0"]
        assert ds.verdict.values.ravel().tolist() == [1, 1]
        assert np.isnan(ds.accuracy.values).all()
        assert np.all(ds.growth.values <= S.GROWTH_STABLE)
    assert out.with_suffix(".png").stat().st_size > 0
