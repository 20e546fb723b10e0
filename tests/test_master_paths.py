"""The master's bound per-step paths (flat buffers bound once, precomputed gather targets,
compiled input/output kernels of the structural subsystem) on the configurations the explicit
convergence test does not cover: at H equal to the micro-step each stays within the 1e-3 of
the monolithic rail deflection stated by ``test_cosim_convergence``; and a subsystem keeps
neither the caller's input arrays nor the output arrays it returned."""
import numpy as np
import pytest

from helpers import case
from railcosim.cosim.subsystem import StepReport, Subsystem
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


@pytest.mark.parametrize("sets", [(WR, XT), (RS, XT), (RS, XX)])
def test_flat_calls_are_the_named_calls(sets):
    """The master's flat per-step calls (its inputs as one slice, ``set_inputs_flat`` /
    ``get_outputs_flat``) act as the named calls on the master's named views, both for the
    structural subsystem's own flat calls and for the :class:`Subsystem` defaults."""
    c = case(f"solver.dt={DT}", "solver.method='cosim'", *sets)
    subs = build_sides(c)
    master = make_master(c, subs)
    master.initialize(0.0)
    master.rate[:] = 1e-3 * np.arange(1, master.layout.size + 1)  # distinct per entry
    rate_views = master.layout.views(master.rate)
    for j, sub in enumerate(subs):
        state, outs = sub.save_state(), []
        for call in ("flat", "named", "default"):
            sub.restore_state(state)
            if call == "flat":
                sub.set_inputs_flat(master.u_flat[j], master.rate_flat[j])
            elif call == "named":
                sub.set_inputs(master.u_views[j], rate_views[j])
            else:
                Subsystem.set_inputs_flat(sub, master.u_flat[j], master.rate_flat[j])
            sub.do_step(sub.integ.t, DT)
            named = sub.get_outputs()
            flat = sub.get_outputs_flat().copy()
            assert np.array_equal(flat, np.concatenate([named[k] for k in sub.outputs]))
            assert np.array_equal(flat, Subsystem.get_outputs_flat(sub)), call
            outs.append(flat)
        assert np.array_equal(outs[0], outs[1]) and np.array_equal(outs[0], outs[2]), outs


class WrongSize(Subsystem):
    """Declares one output value and returns two."""

    name, inputs, outputs = "wrong", {}, {"y": 1}

    def initialize(self, t0, inputs):
        pass

    def set_inputs(self, values, rates=None, second=None):
        pass

    def do_step(self, t, H):
        return StepReport()

    def get_outputs(self):
        return {"y": np.zeros(2)}

    def save_state(self):
        return np.zeros(0)

    def restore_state(self, state):
        pass


def test_an_output_of_the_wrong_size_is_named():
    with pytest.raises(ValueError, match=r"wrong: outputs of sizes \{'y': 2\}, declared"):
        WrongSize().get_outputs_flat()
