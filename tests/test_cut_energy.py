"""The energy created at the cut (:mod:`railcosim.runs.cut`) against its closed form.

Two-mass oscillator (``test_master_exact``, undamped spring k between m1 and m2, m2 on a ground
spring k2).  Over one macro step each side changes the energy it sees — its own, the cut spring
with the input it holds — by whatever its integrator does; what the coupling created is the
rest of the change of the true total energy

    E = m1 v1^2 / 2 + m2 v2^2 / 2 + k2 x2^2 / 2 + k (x1 - x2)^2 / 2,

computed here by hand from the subsystems' states (the upper X side's x1 is not exchanged in
X–T).  For held inputs and a linear spring the estimate is exact (to roundoff).  Over a run of
an unstable configuration with 100 micro-steps per macro step (Newmark conserves each side's
energy under a held input, up to the first micro-step's load jump) the created energy is the
growth of E.  Gauss–Seidel X–X creates none: the jump of the upper copy's far end at the end of
the step and that of the lower copy's at its start cancel (any law).
"""
import numpy as np
import pytest

from railcosim.cosim.master import Master
from railcosim.cosim.structural import StructuralSubsystem
from railcosim.runs import cut
from railcosim.runs.cut import LINEAR, Cut
from test_master_exact import k, k2, m1, m2, two_mass

X0 = [np.array([0.01]), np.array([-0.02])]
LAWS = {"spring": (LINEAR, k)}


def build(scheme, coupling, feedthrough="held", H=0.02, micro=1, extrapolation=0):
    roles = {"X-T": ("X", "T"), "T-X": ("T", "X"), "X-X": ("X", "X")}[coupling]
    system = two_mass(damping=0.0)
    upper = StructuralSubsystem("upper", system, ("m1",), "spring", roles[0], roles[1],
                                dt_max=H / micro)
    lower = StructuralSubsystem("lower", system, ("m2",), "spring", roles[1], roles[0],
                                dt_max=H / micro)
    master = Master([upper, lower], scheme, feedthrough, extrapolation=extrapolation)
    f0 = np.array([k * (X0[0][0] - X0[1][0])])
    u1 = {"spring.b.x": X0[1]} if roles[0] == "X" else {"spring.force": f0}
    u2 = {"spring.a.x": X0[0]} if roles[1] == "X" else {"spring.force": f0}
    master.initialize(0.0, [u1, u2], states=X0)
    return master, upper, lower


def state(upper, lower):
    return upper.integ.x[0], upper.integ.v[0], lower.integ.x[0], lower.integ.v[0]


def total(x1, v1, x2, v2):
    return 0.5 * (m1 * v1**2 + m2 * v2**2 + k2 * x2**2 + k * (x1 - x2) ** 2)


def seen(coupling, x1, v1, x2, v2, held):
    """The energy the two sides see under the inputs ``held`` over the step (name -> value)."""
    up = 0.5 * m1 * v1**2 + (0.5 * k * (x1 - held["spring.b.x"]) ** 2 if coupling != "T-X"
                             else -held["spring.force"] * -x1)  # T upper: -F on tip a
    low = 0.5 * (m2 * v2**2 + k2 * x2**2) + (0.5 * k * (held["spring.a.x"] - x2) ** 2
                                             if coupling != "X-T" else -held["spring.force"] * x2)
    return up + low


@pytest.mark.parametrize("scheme, coupling, feedthrough", [
    ("jacobi", "X-T", "held"), ("jacobi", "X-T", "exchange"), ("jacobi", "T-X", "held"),
    ("jacobi", "X-X", "held"), ("gauss_seidel", "X-T", "held"), ("gauss_seidel", "X-X", "held"),
])
def test_one_macro_step_equals_the_closed_form(scheme, coupling, feedthrough):
    master, upper, lower = build(scheme, coupling, feedthrough)
    checks = Cut(master, LAWS)
    for _ in range(3):  # three steps, from rest and then moving
        before = state(upper, lower)
        held_start = {name: float(v[0]) for name, v in master.coupling_values().items()}
        e0 = checks.state[cut.E]
        master.step(0.02)
        checks.step()
        after = state(upper, lower)
        # the inputs each side held over the step: Jacobi the values at t; Gauss-Seidel's second
        # (lower) side the first's fresh outputs at t + H
        held = dict(held_start)
        if scheme == "gauss_seidel":
            held.update({n: float(master.u[e.slice][0]) for e in master.layout.entries
                         if e.dst == 1 for n in [e.name]})
        want = (total(*after) - total(*before)
                - (seen(coupling, *after, held) - seen(coupling, *before, held)))
        got = checks.state[cut.E] - e0
        if (scheme, coupling) == ("gauss_seidel", "X-X"):  # the end jump of the upper copy's
            assert want == pytest.approx(0.0, abs=1e-14)  # far end cancels the start jump of
        else:                                               # the lower's: nothing is created
            assert abs(want) > 1e-6
        assert got == pytest.approx(want, rel=1e-8, abs=1e-14)


def test_created_energy_is_the_growth_of_an_unstable_run():
    """Jacobi X–T held at H = 0.02 s grows (its amplification, test_master_exact): after 60 macro
    steps the created energy equals the growth of the total energy within 2 %."""
    master, upper, lower = build("jacobi", "X-T", micro=100)
    checks = Cut(master, LAWS)
    e0 = total(*state(upper, lower))
    for _ in range(60):
        master.step(0.02)
        checks.step()
    growth = total(*state(upper, lower)) - e0
    assert growth > 10 * e0  # unstable
    assert checks.state[cut.E] == pytest.approx(growth, rel=0.02)


def test_extrapolated_inputs_create_less_energy():
    """With linear extrapolation (order 1) the same run creates far less energy, and the estimate
    follows the growth of the total energy within 30 % (the trapezoid over the ramp is exact
    for motions linear over the step only; both are O(H^3) per step here, measured: 23 %)."""
    master, upper, lower = build("jacobi", "X-T", H=0.005, micro=50, extrapolation=1)
    held, up0, low0 = build("jacobi", "X-T", H=0.005, micro=50)
    checks, checks0 = Cut(master, LAWS), Cut(held, LAWS)
    e0 = total(*state(upper, lower))
    for _ in range(200):
        master.step(0.005)
        held.step(0.005)
        checks.step()
        checks0.step()
    growth = total(*state(upper, lower)) - e0
    assert abs(checks.state[cut.E]) < 0.2 * abs(checks0.state[cut.E])
    assert checks.state[cut.E] == pytest.approx(growth, rel=0.3)
