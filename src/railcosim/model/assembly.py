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
    dofs: np.ndarray  # the own tip's DOFs in the structure's order
    coef: np.ndarray  # and their coefficients
    n: int  # number of DOFs of the structure

    @property
    def vector(self) -> np.ndarray:
        """Dense own-tip coefficient vector (length ``n``)."""
        v = np.zeros(self.n)
        v[self.dofs] = self.coef
        return v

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


def _tip_inside(tip: Tip, parts: set[str]) -> bool | None:
    """True/False for a part tip, None for the ground (belongs to every side)."""
    return None if tip.part is None else tip.part in parts


def _outer_entries(terms: np.ndarray, inv: np.ndarray, k: np.ndarray,
                   d: np.ndarray) -> tuple[np.ndarray, ...]:
    """COO entries ``(rows, cols, K, C)`` of ``sum_e k_e v_e v_e^T`` and ``sum_e d_e v_e v_e^T``.

    ``terms = [element, DOF in block order, coefficient]`` (3, n_terms): ``v_e`` is the sum of
    the terms of element ``e`` (mapped to the kernel order by ``inv``).  Each element's entries
    come in row-major order of its non-zero DOFs, ascending.  Cost linear in the terms.
    """
    el, dof, coef = terms[0].astype(np.int64), inv[terms[1].astype(np.int64)], terms[2]
    order = np.lexsort((dof, el))
    el, dof, coef = el[order], dof[order], coef[order]
    first = np.flatnonzero(np.r_[True, (np.diff(el) != 0) | (np.diff(dof) != 0)])
    el, dof, coef = el[first], dof[first], np.add.reduceat(coef, first)  # v_e, sparse
    keep = coef != 0
    el, dof, coef = el[keep], dof[keep], coef[keep]
    count = np.bincount(el, minlength=len(k))
    npair = count * count
    pair_el = np.repeat(np.arange(len(k)), npair)
    local = np.arange(int(npair.sum())) - np.repeat(np.cumsum(npair) - npair, npair)
    start = (np.cumsum(count) - count)[pair_el]
    p = start + local // count[pair_el]
    q = start + local % count[pair_el]
    outer = coef[p] * coef[q]
    return dof[p], dof[q], k[pair_el] * outer, d[pair_el] * outer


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

    block_index = dict(zip(ordered, starts[:-1].tolist(), strict=False))
    terms: list[tuple[int, int, float]] = []  # (element, DOF in block order, coefficient)
    k_el, d_el = [], []

    def add_tip(tip: Tip, sign: float) -> None:
        if tip.part in block_index:
            j, start = len(k_el), block_index[tip.part]
            terms.extend((j, start + q, sign * c) for q, c in zip(tip.dofs, tip.coef, strict=False))

    for el in system.springs:
        ina, inb = _tip_inside(el.a, pset), _tip_inside(el.b, pset)
        if not (ina or inb):
            continue
        if ina is False or inb is False:  # cut: exactly one tip inside
            role = roles.get(el.group)
            if role not in ROLES:
                raise ValueError(f"element group '{el.group}' is cut: give its role, one of "
                                 f"{ROLES}")
            own = "a" if ina else "b"
            tip = el.a if own == "a" else el.b
            start = block_index[tip.part]
            s.cut_springs.append(CutSpring(el, own, role, inv[[start + q for q in tip.dofs]],
                                           np.array(tip.coef, float), n))
            if role == "X":
                add_tip(tip, 1.0)
                k_el.append(el.stiffness)
                d_el.append(el.damping)
            continue
        add_tip(el.a, 1.0)
        add_tip(el.b, -1.0)
        k_el.append(el.stiffness)
        d_el.append(el.damping)
    if terms:
        r, c, kv, dv = _outer_entries(np.array(terms).T, inv, np.array(k_el), np.array(d_el))
        s.K = (s.K + sp.csr_matrix((kv, (r, c)), shape=(n, n))).tocsr()
        s.C = (s.C + sp.csr_matrix((dv, (r, c)), shape=(n, n))).tocsr()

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
