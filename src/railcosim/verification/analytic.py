r"""Closed-form and independent reference solutions used to verify the physics.

All quantities are SI: lengths [m], forces [N], moduli [Pa], time [s].
Unless stated otherwise, displacements are positive in the direction of the
applied load (downward for a vertical wheel/track load).

Contents
--------
* Beam on a Winkler foundation (static point load, steady moving load).
* Elastic half-space: Boussinesq point load, rigid circular footing,
  transient Lamb/Pekeris problem (vertical step point load on the surface).
* Amplification matrix / spectral radius of the Newmark and HHT-alpha maps.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

__all__ = [
    "winkler_beta",
    "winkler_point_load",
    "winkler_point_moment",
    "critical_speed",
    "moving_load_steady_state",
    "boussinesq_surface",
    "rigid_circular_footing",
    "wave_speeds",
    "pekeris_vertical_step",
    "lamb_vertical_step",
    "newmark_amplification",
    "spectral_radius",
]


# --------------------------------------------------------------------------
# Beam on Winkler foundation
# --------------------------------------------------------------------------
def winkler_beta(EI, k):
    r"""Characteristic wavenumber :math:`\beta = (k / 4EI)^{1/4}` [1/m].

    EI: bending stiffness [N m^2]; k: foundation modulus [N/m^2] (force per
    unit beam length per unit deflection).
    """
    return (k / (4.0 * EI)) ** 0.25


def winkler_point_load(x, P, EI, k):
    r"""Static deflection of an infinite Euler-Bernoulli beam on a Winkler bed.

    Solves :math:`EI\,w'''' + k\,w = P\,\delta(x)`:

    .. math:: w(x) = \frac{P\beta}{2k} e^{-\beta|x|}
              (\cos\beta x + \sin\beta|x|), \qquad \beta=(k/4EI)^{1/4}.

    x: position relative to the load [m]; P: load [N]; EI [N m^2]; k [N/m^2].
    Returns w [m], positive in the load direction.

    Reference: Hetényi, M. (1946), *Beams on Elastic Foundation*, Univ. of
    Michigan Press, ch. II.
    """
    x = np.asarray(x, dtype=float)
    b = winkler_beta(EI, k)
    bx = b * np.abs(x)
    return P * b / (2.0 * k) * np.exp(-bx) * (np.cos(bx) + np.sin(bx))


def winkler_point_moment(x, P, EI, k):
    r"""Bending moment :math:`M=-EI\,w''` of :func:`winkler_point_load`.

    .. math:: M(x) = \frac{P}{4\beta} e^{-\beta|x|}(\cos\beta x - \sin\beta|x|)

    Returns M [N m]; positive = sagging (tension in the fibre on the side
    away from the load), so M(0) = P/(4β) > 0. Reference: Hetényi (1946).
    """
    x = np.asarray(x, dtype=float)
    b = winkler_beta(EI, k)
    bx = b * np.abs(x)
    return P / (4.0 * b) * np.exp(-bx) * (np.cos(bx) - np.sin(bx))


def critical_speed(EI, m, k):
    r"""Critical speed of a moving load on a beam on a Winkler foundation.

    .. math:: v_{cr} = (4 k EI / m^2)^{1/4}

    the minimum phase speed :math:`\sqrt{(EI\kappa^4+k)/(m\kappa^2)}` of free
    bending waves. EI [N m^2], m [kg/m], k [N/m^2]; returns [m/s].
    Reference: Frýba, L. (1999), *Vibration of Solids and Structures under
    Moving Loads*, 3rd ed., Thomas Telford (ch. "Infinite beam on elastic
    foundation").
    """
    return (4.0 * k * EI / m**2) ** 0.25


def moving_load_steady_state(x, P, v, EI, m, k, c=0.0):
    r"""Steady-state deflection under a constant moving load (moving frame).

    Beam equation :math:`EI w_{xxxx} + m w_{tt} + c w_t + k w = P\delta(x-vt)`;
    in the moving coordinate :math:`\xi = x - vt` (``x`` argument; positive
    *ahead* of the load, the load travels towards +ξ with speed v > 0):

    .. math:: EI w'''' + m v^2 w'' - c v w' + k w = P\delta(\xi),

    .. math:: w(\xi) = \frac{P}{2\pi}\int_{-\infty}^{\infty}
              \frac{e^{i\kappa\xi}\,d\kappa}{D(\kappa)},\qquad
              D(\kappa) = EI\kappa^4 - m v^2\kappa^2 - i c v\kappa + k.

    (The brief's form with :math:`+icv\kappa` is the same integral with ξ
    measured positive *behind* the load.) The integral is evaluated exactly
    by residues at the four roots κ_j of D: for ξ ≥ 0,
    :math:`w = iP\sum_{\Im\kappa_j>0} e^{i\kappa_j\xi}/D'(\kappa_j)`, for
    ξ < 0, :math:`w = -iP\sum_{\Im\kappa_j<0}(\dots)`. For c = 0 and
    v > v_cr the roots are real; they are assigned to a half plane by the
    limit c → 0⁺ (radiation condition: Im δκ ∝ κ/D'(κ)).
    For c = 0, v < v_cr this equals Frýba's closed form with α = v/v_cr:
    :math:`w = \frac{P\beta}{2k\sqrt{1-\alpha^2}} e^{-a\beta|\xi|}
    (\cos b\beta\xi + \tfrac{a}{b}\sin b\beta|\xi|)`,
    a = √(1−α²), b = √(1+α²).

    x: moving coordinate ξ [m]; P [N]; v [m/s] (≥ 0); EI [N m^2];
    m [kg/m]; k [N/m^2]; c: foundation viscous damping [N s/m^2].
    Returns w [m], positive in the load direction.
    Raises ValueError for c = 0 at v = v_cr (no steady state).

    Reference: Frýba (1999), see :func:`critical_speed`.
    """
    x = np.asarray(x, dtype=float)
    if v < 0 or c < 0:
        raise ValueError("v and c must be non-negative")
    if c == 0.0 and abs(v / critical_speed(EI, m, k) - 1.0) < 1e-9:
        raise ValueError("undamped load at the critical speed: unbounded response")
    poly = np.array([EI, 0.0, -m * v**2, -1j * c * v, k], dtype=complex)
    kap = np.roots(poly)
    dD = np.polyval(np.polyder(poly), kap)
    upper = kap.imag > 0.0
    real = np.abs(kap.imag) <= 1e-9 * np.abs(kap)
    upper[real] = (kap[real] / dD[real]).real > 0.0
    kap[real] = kap[real].real
    res = 1j * P / dD  # residue weights i P / D'(κ_j)
    ahead = np.exp(1j * np.multiply.outer(np.maximum(x, 0.0), kap[upper])) @ res[upper]
    behind = np.exp(1j * np.multiply.outer(np.minimum(x, 0.0), kap[~upper])) @ res[~upper]
    return np.where(x >= 0.0, ahead.real, -behind.real)


# --------------------------------------------------------------------------
# Elastic half-space: statics
# --------------------------------------------------------------------------
def boussinesq_surface(r, P, E, nu):
    r"""Surface deflection of an elastic half-space under a normal point load.

    .. math:: w(r) = \frac{P(1-\nu^2)}{\pi E r} = \frac{P(1-\nu)}{2\pi G r}

    r: distance from the load [m]; P [N]; E [Pa]; nu [-].
    Returns w [m], positive in the load direction (into the half-space).
    Reference: Boussinesq, J. (1885), *Application des potentiels...*;
    Johnson, K.L. (1985), *Contact Mechanics*, CUP, ch. 3.
    """
    r = np.asarray(r, dtype=float)
    return P * (1.0 - nu**2) / (np.pi * E * r)


def rigid_circular_footing(P, a, E, nu):
    r"""Settlement of a rigid circular footing (frictionless) on a half-space.

    .. math:: w = \frac{P(1-\nu^2)}{2aE}

    (contact pressure :math:`p(r)=P/(2\pi a\sqrt{a^2-r^2})`). P [N]; a: radius
    [m]; E [Pa]; nu [-]. Returns w [m] in the load direction.
    Reference: Boussinesq (1885); Johnson (1985), *Contact Mechanics*, ch. 3.
    """
    return P * (1.0 - nu**2) / (2.0 * a * E)


# --------------------------------------------------------------------------
# Elastic half-space: Lamb's problem (vertical step point load)
# --------------------------------------------------------------------------
def _rayleigh_cubic(nu):
    """Coefficients (highest first) of Q(u), u = (slowness · c_s)^2, and eta^2."""
    eta2 = (1.0 - 2.0 * nu) / (2.0 * (1.0 - nu))  # (c_s / c_p)^2
    q = np.array([-16.0 * (1.0 - eta2), 8.0 * (3.0 - 2.0 * eta2), -8.0, 1.0])
    return q, eta2


def wave_speeds(E, nu, rho):
    r"""P-, S- and Rayleigh-wave speeds (c_p, c_s, c_R) [m/s].

    :math:`c_s=\sqrt{G/\rho}`, :math:`c_p = c_s\sqrt{2(1-\nu)/(1-2\nu)}`;
    c_R is the root in (0, c_s) of
    :math:`(2-x)^2 = 4\sqrt{1-x\,c_s^2/c_p^2}\sqrt{1-x}`, x = (c_R/c_s)².
    E [Pa], nu in [0, 0.5), rho [kg/m^3]. For nu = 1/4: c_R = 0.9194 c_s.
    """
    if not 0.0 <= nu < 0.5:
        raise ValueError("nu must lie in [0, 0.5)")
    cs = np.sqrt(E / (2.0 * (1.0 + nu)) / rho)
    eta2 = (1.0 - 2.0 * nu) / (2.0 * (1.0 - nu))
    x = brentq(lambda x: (2.0 - x) ** 2 - 4.0 * np.sqrt(1.0 - eta2 * x) * np.sqrt(1.0 - x),
               0.5, 1.0 - 1e-15, xtol=1e-15, rtol=1e-15)
    return cs / np.sqrt(eta2), cs, cs * np.sqrt(x)


def lamb_vertical_step(t, r, P, E, nu, rho):
    r"""Vertical surface displacement for a vertical step point load P·H(t).

    Any 0 ≤ ν < 0.5. With τ = c_s t / r, η² = (c_s/c_p)² and
    :math:`Q(u)=1-8u+8(3-2\eta^2)u^2-16(1-\eta^2)u^3` (Rayleigh function,
    rationalised; its real root γ² > 1 gives c_R = c_s/γ), the
    Mooney/Verruijt integral representation

    .. math:: w = -\frac{P}{\pi^2 G r}\sum_{n=1,2}H(\tau-\sqrt{A_n})
              \,\mathrm{PV}\!\int_0^{\pi/2}\frac{N_n(u)}{Q(u)}d\theta,\quad
              u = A_n + (\tau^2-A_n)\sin^2\theta,

    with :math:`A_1=\eta^2, N_1=(1-2u)^2(u-\eta^2)` (P-wave part) and
    :math:`A_2=1, N_2=4u(u-\eta^2)(u-1)` (S-wave part), is integrated in
    closed form by partial fractions over the three (real or complex) roots
    u_j of Q, using
    :math:`\int_0^{\pi/2}\!d\theta/(p+\Delta\sin^2\theta)=\pi/(2\sqrt p\sqrt{p+\Delta})`
    (p = A_n − u_j; for the Rayleigh root and τ > γ, -Δ < p < 0 and the
    term is purely imaginary: its principal value, the real part, is 0):

    .. math:: w = -\frac{P}{2\pi G r}\sum_n H(\tau-\sqrt{A_n})
              \Big[\frac{N_n^{(3)}}{Q^{(3)}} + \sum_j
              \frac{N_n(u_j)/Q'(u_j)}{\sqrt{A_n-u_j}\sqrt{\tau^2-u_j}}\Big],

    (spurious real roots of Q lie below η²). Result: zero before the
    P-wave arrival t_p = r/c_p, a kink at the S arrival t_s = r/c_s, a
    (−∞, upward) singularity ∝ (γ²−τ²)^{-1/2} just before the Rayleigh
    arrival t_R = r/c_R, and exactly the Boussinesq value
    P(1−ν²)/(πEr) for t > t_R.

    t [s], r [m] (broadcast); P [N]; E [Pa]; rho [kg/m^3].
    Returns w [m], positive in the load direction (downward).

    References: Mooney, H.M. (1974), BSSA 64(2), 473-491; Verruijt, A.
    (2010), *An Introduction to Soil Dynamics*, Springer, §13.2;
    Kausel, E. (2013), Proc. R. Soc. A 469, 20120462. Cross-checked in the
    tests against an independent Laplace-Hankel transform solution.
    """
    t, r = np.broadcast_arrays(np.asarray(t, dtype=float), np.asarray(r, dtype=float))
    cs = wave_speeds(E, nu, rho)[1]
    G = E / (2.0 * (1.0 + nu))
    tau2 = (cs * t / r) ** 2
    q, eta2 = _rayleigh_cubic(nu)
    uj = np.roots(q).astype(complex)
    isreal = np.abs(uj.imag) < 1e-12
    uj[isreal] = uj[isreal].real
    dq = np.polyval(np.polyder(q), uj)
    parts = (
        (eta2, np.polymul(np.polymul([-2.0, 1.0], [-2.0, 1.0]), [1.0, -eta2])),
        (1.0, 4.0 * np.polymul(np.polymul([1.0, 0.0], [1.0, -eta2]), [1.0, -1.0])),
    )
    total = np.zeros(t.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        for A, N in parts:
            val = np.full(t.shape, N[0] / q[0], dtype=complex)
            for u, d in zip(uj, dq, strict=False):
                val = val + np.polyval(N, u) / d / (np.sqrt(A - u) * np.sqrt(tau2 - u))
            total += np.where(tau2 > A, val.real, 0.0)
    return -P / (2.0 * np.pi * G * r) * total


def pekeris_vertical_step(t, r, P, E, rho, nu=0.25):
    r"""Pekeris (1955) vertical surface displacement, step point load P·H(t).

    Explicit closed form for a Poisson solid (ν = 1/4, c_p = √3 c_s,
    c_R = c_s/γ with γ² = (3+√3)/4, c_R = 0.9194 c_s). With τ = c_s t/r:

    .. math:: w = \frac{P}{\pi G r}\,\bar w(\tau),\quad
        \bar w = \begin{cases} 0, & \tau < 1/\sqrt3,\\
        \frac{1}{32}\Big[6-\frac{\sqrt3}{\sqrt{\tau^2-1/4}}
          +\frac{\sqrt{3\sqrt3-5}}{\sqrt{\tau^2-(3-\sqrt3)/4}}
          -\frac{\sqrt{3\sqrt3+5}}{\sqrt{\gamma^2-\tau^2}}\Big],
          & 1/\sqrt3<\tau<1,\\
        \frac{1}{16}\Big[6-\frac{\sqrt{3\sqrt3+5}}{\sqrt{\gamma^2-\tau^2}}\Big],
          & 1<\tau<\gamma,\\
        \frac{3}{8}, & \tau>\gamma,\end{cases}

    so w → P(1−ν²)/(πEr) = 3P/(8πGr) (Boussinesq) after the Rayleigh arrival.
    t [s], r [m]; P [N]; E [Pa]; rho [kg/m^3]. Returns w [m], positive in the
    load direction (downward). For ν ≠ 1/4 this delegates to
    :func:`lamb_vertical_step`.

    Reference: Pekeris, C.L. (1955), "The seismic surface pulse", PNAS 41,
    469-480; Mooney (1974), BSSA 64(2), 473-491.
    """
    if nu != 0.25:
        return lamb_vertical_step(t, r, P, E, nu, rho)
    t, r = np.broadcast_arrays(np.asarray(t, dtype=float), np.asarray(r, dtype=float))
    G = E / 2.5
    tau2 = (np.sqrt(G / rho) * t / r) ** 2
    s3 = np.sqrt(3.0)
    gam2 = (3.0 + s3) / 4.0
    with np.errstate(divide="ignore", invalid="ignore"):
        ray = np.sqrt(3.0 * s3 + 5.0) / np.sqrt(gam2 - tau2)
        early = (6.0 - s3 / np.sqrt(tau2 - 0.25)
                 + np.sqrt(3.0 * s3 - 5.0) / np.sqrt(tau2 - (3.0 - s3) / 4.0) - ray) / 32.0
        wbar = np.select([tau2 <= 1.0 / 3.0, tau2 < 1.0, tau2 < gam2],
                         [0.0, early, (6.0 - ray) / 16.0], 3.0 / 8.0)
    return P / (np.pi * G * r) * wbar


# --------------------------------------------------------------------------
# Time integration: Newmark / HHT-alpha
# --------------------------------------------------------------------------
def newmark_amplification(omega_dt, beta, gamma, alpha=0.0, xi=0.0):
    r"""Amplification matrix of the Newmark / HHT-α step for a damped SDOF.

    Oscillator :math:`\ddot x + 2\xi\omega\dot x + \omega^2 x = 0`, step h,
    Ω = ωh, state :math:`y_n = [x_n,\ h v_n,\ h^2 a_n]`, map
    :math:`y_{n+1} = A(\Omega)\,y_n` from

    .. math::
        x_{n+1} &= x_n + h v_n + h^2[(\tfrac12-\beta)a_n + \beta a_{n+1}],\\
        v_{n+1} &= v_n + h[(1-\gamma)a_n + \gamma a_{n+1}],\\
        a_{n+1} &+ (1+\alpha)(2\xi\omega v_{n+1} + \omega^2 x_{n+1})
                 - \alpha(2\xi\omega v_n + \omega^2 x_n) = 0.

    α = 0 is Newmark; HHT-α uses α ∈ [−1/3, 0], β = (1−α)²/4, γ = ½−α.
    omega_dt: Ω [-], scalar or array (shape S); returns A with shape S+(3, 3).
    For α = 0 one eigenvalue is 0 (a_n is slaved to x_n, v_n).

    References: Newmark, N.M. (1959), J. Eng. Mech. Div. ASCE 85(EM3),
    67-94; Hilber, H.M., Hughes, T.J.R., Taylor, R.L. (1977), Earthq. Eng.
    Struct. Dyn. 5, 283-292; Hughes, T.J.R. (1987), *The Finite Element
    Method*, ch. 9.
    """
    W = np.asarray(omega_dt, dtype=float)[..., None, None]
    one, zero = np.ones_like(W), np.zeros_like(W)
    d, s = 2.0 * xi * W, W**2  # h*2ξω and (ωh)^2
    row = lambda *a: np.concatenate(a, axis=-1)
    lhs = np.concatenate([row(one, zero, -beta * one),
                          row(zero, one, -gamma * one),
                          row((1 + alpha) * s, (1 + alpha) * d, one)], axis=-2)
    rhs = np.concatenate([row(one, one, (0.5 - beta) * one),
                          row(zero, one, (1 - gamma) * one),
                          row(alpha * s, alpha * d, zero)], axis=-2)
    return np.linalg.solve(lhs, rhs)


def spectral_radius(omega_dt, beta, gamma, alpha=0.0, xi=0.0):
    r"""Spectral radius ρ(A) = max_i |λ_i(A)| of :func:`newmark_amplification`.

    ρ ≤ 1 means stability; ρ < 1 at large Ω is numerical dissipation. For
    HHT-α (β = (1−α)²/4, γ = ½−α, ξ = 0):
    :math:`\rho_\infty = \lim_{\Omega\to\infty}\rho = (1+\alpha)/(1-\alpha)
    = (1-|\alpha|)/(1+|\alpha|)`. Same arguments as the matrix function.
    """
    A = newmark_amplification(omega_dt, beta, gamma, alpha, xi)
    return np.abs(np.linalg.eigvals(A)).max(axis=-1)
