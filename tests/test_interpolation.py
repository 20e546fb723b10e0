"""Gauss–Seidel's interpolation of the first subsystem's outputs over the macro step: measured
orders of accuracy in H of ``interpolation = 0, 1, 2`` and the checks of the option.

A source without inputs drives mass m2 of the two-mass oscillator (test_master_exact) through
its spring-damper (tip a prescribed, ``u = A (w t - sin w t)``: at rest before t = 0 to
second order, as the master's constant history assumes).  Without feedback, the only coupling
error is the interpolation of the source over ``[t, t + H]``; the reference is the same
subsystem exchanging every micro-step (H = dt, where every interpolation is exact at the
micro-step ends Newmark sees), so integration errors cancel.
"""
import numpy as np
import pytest

from helpers import case
from railcosim.cosim.coupling import parabola
from railcosim.cosim.master import Master
from railcosim.cosim.structural import StructuralSubsystem
from railcosim.cosim.subsystem import StepReport, Subsystem
from test_coupling_exact import X0, start
from test_master_exact import two_mass
from test_master_three import chain

A, W = 0.01, 40.0  # m, rad/s
DT, T = 1e-4, 0.4  # micro-step and end [s]


class Source(Subsystem):
    """Prescribed motion of the spring's tip a: ``x = A (w t - sin w t)`` and its velocity."""

    name, inputs, outputs = "source", {}, {"spring.a.x": 1, "spring.a.v": 1}

    def initialize(self, t0, inputs, x0=None):
        self.t = t0

    start_from = initialize

    def set_inputs(self, values, rates=None):
        pass

    def do_step(self, t, H):
        self.t = t + H
        return StepReport()

    def get_outputs(self):
        wt = W * self.t
        return {"spring.a.x": np.array([A * (wt - np.sin(wt))]),
                "spring.a.v": np.array([A * W * (1 - np.cos(wt))])}

    def save_state(self):
        return np.array([self.t])

    def restore_state(self, state):
        self.t = float(state[0])


def driven(H, interpolation):
    """Displacement of m2 at T driven by the source, exchanging every H."""
    lower = StructuralSubsystem("lower", two_mass(), ("m2",), "spring", "X", "X", dt_max=DT)
    master = Master([Source(), lower], "gauss_seidel", "held", interpolation=interpolation)
    master.initialize(0.0, [{}, {"spring.a.x": np.zeros(1), "spring.a.v": np.zeros(1)}],
                      states=[np.zeros(0), np.zeros(1)])
    for _ in range(int(round(T / H))):
        master.step(H)
    return lower.integ.x[0]


@pytest.fixture(scope="module")
def reference():
    return driven(DT, 1)


@pytest.mark.parametrize("interpolation, order", [(0, (0.9, 1.3)), (1, (1.9, 2.2)),
                                                  (2, (2.9, 3.2))])
def test_measured_order_of_interpolation(reference, interpolation, order):
    """At H = 0.4, 0.8, 1.6, 3.2 ms the errors of m2 at T fall as H^(interpolation + 1):
    the measured orders log2(e(2H) / e(H)) lie in the stated ranges (measured: 1.2-1.05,
    2.07-2.0, 3.09-3.06)."""
    e = np.array([abs(driven(H, interpolation) - reference) for H in (4e-4, 8e-4, 1.6e-3, 3.2e-3)])
    measured = np.log2(e[1:] / e[:-1])
    assert np.all((order[0] < measured) & (measured < order[1])), (e, measured)


def test_quadratic_interpolation_with_feedback():
    """Gauss–Seidel X-T ('exchange') on the two-mass oscillator, extrapolation 2 for the first
    (a chord: order 2 at most), 100 micro-steps per 10 ms: quadratic interpolation is more
    accurate than linear at every H (measured: about half the error) and of order 2 at least
    (the master's result at T against the monolithic Newmark run at the same micro-step)."""
    from railcosim.integrate.newmark import Newmark
    from railcosim.model.assembly import assemble

    nm = Newmark(assemble(two_mass(), ["m1", "m2"], {}), DT)
    nm.set_state(0.0, np.array(X0), np.zeros(2), np.zeros(2))
    nm.advance(T)
    errors = []
    for interpolation in (1, 2):
        e = []
        for H in (4e-4, 8e-4, 1.6e-3):
            system = two_mass()
            subs = [StructuralSubsystem("upper", system, ("m1",), "spring", "X", "T", dt_max=DT),
                    StructuralSubsystem("lower", system, ("m2",), "spring", "T", "X", dt_max=DT)]
            master = Master(subs, "gauss_seidel", "exchange", extrapolation=2,
                            interpolation=interpolation)
            start(master, "X-T")
            for _ in range(int(round(T / H))):
                master.step(H)
            got = np.array([subs[0].integ.x[0], subs[1].integ.x[0]])
            e.append(np.max(np.abs(got - nm.x)) / np.max(np.abs(nm.x)))
        errors.append(e)
    linear, quadratic = np.array(errors)
    assert np.all(quadratic < 0.7 * linear), errors
    assert np.all(np.log2(quadratic[1:] / quadratic[:-1]) > 1.9), errors


def test_parabola_through_three_values():
    """Rates and second derivatives reproduce a parabola exactly, over unequal steps, and
    the constant history before the start."""
    def u(t):
        return 1.0 - 2.0 * t + 3.0 * t**2

    r, c = parabola(0.7, u(0.7), 1.0, u(1.0), 0.5, u(1.5))
    assert (r, c) == (pytest.approx(-2.0 + 6.0), pytest.approx(6.0))
    r, c = parabola(np.nan, 2.0, 0.0, 2.0, 0.1, 2.5)  # through (-0.1, 2), (0, 2), (0.1, 2.5)
    assert (r, c) == (pytest.approx(2.5), pytest.approx(50.0))


def test_interpolation_two_needs_second_order_inputs():
    with pytest.raises(ValueError, match="m1 takes linear ones only"):
        Master(chain(), "gauss_seidel", interpolation=2)
    Master(chain(), "jacobi", interpolation=2)  # Jacobi interpolates nothing
    with pytest.raises(ValueError, match="one of 0, 1, 2"):
        Master(chain(), "gauss_seidel", interpolation=3)


@pytest.mark.parametrize("sets, words", [
    (("cosim.interpolation=3",), "cosim.interpolation: Input should be 0, 1 or 2"),
    (("cosim.interpolation=2", "cosim.scheme='gauss_seidel'", "cosim.processes=true"),
     "cosim.interpolation: 2 passes second derivatives"),
    (("cosim.interpolation=1", "cosim.scheme='jacobi'"), "cosim.interpolation: Gauss-Seidel only")])
def test_case_validation(sets, words):
    from railcosim.errors import CaseError
    with pytest.raises(CaseError, match=words):
        case(*sets)
    case("cosim.interpolation=2", "cosim.scheme='gauss_seidel'")  # in-process: valid
