"""The master's bound per-step paths (flat buffers bound once, precomputed gather targets,
compiled input/output kernels of the structural subsystem) on the configurations the explicit
convergence test does not cover: at H equal to the micro-step each stays within the 1e-3 of
the monolithic rail deflection stated by ``test_cosim_convergence``; and a subsystem keeps
neither the caller's input arrays nor the output arrays it returned."""
import numpy as np
import pytest

from helpers import case
from railcosim.runs.cosim import make_master
from railcosim.runs.sides import build_sides
from test_cosim_convergence import DT, monolithic_rail
from test_coupling_iterations import rail_error

WR, RS = "cosim.split='wheel_rail'", "cosim.split='rail_sleeper'"
GS = "cosim.scheme='gauss_seidel'"
XT, XX, TX = "cosim.coupling='X-T'", "cosim.coupling='X-X'", "cosim.coupling='T-X'"
ITER = "cosim.iterations.max=3"

CONFIGS = [
    (WR, XT, "cosim.feedthrough='held'"),
    (WR, XX, GS),
    (WR, TX, "cosim.extrapolation=2"),
    (WR, XT, GS, "cosim.interpolation=2", "cosim.extrapolation=1"),
    (WR, XT, ITER, "cosim.iterations.acceleration='iqn-ils'"),
    (RS, XT, GS),
    (RS, XT, "cosim.feedthrough='held'", "cosim.extrapolation=1"),
    (RS, XX, GS, "cosim.interpolation=1"),
    (RS, XX, ITER, "cosim.iterations.acceleration='aitken'"),
    (RS, TX, GS, "cosim.first='lower'"),
]


@pytest.fixture(scope="module")
def reference():
    return monolithic_rail()


@pytest.mark.parametrize("sets", CONFIGS)
def test_every_path_matches_monolithic_at_the_micro_step(reference, sets):
    """Iterated: at H = 10 micro-steps (their passes cost ~5x a step; converged, they are as
    close as the explicit schemes at the micro-step)."""
    err, _ = rail_error(reference, 10 * DT if ITER in sets else DT, *sets)
    assert err < 1e-3, err


@pytest.mark.parametrize("sets", [(WR, XT), (RS, XT), (RS, XX)])
def test_inputs_and_outputs_are_copies(sets):
    """Inputs are copied in (the caller may reuse its arrays), outputs are fresh arrays (the
    caller may write into them), both before and after a step."""
    c = case(f"solver.dt={DT}", "solver.method='cosim'", *sets)
    subs = build_sides(c)
    master = make_master(c, subs)
    master.initialize(0.0)
    held = master.coupling_values()
    for sub in subs:
        given = {k: held[k].copy() for k in sub.inputs}
        sub.set_inputs(given)
        first = sub.get_outputs()
        for v in given.values():
            v[:] = np.nan
        second = sub.get_outputs()
        for k, v in first.items():
            assert v is not second[k] and np.array_equal(v, second[k]), k
            v[:] = np.nan
        sub.do_step(0.0, DT)
        after = sub.get_outputs()
        assert all(np.all(np.isfinite(v)) for v in after.values()), after
        assert all(np.all(np.isfinite(v)) for v in second.values()), second
