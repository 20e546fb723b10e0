"""The master checked exactly: two-mass oscillator split at its spring-damper.

Masses m1 (upper, tip a) and m2 (lower, tip b, on a ground spring k2) joined by (k, d).  Each
subsystem makes one Newmark step per macro step, so its one-step map is linear,
``z' = P z + Q u`` with ``z = (x, v, a)`` and the held input ``u``.  The closed-form
amplification matrix of each scheme (Jacobi / Gauss–Seidel, X–X / X–T, held / exchange
feed-through) is built here independently of the master; the master's trajectory must equal
its powers to roundoff.
"""
import numpy as np
import pytest
import scipy.sparse as sp

from railcosim.cosim.master import Master
from railcosim.cosim.structural import StructuralSubsystem
from railcosim.model.system import GROUND, Part, SpringDamper, System, Tip

m1, m2, k, d, k2 = 2.0, 3.0, 400.0, 1.5, 900.0
H = 0.02


def two_mass(damping: float = d) -> System:
    s = System()
    for name, m, key in (("m1", m1, 0.0), ("m2", m2, 1.0)):
        z = sp.csr_matrix((1, 1))
        s.add_part(Part(name, [name], sp.csr_matrix([[m]]), z, z, np.zeros(1), np.array([key])))
    s.springs.append(SpringDamper("spring", 0, Tip("m1", (0,), (1.0,)), Tip("m2", (0,), (1.0,)),
                                  k, damping))
    s.springs.append(SpringDamper("ground", 0, Tip("m2", (0,), (1.0,)), GROUND, k2, 0.0))
    return s


def newmark_map(m, c, kk, dt, beta=0.25, gamma=0.5):
    """One Newmark step of m a + c v + kk x = f (f at the new time): z' = P z + q f."""
    a0, a1 = 1 / (beta * dt**2), gamma / (beta * dt)
    a2, a3 = 1 / (beta * dt), 1 / (2 * beta) - 1
    a4, a5 = gamma / beta - 1, dt * (gamma / (2 * beta) - 1)
    A = kk + a1 * c + a0 * m
    # x' = (f + m (a0 x + a2 v + a3 a) + c (a1 x + a4 v + a5 a)) / A
    X = np.array([m * a0 + c * a1, m * a2 + c * a4, m * a3 + c * a5]) / A
    xq = 1 / A
    # a' = a0 (x' - x) - a2 v - a3 a ; v' = v + dt ((1 - gamma) a + gamma a')
    Arow = a0 * X - np.array([a0, a2, a3])
    aq = a0 * xq
    Vrow = np.array([0.0, 1.0, dt * (1 - gamma)]) + dt * gamma * Arow
    vq = dt * gamma * aq
    return np.array([X, Vrow, Arow]), np.array([xq, vq, aq])


def scheme_matrix(scheme, coupling, feedthrough):
    """Amplification of w = (z1, z2, held inputs) over one macro step."""
    # subsystem 1 (X role): m1 a + d v + k x = k u + d u_dot,  u = (x2, v2)
    P1, q1 = newmark_map(m1, d, k, H)
    Q1 = np.outer(q1, [k, d])  # load k u + d u_dot
    if coupling == "X-X":
        P2, q2 = newmark_map(m2, d, k + k2, H)
        Q2 = np.outer(q2, [k, d])
        out1 = np.array([[1.0, 0, 0], [0, 1.0, 0]])  # sends (x1, v1)
        E1 = np.zeros((2, 2))
    else:  # lower receives the force f = k (x1 - u) + d (v1 - u_dot) on tip b: +f
        P2, q2 = newmark_map(m2, 0.0, k2, H)
        Q2 = q2[:, None]
        out1 = np.array([[k, d, 0.0]])
        E1 = np.array([[-k, -d]])  # feed-through of the held (x2, v2)
    out2 = np.array([[1.0, 0, 0], [0, 1.0, 0]])  # lower sends (x2, v2)
    n1 = out1.shape[0]
    # state w = [z1 (3), z2 (3), u1 (2) held by 1, u2 (n1) held by 2]
    n = 6 + 2 + n1
    Z1, Z2, U1, U2 = slice(0, 3), slice(3, 6), slice(6, 8), slice(8, 8 + n1)
    T = np.zeros((n, n))
    T[Z1, Z1], T[Z1, U1] = P1, Q1
    if scheme == "jacobi":
        T[Z2, Z2], T[Z2, U2] = P2, Q2
        T[U1, Z2] = out2 @ P2       # new u1 = kinematics of 2 at t + H
        T[U1, U2] = out2 @ Q2
        # new u2 = out1 z1' + E1 (held u1 or the new u1)
        T[U2, Z1], T[U2, U1] = out1 @ P1, out1 @ Q1
        if feedthrough == "held":
            T[U2, U1] += E1
        else:
            T[U2] += E1 @ T[U1]
    else:  # Gauss-Seidel, 1 first: u2 = out1 z1' + E1 u1 (held = freshest), then 2 steps
        T[U2, Z1], T[U2, U1] = out1 @ P1, out1 @ Q1 + E1
        T[Z2, Z2] = P2
        T[Z2] += Q2 @ T[U2]
        T[U1] = out2 @ T[Z2]
    return T


@pytest.mark.parametrize("scheme, coupling, feedthrough", [
    ("jacobi", "X-X", "held"), ("jacobi", "X-T", "held"), ("jacobi", "X-T", "exchange"),
    ("gauss_seidel", "X-X", "held"), ("gauss_seidel", "X-T", "exchange"),
])
def test_master_matches_closed_form_amplification(scheme, coupling, feedthrough):
    system = two_mass()
    lower_role = "X" if coupling == "X-X" else "T"
    upper = StructuralSubsystem("upper", system, ("m1",), "spring", "X", lower_role, dt_max=H)
    lower = StructuralSubsystem("lower", system, ("m2",), "spring", lower_role, "X", dt_max=H)
    master = Master([upper, lower], scheme, feedthrough)
    x0 = [np.array([0.01]), np.array([-0.02])]
    u1 = {"spring.b.x": x0[1], "spring.b.v": np.zeros(1)}
    u2 = ({"spring.a.x": x0[0], "spring.a.v": np.zeros(1)} if coupling == "X-X"
          else {"spring.force": np.array([k * (x0[0][0] - x0[1][0])])})
    master.initialize(0.0, [u1, u2], states=x0)
    # consistent initial accelerations for the closed form (the subsystems start at rest with a = 0)
    T = scheme_matrix(scheme, coupling, feedthrough)
    w = np.concatenate([[x0[0][0], 0, 0], [x0[1][0], 0, 0], [x0[1][0], 0.0],
                        [x0[0][0], 0.0] if coupling == "X-X" else [k * (x0[0][0] - x0[1][0])]])
    for _ in range(40):
        master.step(H)
        w = T @ w
        got = [upper.integ.x[0], upper.integ.v[0], lower.integ.x[0], lower.integ.v[0]]
        want = [w[0], w[1], w[3], w[4]]
        assert np.allclose(got, want, rtol=1e-10, atol=1e-13)


def test_amplification_shows_jacobi_xt_held_least_stable():
    """At this H the Jacobi X-T 'held' map is unstable while GS X-T and Jacobi X-T 'exchange'
    are not (the same ordering the vehicle/track results show)."""
    rho = {key: max(abs(np.linalg.eigvals(scheme_matrix(*key)))) for key in
           [("jacobi", "X-T", "held"), ("jacobi", "X-T", "exchange"),
            ("gauss_seidel", "X-T", "exchange")]}
    assert rho[("jacobi", "X-T", "held")] > 1.0
    assert rho[("jacobi", "X-T", "held")] > rho[("jacobi", "X-T", "exchange")]
    assert rho[("jacobi", "X-T", "held")] > rho[("gauss_seidel", "X-T", "exchange")]
