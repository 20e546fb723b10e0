"""Linear one-macro-step map of the sleeper/soil co-simulation, reduced to one sleeper on one
footing (issue 11, requirement 10; ``docs/soft_soil_jacobi.md``).

    python benchmarks/sleeper_footing_map.py [--H 1e-3]

Upper: the sleeper (mass m_s) between the railpad (k_p, d_p; the rail held fixed) and the
ballast (k_b, d_b), integrated exactly over the macro step (matrix exponential: the paper's
micro-step 1e-6 s).  Lower: the footing as Lysmer's analog of a rigid disc of the half
sleeper's area on the soil (mass m_f, dashpot c_f, spring k_f), integrated by HHT-alpha with
``n_soil`` steps per macro step under the ballast force held over it (as ``SoilSubsystem``).
Coupling at the ballast: X-T (the soil receives the force; feed-through ``held`` or
``exchange``), T-X (the soil holds the ballast and receives the sleeper's motion) or X-X.
Prints the spectral radius rho of the map and its most oscillating eigenvalue per choice.
"""
from __future__ import annotations

import argparse
import math

import numpy as np
from scipy.linalg import expm

# the paper's track (Table 1) per rail, the soft soil (E = 10 MPa, nu = 0.25, rho = 1540)
M_S, K_P, D_P, K_B, D_B = 90.84, 180e6, 28e3, 25.5e6, 40e3
E, NU, RHO, BETA_R = 10e6, 0.25, 1540.0, 4e-4
AREA = 2.6 * 0.25 / 2  # m^2: the half sleeper under one rail


def lysmer(area: float = AREA, young: float = E) -> tuple[float, float, float]:
    """(m_f, c_f, k_f) of Lysmer's analog for a rigid disc of ``area`` on a half-space (half
    of the whole disc of twice the area: one rail's share); Lysmer & Richart 1966."""
    g = young / (2 * (1 + NU))
    r = math.sqrt(2 * area / math.pi)
    k = 4 * g * r / (1 - NU)
    c = 3.4 * r**2 * math.sqrt(g * RHO) / (1 - NU)
    m = 0.27 * RHO * r**3 / (1 - NU)
    return m / 2, c / 2, k / 2


def sleeper_step(H: float, receives: str) -> np.ndarray:
    """Exact map of the sleeper state (x, v) and its held input over H: ``receives`` "X" (the
    footing's x_b, v_b: the ballast is here) or "T" (the ballast force F, upward on it)."""
    if receives == "X":
        k, d = K_P + K_B, D_P + D_B
        B = np.array([[0, 0], [K_B / M_S, D_B / M_S]])
    else:
        k, d = K_P, D_P
        B = np.array([[0], [-1 / M_S]])
    A = np.array([[0, 1], [-k / M_S, -d / M_S]])
    n_in = B.shape[1]
    big = np.zeros((2 + n_in, 2 + n_in))
    big[:2, :2], big[:2, 2:] = A, B
    return expm(big * H)[:2]  # (2, 2 + n_in): [x, v] <- [x, v, inputs]


def footing_step(H: float, n_soil: int, alpha: float, m: float, c: float, k: float,
                 receives: str) -> np.ndarray:
    """HHT-alpha map of the footing state (x_b, v_b, a_b) over H in ``n_soil`` steps with the
    held input: "T" the force F (down), "X" the sleeper's x, v (the ballast is here)."""
    beta, gamma = (1 - alpha) ** 2 / 4, 0.5 - alpha
    c_t, k_t = c + BETA_R * k, k  # Rayleigh: C = beta K (soil matrix only)
    if receives == "X":
        c_t, k_t = c_t + D_B, k_t + K_B
        load = np.array([K_B, D_B])  # f = k_b x + d_b v
    else:
        load = np.array([1.0])
    dt = H / n_soil
    n_in = load.size
    # unknown a1; x1 = x0 + dt v0 + dt^2 ((1/2 - beta) a0 + beta a1); v1 = v0 + dt ((1-g) a0 + g a1)
    # m a1 + (1+alpha)(c v1 + k x1) - alpha (c v0 + k x0) = f (held: f_{n+1} = f_n)
    S = np.zeros((3 + n_in, 3 + n_in))
    S[3:, 3:] = np.eye(n_in)
    lhs = m + (1 + alpha) * (gamma * dt * c_t + beta * dt**2 * k_t)
    # a1 = (f - (1+alpha) [c (v0 + dt (1-g) a0) + k (x0 + dt v0 + dt^2 (1/2-b) a0)]
    #         + alpha (c v0 + k x0)) / lhs
    row_a = np.zeros(3 + n_in)
    row_a[0] = (-(1 + alpha) * k_t + alpha * k_t) / lhs
    row_a[1] = (-(1 + alpha) * (c_t + dt * k_t) + alpha * c_t) / lhs
    row_a[2] = -(1 + alpha) * (c_t * dt * (1 - gamma) + k_t * dt**2 * (0.5 - beta)) / lhs
    row_a[3:] = load / lhs
    S[2] = row_a
    S[0] = np.r_[1, dt, dt**2 * (0.5 - beta), np.zeros(n_in)] + dt**2 * beta * row_a
    S[1] = np.r_[0, 1, dt * (1 - gamma), np.zeros(n_in)] + dt * gamma * row_a
    return np.linalg.matrix_power(S, n_soil)[:3]


def macro_map(H: float, scheme: str, coupling: str, feedthrough: str, n_soil: int = 1,
              alpha: float = -0.05, footing=None) -> np.ndarray:
    """One macro step of w = (x, v, x_b, v_b, a_b, held inputs) (columns: unit states)."""
    m, c, k = footing or lysmer()
    soil_in = "T" if coupling == "X-T" else "X"
    track_in = "T" if coupling == "T-X" else "X"
    Su, Sl = sleeper_step(H, track_in), footing_step(H, n_soil, alpha, m, c, k, soil_in)

    def force(w, x_b, v_b):  # ballast force from the sleeper state and footing motion
        return K_B * (w[0] - x_b) + D_B * (w[1] - v_b)

    def step(w):
        x, v, xb, vb, ab = w[:5]
        u_t, u_s = w[5:7], w[7:9]  # held inputs of track (x_b, v_b | F) and soil (F | x, v)
        track_inp = u_t if track_in == "X" else u_t[:1]
        soil_inp = u_s[:1] if soil_in == "T" else u_s
        zs = Su @ np.r_[x, v, track_inp]
        if scheme == "gauss_seidel":  # upper first: the soil gets the fresh values at t + H
            soil_inp = (np.array([force(zs, u_t[0], u_t[1])]) if soil_in == "T"
                        else zs)
        zf = Sl @ np.r_[xb, vb, ab, soil_inp]
        # exchange at t + H
        new_t = (zf[:2] if track_in == "X" else
                 np.array([force(zs, zf[0], zf[1]), 0.0]))
        if soil_in == "T":
            kin = zf[:2] if (feedthrough == "exchange" or scheme == "gauss_seidel") else u_t
            new_s = np.array([force(zs, kin[0], kin[1]), 0.0])
        else:
            new_s = zs.copy()
        return np.r_[zs, zf, new_t, new_s]

    n = 9
    return np.array([step(e) for e in np.eye(n)]).T


def describe(J: np.ndarray, H: float) -> tuple[float, float]:
    """Spectral radius rho of the map and the frequency [Hz] of its dominant eigenvalue."""
    lam = np.linalg.eigvals(J)
    z = lam[np.argmax(np.abs(lam))]
    return float(abs(z)), float(abs(np.angle(z)) / (2 * np.pi * H))


CHOICES = [
    ("Jacobi X-T exchange (ours)", dict(scheme="jacobi", coupling="X-T", feedthrough="exchange")),
    ("Jacobi X-T held", dict(scheme="jacobi", coupling="X-T", feedthrough="held")),
    ("Gauss-Seidel X-T", dict(scheme="gauss_seidel", coupling="X-T", feedthrough="held")),
    ("Jacobi X-T exchange, soil step H/10", dict(scheme="jacobi", coupling="X-T",
                                                 feedthrough="exchange", n_soil=10)),
    ("Jacobi X-T held, soil step H/10", dict(scheme="jacobi", coupling="X-T",
                                             feedthrough="held", n_soil=10)),
    ("Jacobi X-T exchange, Newmark (alpha 0)", dict(scheme="jacobi", coupling="X-T",
                                                    feedthrough="exchange", alpha=0.0)),
    ("Jacobi T-X (soil holds the ballast)", dict(scheme="jacobi", coupling="T-X",
                                                  feedthrough="exchange")),
    ("Jacobi X-X", dict(scheme="jacobi", coupling="X-X", feedthrough="exchange")),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--H", type=float, default=1e-3)
    a = ap.parse_args()
    m, c, k = lysmer()
    print(f"footing (Lysmer, one rail): m_f = {m:.1f} kg, c_f = {c:.4g} N s/m, k_f = {k:.4g} N/m;"
          f" H = {a.H:g} s")
    half = lysmer(AREA / 2)
    print(f"half footing (1.3 m x 0.25 m whole sleeper): m_f = {half[0]:.1f} kg, "
          f"c_f = {half[1]:.4g} N s/m, k_f = {half[2]:.4g} N/m")
    print("| choice | rho, frequency | half footing: rho, frequency |")
    print("|---|---|---|")
    for name, kw in CHOICES:
        cells = [describe(macro_map(a.H, footing=fo, **kw), a.H) for fo in ((m, c, k), half)]
        print(f"| {name} | " + " | ".join(f"{r:.3f}, {f:.0f} Hz" for r, f in cells) + " |")
    print("\nfooting dashpot c_f / c_f(Lysmer) -> rho: Jacobi exchange, Jacobi held, Gauss-Seidel")
    for fc in (0.3, 0.5, 0.7, 0.9, 1.0, 1.5, 2.0):
        cells = [describe(macro_map(a.H, footing=(m, c * fc, k), **kw), a.H)
                 for _, kw in CHOICES[:3]]
        print(f"{fc:4.1f}: " + ", ".join(f"{r:.3f} ({f:.0f} Hz)" for r, f in cells))

if __name__ == "__main__":
    main()
