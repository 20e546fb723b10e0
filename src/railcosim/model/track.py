"""2D flexible track: Euler–Bernoulli rail, railpads, sleepers (rigid masses), ballast.

Rail nodes at ``x = i * L_e`` (``L_e = sleeper_spacing / elements_per_bay``), sleepers under
every ``elements_per_bay``-th node from ``x = 0`` to ``x = (n_sleepers - 1) * spacing``; free
rail ends.  Ballast joins each sleeper to the rigid ground (or, when cut, to the soil).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from . import beam
from .parameters import GRAVITY, TrackParams
from .system import GROUND, Part, RailGeometry, SpringDamper, System, Tip


def rail_part(track: TrackParams, name: str = "rail") -> tuple[Part, RailGeometry]:
    """Assembled rail: DOFs ``[w0, th0, w1, th1, ...]``; consistent mass, self-weight."""
    n_el = (track.n_sleepers - 1) * track.elements_per_bay
    L = track.element_length
    x = np.arange(n_el + 1) * L
    edofs = 2 * np.arange(n_el)[:, None] + np.arange(4)[None, :]
    ke = beam.stiffness(track.rail.EI, L)
    me = beam.consistent_mass(track.rail.mass_per_length, L)
    rows = np.repeat(edofs, 4, axis=1).ravel()
    cols = np.tile(edofs, (1, 4)).ravel()
    n = 2 * (n_el + 1)
    K = sp.csr_matrix((np.tile(ke.ravel(), n_el), (rows, cols)), shape=(n, n))
    M = sp.csr_matrix((np.tile(me.ravel(), n_el), (rows, cols)), shape=(n, n))
    load = np.zeros(n)
    if track.gravity:
        fe = beam.uniform_load(track.rail.mass_per_length * GRAVITY, L)
        # np.add.at with broadcast values is wrong in numpy 2.4: pass full-shape values
        np.add.at(load, edofs.ravel(), np.tile(fe, n_el))
    labels = [f"{name}_{kind}{i}" for i in range(n_el + 1) for kind in ("w", "theta")]
    key = np.repeat(x, 2) + np.tile([0.0, 1e-9], n_el + 1)
    part = Part(name, labels, M, sp.csr_matrix((n, n)), K, load, key)
    return part, RailGeometry(x, edofs)


def sleeper_part(track: TrackParams, name: str = "sleepers") -> Part:
    """Sleepers as rigid masses with one vertical DOF each, self-weight."""
    n = track.n_sleepers
    x = np.arange(n) * track.sleeper_spacing
    load = np.full(n, track.sleeper_mass * GRAVITY if track.gravity else 0.0)
    return Part(
        name, [f"sleeper{i}" for i in range(n)], sp.identity(n, format="csr") * track.sleeper_mass,
        sp.csr_matrix((n, n)), sp.csr_matrix((n, n)), load, x + 2e-9,
    )


def add_track(system: System, track: TrackParams, foundation: str | None = None) -> None:
    """Add rail, sleepers, railpads (rail/sleeper) and ballast to ``system``.

    The ballast joins sleeper ``i`` to the rigid ground (``foundation=None``) or to DOF ``i``
    (the footing under sleeper ``i``) of an external part named ``foundation`` (the soil).
    """
    rail, geometry = rail_part(track)
    system.add_part(rail)
    system.rails[rail.name] = geometry
    system.add_part(sleeper_part(track))
    pad = (track.railpad_stiffness, track.railpad_damping)
    ballast = (track.ballast_stiffness, track.ballast_damping)
    for i in range(track.n_sleepers):
        sleeper = Tip("sleepers", (i,), (1.0,))
        rail_w = Tip("rail", (2 * i * track.elements_per_bay,), (1.0,))
        below = GROUND if foundation is None else Tip(foundation, (i,), (1.0,))
        system.springs += (SpringDamper("railpad", i, rail_w, sleeper, *pad),
                           SpringDamper("ballast", i, sleeper, below, *ballast))
