"""A mechanical system as *parts* joined by *force elements*.

A part owns degrees of freedom with constant mass, damping and stiffness matrices and a
constant load (its weight).  A force element joins two *tips*; a tip is a linear combination
``c . q`` of one part's DOFs, or the rigid ground.  The element's compression is
``delta = tip_a - tip_b`` (tip ``a`` above tip ``b``; displacements positive downward) and its
force ``f(delta, delta_dot)`` is positive in compression: it pushes tip ``a`` up (``-f``) and
tip ``b`` down (``+f``).

Linear spring–dampers (railpads, ballast, suspensions): ``f = k delta + d delta_dot``.
Hertz contacts: tip ``a`` is a wheel DOF, tip ``b`` the rail deflection under the moving wheel,
``f = K_Hz max(delta, 0)^(3/2)``.

The monolithic system and every co-simulated subsystem are assembled from the same ``System``
(:mod:`railcosim.cosim.split`), so that differences between them come from the coupling alone.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np
import scipy.sparse as sp


@dataclass(frozen=True)
class Tip:
    """``value = coef . q[part][dofs]``; ``part=None`` is the rigid ground (always zero)."""

    part: str | None
    dofs: tuple[int, ...] = ()
    coef: tuple[float, ...] = ()


GROUND = Tip(None)


@dataclass
class Part:
    """DOFs of one body or structure. ``order_key[i]`` sorts DOFs to keep matrices banded."""

    name: str
    labels: list[str]
    M: sp.spmatrix
    C: sp.spmatrix
    K: sp.spmatrix
    load: np.ndarray
    order_key: np.ndarray  # float, one per DOF

    @property
    def n(self) -> int:
        return len(self.labels)


@dataclass(frozen=True)
class SpringDamper:
    """Linear spring–damper between two tips (N/m, N s/m)."""

    group: str  # e.g. "railpad", "ballast", "primary", "secondary"
    index: int
    a: Tip
    b: Tip
    stiffness: float
    damping: float


@numba.njit(cache=True)
def hertz_force(K: float, delta: float) -> float:
    """Hertz contact force ``K max(delta, 0)^(3/2)`` [N] at compression ``delta`` [m]."""
    return K * max(delta, 0.0) ** 1.5


def hertz_compression(K, force):
    """Compression ``(max(F, 0) / K)^(2/3)`` [m] at which the Hertz law carries ``force`` [N]
    (the inverse of :func:`hertz_force`; arrays element-wise)."""
    return (np.maximum(force, 0.0) / K) ** (2 / 3)


@dataclass(frozen=True)
class HertzContact:
    """Wheel/rail Hertz contact; the wheel is at ``x = x0 + speed * t`` on the rail."""

    index: int
    wheel: Tip
    rail: str  # name of the rail part
    x0: float  # m
    speed: float  # m/s
    hertz_constant: float  # N/m^1.5


@dataclass
class RailGeometry:
    """Nodes and elements of a rail part: ``element_dofs[e]`` = local [w1, th1, w2, th2]."""

    x_nodes: np.ndarray
    element_dofs: np.ndarray  # (n_elements, 4) int

    @property
    def x0(self) -> float:
        return float(self.x_nodes[0])

    @property
    def element_length(self) -> float:
        return float(self.x_nodes[1] - self.x_nodes[0])


@dataclass
class System:
    parts: dict[str, Part] = field(default_factory=dict)
    springs: list[SpringDamper] = field(default_factory=list)
    contacts: list[HertzContact] = field(default_factory=list)
    rails: dict[str, RailGeometry] = field(default_factory=dict)

    def add_part(self, part: Part) -> None:
        if part.name in self.parts:
            raise ValueError(f"duplicate part name {part.name!r}")
        self.parts[part.name] = part

    def spring_group(self, group: str) -> list[SpringDamper]:
        return [s for s in self.springs if s.group == group]

    def total_weight(self) -> float:
        """Sum of all part loads (N, downward positive) — the weight for a gravity-only system."""
        return float(sum(p.load.sum() for p in self.parts.values()))
