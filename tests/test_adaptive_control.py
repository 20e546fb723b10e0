"""The adaptive macro-step controller (:mod:`railcosim.cosim.adaptive`) on its own and on the
two-mass oscillator of test_master_exact (micro-step = tick = 1e-4 s, from rest displaced):
integer ticks, the estimate's orders, rejected steps restored bitwise, the global error
following the tolerance."""
import math
from types import SimpleNamespace as NS

import numpy as np

from railcosim.cosim.adaptive import MacroStepControl
from railcosim.cosim.coupling import Extrapolation, Layout
from railcosim.cosim.master import Master
from railcosim.cosim.structural import StructuralSubsystem
from railcosim.integrate.newmark import Newmark
from railcosim.model.assembly import assemble
from railcosim.runs.cosim import adaptive_steps
from test_coupling_exact import X0, start
from test_master_exact import two_mass

TICK, EVERY = 1e-4, 0.01


def settings(t_end, rtol, H_max=0.2, tick=TICK, every=EVERY, atol=1e-12):
    return NS(cosim=NS(H_min=tick, H_max=H_max, rtol=rtol, atol=atol, interpolation=0,
                       macro_step=tick),
              solver=NS(t_end=t_end), output=NS(dt=every, snapshot_times=[]))


def oscillator(scheme, feedthrough, order):
    system = two_mass()
    subs = (StructuralSubsystem("upper", system, ("m1",), "spring", "X", "T", dt_max=TICK),
            StructuralSubsystem("lower", system, ("m2",), "spring", "T", "X", dt_max=TICK))
    master = Master(list(subs), scheme, feedthrough, extrapolation=order)
    start(master, "X-T")
    return master


class SineMaster:
    """A master-like stub whose one coupling value is ``sin(w t)`` plus a step of 1e-3 every
    10 ms (rejections down to one tick there): no subsystems to step."""

    def __init__(self, w):
        subs = [NS(name="a", inputs={"x": 1}, outputs={"y": 1}, feedthrough=()),
                NS(name="b", inputs={"y": 1}, outputs={"x": 1}, feedthrough=())]
        self.layout, self.subs, self.config = Layout(subs), subs, ""
        self.extrapolated, self.predictor = self.layout.entries, Extrapolation(0)
        self.interpolation = 0
        self.u, self.t, self.w, self.steps = self.layout.buffer(), 0.0, w, []

    def save_state(self):
        return self.t, self.u.copy()

    def restore_state(self, state):
        self.t, self.u[:] = state[0], state[1]
        self.steps.pop()

    def step(self, H):
        self.steps.append(H)
        self.t += H
        self.u[:] = math.sin(self.w * self.t) + 1e-3 * math.floor(self.t / 0.01 + 0.5)
        return None


def test_ticks_exact_over_a_million():
    """1e6 ticks of 1e-6 s in steps of 1 .. 100 ticks (about 10 where the value changes
    fastest, 1 at its jumps): every step a whole number of ticks, the steps add up to exactly
    1e6 ticks, the rows fall exactly on every 1000th tick, some steps rejected and retried."""
    m, counters = SineMaster(2 * math.pi * 5), {}
    case = settings(1.0, 0.0, H_max=1e-4, tick=1e-6, every=1e-3, atol=3e-4)
    ticks, sampled = 0, []
    for _k, _step, sample, _snap in adaptive_steps(case, m, 0, counters):
        n = round(m.steps[-1] / 1e-6)
        assert m.steps[-1] == n * 1e-6 and 1 <= n <= 100, m.steps[-1]
        ticks += n
        if sample:
            sampled.append(ticks)
    assert ticks == 10**6 and len(m.steps) < 2e5
    assert sampled == list(range(1000, 10**6 + 1, 1000))
    assert counters["rejected"] > 0 and len(set(m.steps)) > 50


def test_estimate_vanishes_with_the_step():
    """Gauss–Seidel X–T 'held', extrapolation 1, after 0.1 s of steps of 16 ticks: retried from
    that state with 8, 4, 2, 1 ticks, every part of the estimate falls at least 1.6x per halving
    (the force held over the step, of order 1, measured from the force consistent with the
    kinematics received at t, which differs from the force exchanged at t; the predicted
    kinematics and the force's consistency at t + H, of order 2), so a rejected step retried
    shorter passes (no cascade of rejections down to one tick)."""
    m = oscillator("gauss_seidel", "held", 1)
    for _ in range(int(round(0.1 / (16 * TICK)))):
        m.step(16 * TICK)
    ctl = MacroStepControl(TICK, 0.2, 1e-3, 1e-12, m)
    assert ctl.orders == [2, 2, 1] + [2] * 3  # b.x, b.v predicted, force held; consistencies
    v0, saved, errs = ctl.consistent(), m.save_state(), []
    assert abs(v0[2] - m.u[2]) > 1e-4 * abs(m.u[2])  # the force's jump at the exchange
    t0 = ctl.ticks(m.t)
    for n in (16, 8, 4, 2, 1):
        m.restore_state(saved)
        ref = ctl.reference(t0 + n, v0)
        m.step(n * TICK)
        errs.append(ctl.error(m.u, ref, ctl.consistent()))
    errs = np.array(errs)[:, [0, 1, 2, 5]]  # the lower's kinematics are consistent by themselves
    assert np.all(errs[:-1] >= 1.6 * errs[1:]), errs


def replayed(steps, scheme, feedthrough, order):
    m = oscillator(scheme, feedthrough, order)
    for n in steps:
        m.step(n * TICK)
    return m.save_state()


def test_rejected_steps_restored_bitwise():
    """An adaptive run with rejections ends in the state, bitwise, of a fresh master stepping
    only its accepted steps (the subsystems' states, the inputs they hold, the predictor's
    history)."""
    m, counters, accepted, before = oscillator("gauss_seidel", "held", 1), {}, [], 0
    for _ in adaptive_steps(settings(0.2, 1e-2), m, 0, counters):
        now = round(m.t / TICK)
        accepted.append(now - before)
        before = now
    assert counters["rejected"] > 10 and len(set(accepted)) > 5
    final, again = m.save_state(), replayed(accepted, "gauss_seidel", "held", 1)
    assert final.keys() == again.keys()
    for key in final:
        assert np.array_equal(final[key], again[key]), key


def monolithic(t_end):
    s = assemble(two_mass(), ["m1", "m2"], {})
    nm = Newmark(s, TICK)
    nm.set_state(0.0, np.array(X0), np.zeros(2), np.zeros(2))
    rows = []
    for _ in range(int(round(t_end / EVERY))):
        nm.advance(EVERY)
        rows.append(nm.x.copy())
    return np.array(rows)


def test_global_error_follows_the_tolerance():
    """Jacobi X–T 'exchange', extrapolation 1, 1 s (two to three periods): against the
    monolithic Newmark run at the same micro-step, the global error of the displacements is
    below rtol for rtol = 0.1, 0.01, 0.001 and falls as rtol^a, 0.7 <= a <= 1.1 (a least-squares
    fit; 0.83 measured), the steps growing as the tolerance tightens."""
    ref, errors, steps = monolithic(1.0), [], []
    rtols = (1e-1, 1e-2, 1e-3)
    for rtol in rtols:
        m, rows = oscillator("jacobi", "exchange", 1), []
        steps.append(0)
        for _k, _step, sample, _snap in adaptive_steps(settings(1.0, rtol), m, 0, {}):
            steps[-1] += 1
            if sample:
                rows.append([m.subs[0].integ.x[0], m.subs[1].integ.x[0]])
        errors.append(np.max(np.abs(np.array(rows) - ref)) / np.max(np.abs(ref)))
    a = np.polyfit(np.log(rtols), np.log(errors), 1)[0]
    assert all(e < r for e, r in zip(errors, rtols, strict=True)), errors
    assert 0.7 <= a <= 1.1, (a, errors)
    assert steps[0] < steps[1] < steps[2] < 1e4, steps
