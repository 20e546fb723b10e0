"""Issue 11, requirement 7: the rows recorded inside the compiled Newmark loop are, bit for bit,
the state of a run stopped at their time, and recording does not perturb the run."""
import numpy as np
import pytest

from helpers import case
from railcosim.cosim.structural import StructureRecording
from railcosim.integrate.newmark import Newmark, Record
from railcosim.model.build import build_system
from railcosim.runs.monolithic import monolithic_static

DT, EVERY, T = 1e-5, 1e-4, 0.01  # 1000 steps, a row every 10


@pytest.fixture(scope="module")
def start():
    c = case("solver.dt=1e-5", f"solver.t_end={T}", "output.snapshot_times=[]")
    system = build_system(c)
    s, x0, f0 = monolithic_static(system)
    rec = StructureRecording(system, s, contacts=True, sleepers=[0, 20, 40], velocities=True,
                             accelerations=True)

    def integrator():
        nm = Newmark(s, DT)
        nm.set_state(0.0, x0, np.zeros(s.n), np.zeros(s.n), f0)
        return nm
    return integrator, rec.dofs


def test_rows_are_the_states_of_stopped_runs(start):
    integrator, dofs = start
    nm = integrator()
    rec = Record.allocate(dofs, 1, 200)
    nm.advance(T, rec, EVERY)  # one call: the whole run recorded inside the loop
    rows = int(rec.count[0])
    assert rows == round(T / EVERY)
    for k in (0, 37, rows - 1):  # row k: t = (k + 1) EVERY
        other = integrator()
        other.advance((k + 1) * EVERY)  # no record, stopped at the row's time
        assert rec.t[k] == pytest.approx((k + 1) * EVERY, rel=1e-12)
        np.testing.assert_array_equal(rec.x[k], other.stacked(dofs))
        np.testing.assert_array_equal(rec.f[k], other.c_force)
        np.testing.assert_array_equal(rec.delta[k], other.c_delta)
    assert np.ptp(rec.x[:rows], axis=0).min() > 0  # every recorded entry moves
    plain = integrator()
    plain.advance(T)
    for name in ("x", "v", "a", "c_force", "c_delta"):  # recording does not perturb the run
        np.testing.assert_array_equal(getattr(nm, name), getattr(plain, name))


def test_full_buffer_returns_and_continues(start):
    """A buffer of 30 rows: the kernel returns when it is full and the caller empties it; the
    rows still are the run's (the restart only changes the round-off of the times)."""
    integrator, dofs = start
    whole = Record.allocate(dofs, 1, 200)
    integrator().advance(T, whole, EVERY)
    nm, rec = integrator(), Record.allocate(dofs, 1, 30)
    got = []
    while nm.t < T - 1e-12:
        nm.advance(T - nm.t, rec, EVERY)
        got.append(rec.x[:int(rec.count[0])].copy())
        rec.count[0] = 0
    got = np.concatenate(got)
    want = whole.x[:int(whole.count[0])]
    assert got.shape == want.shape
    err = np.abs(got - want).max(axis=0) / np.abs(want).max(axis=0)
    disp = dofs < len(nm.x)  # displacements; velocities and accelerations amplify round-off
    assert err[disp].max() < 1e-9 and err.max() < 1e-5, (err[disp].max(), err.max())
