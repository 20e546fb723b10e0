"""Monolithic vehicle/track/soil: the reference the paper could not build (small meshes).

The track structure (vehicle, rail, sleepers; the ballast held, role X) and the reduced soil
(in downward coordinates ``d = -q``) are joined into one sparse system by the ballast
spring–dampers (``delta = x_sleeper - d_footing``).  With the symmetry plane the soil carries
one rail (load factor 1); without it, the soil matrices are divided by the load factor 2, which
is the same as loading the whole soil with twice the one-rail ballast force.

Time integration: Newmark (``beta = 1/4, gamma = 1/2``) in acceleration form with the effective
matrix ``M + gamma dt C + beta dt^2 K`` factorised once (PARDISO); the Hertz contacts are solved
by the same superposition as the banded kernel (columns ``A^-1 e_k`` of the element under the
wheel, refreshed when it changes element), a Newton iteration on the contact forces per step.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..integrate.hht import factorize
from ..integrate.newmark import contact_vector, static_equilibrium
from ..integrate.newmark_kernel import solve_contact_forces
from ..model.assembly import Structure, assemble
from ..model.build import build_system


@dataclass
class TrackSoil:
    s: Structure  # the combined structure (track DOFs first, then the soil's)
    n_track: int
    probe: sp.csr_matrix  # downward displacement at the soil probes = probe @ x


def track_soil_structure(case, model, probes: list[tuple[str, float, float]]) -> TrackSoil:
    """One sparse structure for vehicle + track + soil (``model``: a reduced SoilModel)."""
    system = build_system(case, foundation="soil")
    t = assemble(system, ["vehicle", "rail", "sleepers"], {"ballast": "X"})
    lam = model.params.load_factor
    nt, nq = t.n, model.n_dofs
    beta = model.params.rayleigh_beta
    Ks, Cs, Ms = model.K / lam, (model.C + beta * model.K) / lam, model.M / lam
    rows, cols, kv, dv = [], [], [], []
    for cs in sorted((c for c in t.cut_springs if c.element.group == "ballast"),
                     key=lambda c: c.element.index):
        i = int(cs.dofs[cs.coef != 0].min())
        f = nt + int(model.footing[cs.element.index])
        k, d = cs.element.stiffness, cs.element.damping
        rows += [i, f, f]
        cols += [f, i, f]
        kv += [-k, -k, k]
        dv += [-d, -d, d]
    N = nt + nq
    coupling_K = sp.csr_matrix((kv, (rows, cols)), shape=(N, N))
    coupling_C = sp.csr_matrix((dv, (rows, cols)), shape=(N, N))
    K = (sp.block_diag([t.K, Ks]) + coupling_K).tocsr()
    C = (sp.block_diag([t.C, Cs]) + coupling_C).tocsr()
    M = sp.block_diag([t.M, Ms]).tocsr()
    s = Structure(t.labels + [f"soil{j}" for j in range(nq)], M, C, K,
                  np.concatenate([t.load, np.zeros(nq)]), dict(t.offsets), t.contacts,
                  [], t.rail_x0, t.rail_L, t.rail_dofs)
    P = model.probe_matrix(np.array([p[1:] for p in probes], float))
    return TrackSoil(s, nt, sp.hstack([sp.csr_matrix((len(probes), nt)), P]).tocsr())


class SparseNewmark:
    """Newmark on a sparse :class:`Structure` with Hertz contacts (fixed step)."""

    def __init__(self, s: Structure, dt: float, beta: float = 0.25, gamma: float = 0.5):
        self.s, self.dt, self.beta, self.gamma = s, float(dt), beta, gamma
        self.solve = factorize((s.M + gamma * dt * s.C + beta * dt * dt * s.K).tocsr())
        m = len(s.contacts)
        self.f = np.zeros(m)
        self.Kh = np.array([c.contact.hertz_constant for c in s.contacts])
        self._cols: dict[int, tuple[int, np.ndarray]] = {}  # contact -> (element, columns)
        self._wheel_cols = [self._unit_solve(c.wheel) for c in s.contacts]

    def _unit_solve(self, i: int) -> np.ndarray:
        e = np.zeros(self.s.n)
        e[i] = 1.0
        return self.solve(e)

    def _rail_cols(self, k: int, e: int) -> np.ndarray:
        """``A^-1 e_j`` for the 4 DOFs of element ``e`` under contact ``k`` (cached per contact)."""
        if k not in self._cols or self._cols[k][0] != e:
            self._cols[k] = (e, np.array([self._unit_solve(int(d)) for d in self.s.rail_dofs[e]]))
        return self._cols[k][1]

    def start(self, x: np.ndarray, f: np.ndarray) -> None:
        n = self.s.n
        self.t, self.x, self.v, self.a = 0.0, x.copy(), np.zeros(n), np.zeros(n)
        self.f = f.copy()

    def step(self) -> None:
        s, dt, be, ga = self.s, self.dt, self.beta, self.gamma
        x_p = self.x + dt * self.v + (0.5 - be) * dt * dt * self.a
        v_p = self.v + (1 - ga) * dt * self.a
        a_lin = self.solve(s.load - s.C @ v_p - s.K @ x_p)
        t_new = self.t + dt
        m = len(s.contacts)
        g = np.zeros((m, s.n))
        B = []
        for k, cc in enumerate(s.contacts):
            N, dofs, e = contact_vector(s, k, t_new)
            g[k] = self._wheel_cols[k] - N @ self._rail_cols(k, e)  # A^-1 b_k
            B.append((cc.wheel, dofs, N))
        c2 = be * dt * dt
        dlin = np.array([(x_p[w] - N @ x_p[d]) + c2 * (a_lin[w] - N @ a_lin[d]) for w, d, N in B])
        G = np.array([[c2 * (g[j][w] - N @ g[j][d]) for j in range(m)] for w, d, N in B])
        f = self.f.copy()
        hertz = np.ones(m, np.bool_)
        its = solve_contact_forces(dlin, G, self.Kh, hertz, f, np.zeros((m, m)), np.zeros(m),
                                   np.zeros(m), 1e-12)
        if its < 0:
            raise RuntimeError(f"monolithic track/soil: contact Newton failed at t = {t_new:.6g} s")
        a_new = a_lin - f @ g
        self.x = x_p + c2 * a_new
        self.v = v_p + ga * dt * a_new
        self.a, self.f, self.t = a_new, f, t_new


def run_track_soil(case, model, probes, dt: float, t_end: float,
                   record_every: int = 1) -> dict[str, np.ndarray]:
    """Monolithic run; returns time series ``time``, ``contact_force``, ``soil_displacement``,
    ``sleeper_displacement``."""
    ts = track_soil_structure(case, model, probes)
    s = ts.s
    x0, f0 = static_equilibrium(s, s.load, np.zeros(len(s.contacts)), 0.0)
    integ = SparseNewmark(s, dt)
    integ.start(x0, f0)
    sl = s.dofs("sleepers")
    out = {k: [] for k in ("time", "contact_force", "soil_displacement", "sleeper_displacement")}

    def sample() -> None:
        out["time"].append(integ.t)
        out["contact_force"].append(integ.f.copy())
        out["soil_displacement"].append(ts.probe @ integ.x)
        out["sleeper_displacement"].append(integ.x[sl])

    sample()
    for k in range(1, int(round(t_end / dt)) + 1):
        integ.step()
        if k % record_every == 0:
            sample()
    return {k: np.array(v) for k, v in out.items()}
