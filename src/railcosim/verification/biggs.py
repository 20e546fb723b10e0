"""Independent reference of Biggs' vehicle crossing a simply supported beam (the problem of
:mod:`railcosim.model.bridge`), by modal superposition — no railcosim assembly or integrator.

The beam deflection is ``w(x, t) = sum_n q_n(t) sin(n pi x / L)`` over the first ``modes``
sine modes of the pinned–pinned Euler–Bernoulli beam (``omega_n = (n pi / L)^2 sqrt(EI / m)``,
modal mass ``m L / 2``); with the wheel at ``x = v t``, the Hertz force
``F = K_Hz max(z_w - w(v t), 0)^(3/2)`` and the suspension force
``F_s = k_s (z_b - z_w) + c_s (z_b' - z_w')`` (downward positive)::

    M z_b'' = M g - F_s,     m z_w'' = m g + F_s - F,
    q_n'' + omega_n^2 q_n = 2 F sin(n pi v t / L) / (m_beam L),

from the vehicle's static equilibrium at x = 0 (the beam straight and at rest), integrated by
``scipy.integrate.solve_ivp`` (DOP853) to a tight tolerance.
"""
from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from ..model.parameters import GRAVITY


def biggs_modal(p, t_eval: np.ndarray, modes: int = 20, rtol: float = 1e-11,
                atol: float = 1e-15) -> dict[str, np.ndarray]:
    """Series at ``t_eval`` (within the crossing) of the
    :class:`~railcosim.model.bridge.BiggsParams` ``p``: ``midspan`` (beam deflection at L/2),
    ``body``, ``wheel`` (m) and ``contact_force`` (N)."""
    L, v, g = p.span, p.speed, GRAVITY
    M, m, ks, cs, K = (p.body_mass, p.wheel_mass, p.suspension_stiffness,
                       p.suspension_damping, p.hertz_constant)
    k = np.arange(1, modes + 1) * np.pi / L
    omega2 = p.beam.EI * k**4 / p.beam.mass_per_length
    modal = 2.0 / (p.beam.mass_per_length * L)

    def forces(t, y):
        phi = np.sin(k * v * t)
        F = K * max(y[1] - phi @ y[4:4 + modes], 0.0) ** 1.5
        return phi, F, ks * (y[0] - y[1]) + cs * (y[2] - y[3])

    def rhs(t, y):
        phi, F, Fs = forces(t, y)
        return np.concatenate([y[2:4], [g - Fs / M, g + (Fs - F) / m], y[4 + modes:],
                               -omega2 * y[4:4 + modes] + modal * F * phi])

    zw = ((M + m) * g / K) ** (2.0 / 3.0)  # static Hertz compression over the support
    y0 = np.zeros(4 + 2 * modes)
    y0[:2] = zw + M * g / ks, zw
    sol = solve_ivp(rhs, (0.0, float(t_eval[-1])), y0, method="DOP853", t_eval=t_eval,
                    rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"biggs_modal: {sol.message}")
    y = sol.y
    mid = np.sin(k * L / 2) @ y[4:4 + modes]
    force = np.array([forces(t, y[:, j])[1] for j, t in enumerate(sol.t)])
    return {"time": sol.t, "midspan": mid, "body": y[0], "wheel": y[1], "contact_force": force}
