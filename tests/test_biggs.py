"""A coupling case beyond the track: Biggs' two-DOF vehicle crossing a simply supported beam
(:mod:`railcosim.model.bridge`), against the independent modal reference
(:mod:`railcosim.verification.biggs`: 16 sine modes and the vehicle by ``solve_ivp``).

railcosim's own monolithic Newmark run of the model is the reference to the stated tolerance
(the model is Biggs' problem); co-simulated by the master, split at the suspension or at the
contact (X-T, 'exchange', micro-step 20 us), Jacobi and Gauss–Seidel converge to it as the
macro step H decreases, at the stated observed orders.
"""
import numpy as np
import pytest

from railcosim.cosim.master import Master
from railcosim.cosim.structural import StructuralSubsystem
from railcosim.integrate.newmark import Newmark, static_equilibrium
from railcosim.model.assembly import assemble
from railcosim.model.bridge import SPLITS, BiggsParams, biggs_system
from railcosim.verification.biggs import biggs_modal

P = BiggsParams()
T, DT, EVERY = 0.3, 2e-5, 1e-4  # s: end (the wheel at 6 m), micro-step, reference grid
HS = (1e-4, 2e-4, 4e-4)


@pytest.fixture(scope="module")
def reference():
    return biggs_modal(P, np.arange(int(round(T / EVERY)) + 1) * EVERY, modes=16, rtol=1e-9,
                       atol=1e-12)


def errors(ref, H, mid, body):
    """Largest deviations of the midspan deflection (relative to its peak) and of the body
    (relative to its range) from the reference, at the macro-step ends."""
    k = int(round(H / EVERY))
    return (np.max(np.abs(mid - ref["midspan"][::k])) / np.max(ref["midspan"]),
            np.max(np.abs(body - ref["body"][::k])) / np.ptp(ref["body"]))


def test_monolithic_model_is_biggs(reference):
    """Newmark (dt = 20 us) on the assembled model: within 1e-4 of the modal solution
    (measured 4.2e-5 midspan, 3.6e-5 body: the mode truncation and the time steps)."""
    s = assemble(biggs_system(P), ["rail", "body", "wheel"], {})
    nm = Newmark(s, DT)
    x0, f0 = static_equilibrium(s, s.load, np.zeros(1), 0.0)
    nm.set_state(0.0, x0, np.zeros(s.n), np.zeros(s.n), f0)
    mid, body = s.dofs("rail")[P.elements], s.dofs("body")[0]
    rows = [(nm.x[mid], nm.x[body])]
    for _ in range(int(round(T / EVERY))):
        nm.advance(EVERY)
        rows.append((nm.x[mid], nm.x[body]))
    e = errors(reference, EVERY, *np.array(rows).T)
    assert max(e) < 1e-4, e


def cosim(split, scheme, H):
    """Midspan deflection and body displacement at the macro-step ends of the co-simulation
    (the upper side holds the cut elements: X-T)."""
    upper_parts, lower_parts, group = SPLITS[split]
    system = biggs_system(P)
    up = StructuralSubsystem("upper", system, upper_parts, group, "X", "T", dt_max=DT)
    lo = StructuralSubsystem("lower", system, lower_parts, group, "T", "X", dt_max=DT)
    master = Master([up, lo], scheme, "exchange")
    master.initialize(0.0)
    mid, body = lo.s.dofs("rail")[P.elements], up.s.dofs("body")[0]
    rows = [(lo.integ.x[mid], up.integ.x[body])]
    for _ in range(int(round(T / H))):
        master.step(H)
        rows.append((lo.integ.x[mid], up.integ.x[body]))
    return np.array(rows).T


@pytest.mark.parametrize("split, scheme, bound, orders", [
    ("suspension", "gauss_seidel", 6e-4, (0.7, 1.2)),
    ("suspension", "jacobi", 8e-4, (0.7, 1.2)),
    ("contact", "gauss_seidel", 7e-3, (0.9, 1.5)),
    ("contact", "jacobi", 1e-2, (0.7, 1.2))])
def test_cosimulation_converges_to_biggs(reference, split, scheme, bound, orders):
    """Errors of the midspan deflection and of the body at H = 0.1, 0.2, 0.4 ms: below
    ``bound`` at 0.1 ms, and the observed orders log2(e(2H) / e(H)) within ``orders``
    (measured at 0.1 ms, midspan / body: suspension 2.4e-4 / 4.5e-4 (Gauss–Seidel),
    2.5e-4 / 6.1e-4 (Jacobi), orders 0.81-0.94; contact 4.9e-3 / 2.0e-3, orders 1.12-1.24
    (Gauss–Seidel), 6.7e-3 / 3.7e-3, orders 0.81-0.92 (Jacobi))."""
    e = np.array([errors(reference, H, *cosim(split, scheme, H)) for H in HS])
    assert np.all(e[0] < bound), e
    measured = np.log2(e[1:] / e[:-1])
    assert np.all((orders[0] < measured) & (measured < orders[1])), (e, measured)
