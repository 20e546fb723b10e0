"""The map's verdicts: growth compounded over the run's macro steps (two-mass oscillator, closed
form), the predicted error against runs of the same window, the third verdict."""
import numpy as np
import pytest

from railcosim.cosim.master import Master
from railcosim.cosim.stability import StepMap
from railcosim.mapcheck import agreement
from railcosim.runs.stability import (
    ERROR_BOUND,
    GROWTH,
    RHO_MARGIN,
    WINDOW,
    _verdict,
    growth_steps,
    window_error,
    window_reference,
)
from test_coupling_exact import rho, split, start
from test_master_exact import H, scheme_matrix

CONFIG = ("jacobi", "X-X", "held")  # rho = 1.014 at H = 0.02 s: a slow growth


def _one(x) -> np.ndarray:
    return np.full((1, 1), x)


def test_growth_compounds_over_the_run():
    """The closed form's rho crosses the run's growth criterion (``rho^(N/2) = GROWTH`` over
    its second half, N = t_end / H) at ``t_c = 2 H ln GROWTH / ln rho``: the verdict of the
    map's converged rho and of its growth test is undetermined for a run of t_c / 2 and
    unstable for one of 2 t_c (a fixed threshold on rho alone cannot tell them apart)."""
    upper, lower = split(CONFIG[1])
    master = Master([upper, lower], CONFIG[0], CONFIG[2])
    start(master, CONFIG[1])
    step = StepMap(master, H)
    want = rho(scheme_matrix(*CONFIG))
    r, ok = step.spectral_radius()
    assert ok and r == pytest.approx(want, rel=1e-6) and r > 1 + RHO_MARGIN
    g, _ = step.growth(growth_steps(H))
    t_c = 2 * H * np.log(GROWTH) / np.log(want)
    for factor, expected in ((0.5, 0), (2.0, -1)):
        by_rho = _verdict(_one(r), _one(1), _one(np.nan), [H], factor * t_c)
        by_growth = _verdict(_one(np.nan), _one(-1), _one(g), [H], factor * t_c)
        assert by_rho.item() == by_growth.item() == expected, (factor, g)


def test_third_verdict_and_its_claim():
    """No growth found but a predicted error above ERROR_BOUND is verdict 2 (not stable); it
    agrees with a run that is unstable or above the bound, and disagrees with a stable run
    within it."""
    stable = (_one(0.999), _one(1), _one(np.nan), [1e-4], 0.2)
    assert _verdict(*stable, accuracy=_one(0.5 * ERROR_BOUND)).item() == 1
    assert _verdict(*stable, accuracy=_one(2 * ERROR_BOUND)).item() == 2
    map_v = np.array([2, 2, 2, 1])
    run_v = np.array([-1, 1, 1, 1])
    err = np.array([0.01, 2 * ERROR_BOUND, 0.5 * ERROR_BOUND, 0.5 * ERROR_BOUND])
    assert agreement(map_v, run_v, err).tolist() == [1, 1, -1, 1]


SMALL = ("track.n_sleepers=31", "motion.reference_time=0.01", "solver.t_end=0.02",
         "solver.dt=1e-5", "output.dt=1e-5", "output.snapshot_times=[]",
         "cosim.split='rail_sleeper'", "cosim.coupling='X-X'", "cosim.scheme='jacobi'",
         "cosim.feedthrough='held'")


@pytest.mark.slow
def test_predicted_error_is_that_of_the_window_run(tmp_path, monkeypatch):
    """window_error = the error reproduce fig10 measures between a co-simulated and a
    monolithic run (result files) of the window (t_end = reference_time = WINDOW); on this
    case at H = 1e-3 s it is above ERROR_BOUND, at H = 1e-5 s well below, and the map's
    verdict at 1e-3 s is 2 (no growth found, predicted error above the bound)."""
    from helpers import case
    from railcosim.reproduce import _error
    from railcosim.runs import simulate
    from railcosim.runs import stability as S
    c = case(*SMALL)
    Hs = [1e-5, 1e-3]
    got = window_error(c, Hs, window_reference(c, Hs), [False, False])
    win = (f"solver.t_end={WINDOW}", f"motion.reference_time={WINDOW}",
           f"output.snapshot_times=[{WINDOW}]")
    simulate(case(*SMALL, *win), tmp_path / "mono.nc")
    simulate(case(*SMALL, *win, "solver.method='cosim'", "cosim.macro_step=1e-3"),
             tmp_path / "cosim.nc")
    want = _error(tmp_path / "mono.nc", tmp_path / "cosim.nc", t=WINDOW)
    assert got[1] == pytest.approx(want, rel=1e-6)
    assert got[1] > ERROR_BOUND > 5 * got[0]
    monkeypatch.setattr(S, "PAPER", [("rail_sleeper", "X-X", "jacobi")])
    result = S.stability_map(c, [1e-3], positions=1)
    assert result.accuracy[0, 0] == pytest.approx(got[1], rel=1e-9)
    assert result.verdict().item() == 2


def test_growth_along_the_path_is_one_more_position():
    """A growth along the path (NaN: not run) adds a position to the verdict: compounded over
    the run like the frozen positions' (500 applications over 0.05 s at H = 1e-4 s: 1.2x over
    its second half is 1.2^4 over the run's, above GROWTH but within GROWTH_STABLE: not a
    measured growth; 20x is)."""
    frozen = (_one(0.999), _one(1), _one(np.nan), [1e-4], 0.2)
    for moving, expected in ((np.nan, 1), (1.2, 1), (20.0, -1)):
        assert _verdict(*frozen, moving=_one(moving)[0], path=0.05).item() == expected


GROWING = ("track.n_sleepers=31", "motion.reference_time=0.1", "solver.t_end=0.2",
           "solver.dt=1e-5", "output.dt=5e-4", "output.snapshot_times=[]",
           "cosim.split='rail_sleeper'", "cosim.coupling='X-T'", "cosim.scheme='gauss_seidel'",
           "cosim.feedthrough='held'", "cosim.macro_step=5e-4")


@pytest.mark.slow
def test_long_test_finds_the_growth_a_transient_hides(monkeypatch, tmp_path):
    """GS R/S X-T 'held' at H = 5e-4 s (31 sleepers, a 0.2 s run): the map linearised at the
    static state has track modes near 76 Hz growing (dense eigenvalues above 1 + RHO_MARGIN),
    but a decaying transient of the random start hides them from the 200 applications of the
    growth test (g <= GROWTH_STABLE: alone, the verdict is 2).  The predicted error is above
    the bound, so the long test (2 x 400 applications) runs, finds the growth, and the verdict
    is unstable, as the run is (railcosim.runs.watch.verdict)."""
    from helpers import case
    from railcosim.mapcheck import run_verdicts
    from railcosim.runs import simulate
    from railcosim.runs import stability as S
    monkeypatch.setattr(S, "PAPER", [("rail_sleeper", "X-T", "gauss_seidel")])
    c = case(*GROWING)
    result = S.stability_map(c, [5e-4], positions=1)
    assert result.growth.item() <= S.GROWTH_STABLE and result.moving.item() <= S.GROWTH_STABLE
    assert result.accuracy.item() > ERROR_BOUND and result.long.item() > S.GROWTH_STABLE
    assert result.verdict().item() == -1
    without = _verdict(result.rho, result.source, result.growth, result.H, result.t_end,
                       result.accuracy, result.moving, result.path)
    assert without.item() == 2
    times = S.contact_times(c, [0.0])
    master, sides, starts = S._started(c, times, S.Statics.solve(c, times))
    master.restore_state(starts[0])
    lam = np.linalg.eigvals(StepMap(master, 5e-4).matrix())
    assert np.abs(lam).max() > 1 + RHO_MARGIN
    for sub in sides:
        sub.terminate()
    simulate(case(*GROWING, "solver.method='cosim'", "cosim.check_stability=false"),
             tmp_path / "run.nc")
    assert run_verdicts([str(tmp_path / "run.nc")])[0].item() == -1


def test_positions_the_path_crosses_are_not_mapped_again(monkeypatch):
    """The frozen positions after the first are mapped where the path does not decide: W/R
    X-T Gauss-Seidel 'held' on a short track, at H = 2e-4 s stable frozen at the first
    position and growing at the three others, which the path crosses and finds the growth at
    (unstable either way: not mapped); at 1e-4 s stable everywhere, the path's perturbation
    growing (1.29x: mapped) or, with PATH_DECAYED above that, taken as decaying (not mapped).
    The verdicts are those with every position mapped."""
    from helpers import case
    from railcosim.runs import stability as S
    from test_stability import SHORT
    monkeypatch.setattr(S, "PAPER", [("wheel_rail", "X-T", "gauss_seidel")])
    c = case(*SHORT)
    Hs = np.array([1e-4, 2e-4])
    m = S.stability_map(c, Hs, positions=4)
    assert all(S.moving_steps(H, m.path) for H in Hs)
    assert 1 < m.moving[0, 0] < S.GROWTH_STABLE < m.moving[0, 1]
    assert np.isfinite(m.growth[0, 0]).all() and np.isnan(m.growth[0, 1, 1:]).all()
    times = S.contact_times(c, m.positions)
    every = S._map_one(S.configurations(c)[0], Hs, times, S.Statics.solve(c, times, m.path))
    assert np.array_equal(every[2][0], m.growth[0, 0])  # as mapped in two tasks
    assert every[2][1, 0] <= S.GROWTH_STABLE < S.GROWTH_UNSTABLE < every[2][1, 1:].min()
    full = _verdict(every[0], every[1], every[2], Hs, c.solver.t_end, m.accuracy[0],
                    m.moving[0], m.path)
    assert m.verdict()[0].tolist() == full.tolist() == [1, -1]
    monkeypatch.setattr(S, "PATH_DECAYED", 1.5)
    m = S.stability_map(c, Hs, positions=4)
    assert np.isnan(m.growth[0, :, 1:]).all() and m.verdict()[0].tolist() == [1, -1]
