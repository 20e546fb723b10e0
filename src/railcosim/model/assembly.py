"""Assemble a set of parts of a :class:`~railcosim.model.system.System` into one structure.

The same routine builds the monolithic system (all parts, no cut) and every co-simulated
subsystem (a subset of parts; the force elements joining it to the rest are *cut*).  For each
cut element the subsystem either *holds* it (role ``"X"``: it receives the partner tip's
kinematics ``u, u_dot``; the element's stiffness and damping act on the own tip, plus a load
``c (k u + d u_dot)``) or *receives its force* (role ``"T"``: load ``-c F`` on tip ``a``,
``+c F`` on tip ``b``).  DOFs are ordered by the parts' ``order_key`` so that the matrices
stay banded (rail nodes interleaved with sleepers, vehicle last).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .system import HertzContact, SpringDamper, System, Tip

ROLES = ("X", "T")


@dataclass
class CutSpring:
    """A cut linear element as seen from one side."""

    element: SpringDamper
    own: str  # "a" or "b": which tip lies in this subsystem
    role: str  # "X" (holds the element) or "T" (receives its force)
    vector: np.ndarray  # dense own-tip coefficient vector in the structure's DOF order

    @property
    def sign(self) -> float:
        """Sign of the element force on the own tip: ``-1`` on tip a, ``+1`` on tip b."""
        return -1.0 if self.own == "a" else 1.0


@dataclass
class ContactConfig:
    """A Hertz contact as seen from one structure (wheel and/or rail inside it)."""

    contact: HertzContact
    wheel: int  # index of the wheel DOF in the structure, -1 if outside
    rail: bool  # whether the rail is inside
    mode: int  # 0: Hertz evaluated here; 1: force prescribed (role T)


@dataclass
class Structure:
    """Assembled linear structure (DOF order of the kernel) with its contacts and cuts."""

    labels: list[str]
    M: sp.csr_matrix
    C: sp.csr_matrix
    K: sp.csr_matrix
    load: np.ndarray
    offsets: dict[str, tuple[int, np.ndarray]]  # part -> (offset in block order, permuted idx)
    contacts: list[ContactConfig] = field(default_factory=list)
    cut_springs: list[CutSpring] = field(default_factory=list)
    rail_x0: float = 0.0
    rail_L: float = 1.0
    rail_dofs: np.ndarray = field(default_factory=lambda: np.zeros((1, 4), np.int64))

    @property
    def n(self) -> int:
        return len(self.labels)

    def dofs(self, part: str) -> np.ndarray:
        """Indices (kernel order) of a part's DOFs, in the part's own order."""
        return self.offsets[part][1]

    def has(self, part: str) -> bool:
        return part in self.offsets

    def kinetic_energy(self, v: np.ndarray) -> float:
        """1/2 v^T M v (J)."""
        return 0.5 * float(v @ (self.M @ v))

    @property
    def energy_limit(self) -> float:
        """A kinetic energy no physical run reaches: the structure's weight falling 1 m (J)."""
        return float(abs(self.load).sum()) * 1.0 + 1.0

    def tip_vector(self, tip: Tip) -> np.ndarray:
        v = np.zeros(self.n)
        if tip.part is not None and tip.part in self.offsets:
            v[self.dofs(tip.part)[list(tip.dofs)]] = tip.coef
        return v


def _tip_inside(tip: Tip, parts: set[str]) -> bool | None:
    """True/False for a part tip, None for the ground (belongs to every side)."""
    return None if tip.part is None else tip.part in parts


def assemble(system: System, parts: list[str], roles: dict[str, str] | None = None) -> Structure:
    """Assemble ``parts`` of ``system``; ``roles[group]`` is the role of each cut element group.

    Raises ``ValueError`` when an element is cut and no role is given for its group.
    """
    roles = roles or {}
    pset = set(parts)
    unknown = pset - set(system.parts)
    if unknown:
        raise ValueError(f"unknown parts {sorted(unknown)}; known: {sorted(system.parts)}")
    ordered = [p for p in system.parts if p in pset]
    sizes = [system.parts[p].n for p in ordered]
    starts = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    n = int(starts[-1])
    keys = np.concatenate([system.parts[p].order_key for p in ordered])
    perm = np.argsort(keys, kind="stable")  # kernel index k <- block index perm[k]
    inv = np.empty(n, int)
    inv[perm] = np.arange(n)
    P = sp.csr_matrix((np.ones(n), (np.arange(n), perm)), shape=(n, n))

    def block(attr: str) -> sp.csr_matrix:
        return sp.block_diag([getattr(system.parts[p], attr) for p in ordered], format="csr")

    M, C, K = block("M"), block("C"), block("K")
    load = np.concatenate([system.parts[p].load for p in ordered])
    offsets = {p: (int(starts[i]), inv[starts[i] : starts[i + 1]]) for i, p in enumerate(ordered)}
    labels = [lab for p in ordered for lab in system.parts[p].labels]
    s = Structure([labels[i] for i in perm], P @ M @ P.T, P @ C @ P.T, P @ K @ P.T,
                  load[perm], offsets)

    rows, cols, kv, dv = [], [], [], []

    def add_outer(vec: np.ndarray, k: float, d: float) -> None:
        nz = np.nonzero(vec)[0]
        rows.append(np.repeat(nz, len(nz)))
        cols.append(np.tile(nz, len(nz)))
        outer = np.outer(vec[nz], vec[nz]).ravel()
        kv.append(k * outer)
        dv.append(d * outer)

    for el in system.springs:
        ina, inb = _tip_inside(el.a, pset), _tip_inside(el.b, pset)
        if not (ina or inb):
            continue
        if ina is False or inb is False:  # cut: exactly one tip inside
            role = roles.get(el.group)
            if role not in ROLES:
                raise ValueError(f"element group '{el.group}' is cut: give its role, one of {ROLES}")
            own = "a" if ina else "b"
            vec = s.tip_vector(el.a if own == "a" else el.b)
            s.cut_springs.append(CutSpring(el, own, role, vec))
            if role == "X":
                add_outer(vec, el.stiffness, el.damping)
            continue
        add_outer(s.tip_vector(el.a) - s.tip_vector(el.b), el.stiffness, el.damping)
    if rows:
        r, c = np.concatenate(rows), np.concatenate(cols)
        s.K = (s.K + sp.csr_matrix((np.concatenate(kv), (r, c)), shape=(n, n))).tocsr()
        s.C = (s.C + sp.csr_matrix((np.concatenate(dv), (r, c)), shape=(n, n))).tocsr()

    for ct in system.contacts:
        wheel_in, rail_in = ct.wheel.part in pset, ct.rail in pset
        if not (wheel_in or rail_in):
            continue
        mode = 0
        if wheel_in != rail_in:
            role = roles.get("contact")
            if role not in ROLES:
                raise ValueError(f"element group 'contact' is cut: give its role, one of {ROLES}")
            mode = 0 if role == "X" else 1
        wheel = int(s.dofs(ct.wheel.part)[ct.wheel.dofs[0]]) if wheel_in else -1
        s.contacts.append(ContactConfig(ct, wheel, rail_in, mode))
    for name, geo in system.rails.items():  # the rail of the contacts (inside or not)
        s.rail_x0, s.rail_L = geo.x0, geo.element_length
        s.rail_dofs = (s.dofs(name)[geo.element_dofs] if name in pset
                       else np.zeros((len(geo.element_dofs), 4))).astype(np.int64)
    return s
