"""The master over three subsystems connected by name: a chain of three masses, one per
subsystem, each a single Newmark step per macro step that sees its neighbours' displacements
at the end of the step.  Iterated to convergence, Jacobi and Gauss-Seidel are the monolithic
Newmark step of the chain (every spring with both ends at t + H)."""
import numpy as np
import pytest

from railcosim.cosim.acceleration import IQNILS
from railcosim.cosim.master import Master
from railcosim.cosim.subsystem import StepReport, Subsystem

M = np.array([2.0, 3.0, 1.5])
K = 400.0  # springs 0-1 and 1-2; ground spring on 2
K_GROUND = 900.0
H = 0.02
X0 = np.array([0.01, -0.02, 0.005])


class PointMass(Subsystem):
    """Mass ``m`` tied by springs ``K`` to the masses named in ``neighbours`` (and the ground):
    m a + (sum K + k_ground) x = K sum u, Newmark's average acceleration, one step per call."""

    def __init__(self, name, m, neighbours, k_ground=0.0):
        self.name, self.m = name, m
        self.inputs = {f"{n}.x": 1 for n in neighbours}
        self.outputs = {f"{name}.x": 1}
        self.k = K * len(neighbours) + k_ground
        self.z = np.zeros(4)  # t, x, v, a
        self.u, self.r = np.zeros(len(neighbours)), np.zeros(len(neighbours))

    def initialize(self, t0, inputs):
        raise NotImplementedError

    def start_from(self, t0, inputs, x0):
        self.z = np.array([t0, x0[0], 0.0, 0.0])
        self.set_inputs(inputs)

    def set_inputs(self, values, rates=None):
        self.u = np.array([values[k][0] for k in self.inputs])
        self.r = np.zeros_like(self.u) if rates is None else np.array(
            [rates[k][0] for k in self.inputs])

    def do_step(self, t, H):
        _, x, v, a = self.z
        f = K * np.sum(self.u + H * self.r)
        x1 = (x + H * v + H * H / 4 * a + H * H / (4 * self.m) * f) / (
            1 + self.k * H * H / (4 * self.m))
        a1 = (f - self.k * x1) / self.m
        self.z = np.array([t + H, x1, v + H / 2 * (a + a1), a1])
        return StepReport(micro_steps=1)

    def get_outputs(self):
        return {f"{self.name}.x": self.z[1:2].copy()}

    def save_state(self):
        return np.concatenate([self.z, self.u, self.r])

    def restore_state(self, state):
        n = len(self.u)
        self.z, self.u, self.r = state[:4].copy(), state[4:4 + n].copy(), state[4 + n:].copy()


def chain():
    return [PointMass("m0", M[0], ["m1"]), PointMass("m1", M[1], ["m0", "m2"]),
            PointMass("m2", M[2], ["m1"], K_GROUND)]


def monolithic(n):
    """Newmark (average acceleration, dt = H) on the whole chain from X0 at rest, a = 0."""
    Kc = np.array([[K, -K, 0], [-K, 2 * K, -K], [0, -K, K + K_GROUND]])
    Mc = np.diag(M)
    A = Kc + 4 / H**2 * Mc
    x, v, a = X0.copy(), np.zeros(3), np.zeros(3)
    rows = []
    for _ in range(n):
        x1 = np.linalg.solve(A, Mc @ (4 / H**2 * x + 4 / H * v + a))
        a1 = 4 / H**2 * (x1 - x) - 4 / H * v - a
        v, a, x = v + H / 2 * (a + a1), a1, x1
        rows.append(x.copy())
    return np.array(rows)


def start(master):
    subs = master.subs
    inputs = [{k: np.array([X0[int(k[1])]]) for k in s.inputs} for s in subs]
    master.initialize(0.0, inputs, states=[np.array([X0[i]]) for i in range(3)])


@pytest.mark.parametrize("scheme", ["jacobi", "gauss_seidel"])
@pytest.mark.parametrize("extrapolation", [0, 2])
def test_three_subsystems_iterate_to_monolithic(scheme, extrapolation):
    master = Master(chain(), scheme, "held", extrapolation=extrapolation, max_iterations=60,
                    tolerance=1e-13, acceleration=IQNILS(reuse=4))
    start(master)
    n = 50
    ref = monolithic(n)
    passes = []
    for i in range(n):
        rep = master.step(H)
        passes.append(rep.iterations)
        got = [s.z[1] for s in master.subs]
        np.testing.assert_allclose(got, ref[i], rtol=0, atol=1e-10 * np.abs(ref).max())
    assert np.mean(passes) < 6, passes


def test_explicit_three_subsystems_differ_from_monolithic():
    """Without iterations the schemes are not the monolithic step (the test above can fail)."""
    for scheme in ("jacobi", "gauss_seidel"):
        master = Master(chain(), scheme, "held")
        start(master)
        for _ in range(10):
            master.step(H)
        got = [s.z[1] for s in master.subs]
        assert np.max(np.abs(got - monolithic(10)[-1])) > 1e-6


def test_inputs_need_exactly_one_source():
    subs = chain() + [PointMass("m1", 1.0, ["m0"])]  # a second output m1.x
    with pytest.raises(ValueError, match="several"):
        Master(subs)
