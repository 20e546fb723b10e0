"""Euler–Bernoulli beam elements with Hermite cubic shape functions.

Each node carries a vertical deflection ``w`` (m, positive downward) and a rotation
``theta = dw/dx`` (rad).  Element DOF order: ``[w1, theta1, w2, theta2]``.
References: Przemieniecki, *Theory of Matrix Structural Analysis* (1968), §5 and §11.
"""
from __future__ import annotations

import numpy as np


def hermite_shape(xi: np.ndarray | float, length: float) -> np.ndarray:
    """Hermite cubic shape functions at local coordinate ``xi = (x - x1) / L`` in [0, 1].

    ``w(xi) = N1 w1 + N2 theta1 + N3 w2 + N4 theta2`` with
    ``N1 = 1 - 3xi^2 + 2xi^3``, ``N2 = L (xi - 2xi^2 + xi^3)``, ``N3 = 3xi^2 - 2xi^3``,
    ``N4 = L (xi^3 - xi^2)``.  Returns an array of shape ``(..., 4)``.
    """
    xi2, xi3 = xi * xi, xi * xi * xi
    values = (1 - 3 * xi2 + 2 * xi3, length * (xi - 2 * xi2 + xi3), 3 * xi2 - 2 * xi3,
              length * (xi3 - xi2))
    if np.ndim(xi) == 0:
        return np.array(values, dtype=float)
    return np.stack(values, axis=-1)


def stiffness(EI: float, length: float) -> np.ndarray:
    """Element bending stiffness matrix (N/m, N/rad, N m/rad), 4 x 4."""
    L = length
    return EI / L**3 * np.array(
        [[12, 6 * L, -12, 6 * L], [6 * L, 4 * L * L, -6 * L, 2 * L * L],
         [-12, -6 * L, 12, -6 * L], [6 * L, 2 * L * L, -6 * L, 4 * L * L]]
    )


def consistent_mass(mass_per_length: float, length: float) -> np.ndarray:
    """Consistent element mass matrix ``m L / 420 [...]`` (kg, kg m, kg m^2), 4 x 4."""
    L = length
    return mass_per_length * L / 420.0 * np.array(
        [[156, 22 * L, 54, -13 * L], [22 * L, 4 * L * L, 13 * L, -3 * L * L],
         [54, 13 * L, 156, -22 * L], [-13 * L, -3 * L * L, -22 * L, 4 * L * L]]
    )


def uniform_load(q: float, length: float) -> np.ndarray:
    """Consistent nodal loads of a uniform load ``q`` (N/m, downward positive)."""
    L = length
    return q * np.array([L / 2, L * L / 12, L / 2, -L * L / 12])
