"""Newmark integrator (fixed or adaptive step) and static equilibrium of a :class:`Structure`.

The default ``beta = 1/4, gamma = 1/2`` (average acceleration) has no numerical damping and is
second-order accurate.  See :mod:`railcosim.integrate.newmark_kernel` for the equations, the
treatment of the Hertz contacts and the adaptive rule.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import SubsystemDiverged
from ..model.assembly import Structure
from ..model.beam import hermite_shape
from ..model.system import hertz_compression
from . import newmark_kernel as nk
from .banded import cholesky_band, diagonals, half_bandwidth

STATUS_TEXT = {
    nk.NEWTON_FAILED: "the contact Newton iteration did not converge at the smallest step",
    nk.NON_FINITE: "the state became non-finite (NaN or infinity)",
    nk.FORCE_LIMIT: "the contact force exceeded its limit",
    nk.OFF_RAIL: "a wheel left the rail",
}


_TICKS, _SC_T_START, _ACCEPTED = nk.TICKS, nk.SC_T_START, nk.ACCEPTED  # per-call slots
RECORD_BYTES = 64 * 2**20  # a record buffer holds at most this many bytes of rows


class IntegrationError(RuntimeError):
    """Raised when the time integration cannot proceed (``status`` from the kernel)."""

    def __init__(self, status: int, time: float, quantity: str | None = None):
        self.status, self.time = status, time
        self.quantity = quantity or STATUS_TEXT[status]
        super().__init__(f"{self.quantity} at t = {time:.7g} s")


def force_limit_text(forces: np.ndarray, limit: float) -> str:
    """Which way the contact forces [N] failed the kernel's test ``force < limit``."""
    if np.isnan(forces).any():
        return "the contact force became NaN"
    return (f"the contact force exceeded its limit ({np.max(forces):.4g} N > "
            f"solver.force_limit_factor x static load = {limit:.4g} N)")


@dataclass
class Record:
    """Buffers the kernel fills: selected DOFs ``x`` and ``[t, forces, compressions]``."""

    idx: np.ndarray
    x: np.ndarray
    tfy: np.ndarray
    count: np.ndarray

    @property
    def t(self) -> np.ndarray:
        return self.tfy[:, 0]

    @property
    def f(self) -> np.ndarray:
        m = (self.tfy.shape[1] - 1) // 2
        return self.tfy[:, 1:1 + m]

    @property
    def delta(self) -> np.ndarray:
        m = (self.tfy.shape[1] - 1) // 2
        return self.tfy[:, 1 + m:]

    @classmethod
    def allocate(cls, idx: np.ndarray, n_contacts: int, capacity: int) -> "Record":
        """Buffers of ``capacity`` rows, fewer (at least one) if they would exceed
        ``RECORD_BYTES``: the kernel returns when the buffer is full and the caller empties it,
        as with a smaller ``capacity`` (each restart changes the round-off, ~1e-12 relative)."""
        row_bytes = 8 * (len(idx) + 1 + 2 * n_contacts)
        capacity = min(capacity, max(RECORD_BYTES // row_bytes, 1))
        return cls(np.asarray(idx, np.int64), np.zeros((capacity, len(idx))),
                   np.zeros((capacity, 1 + 2 * n_contacts)), np.zeros(1, np.int64))

    @classmethod
    def empty(cls, n_contacts: int) -> "Record":
        return cls.allocate(np.zeros(0, np.int64), n_contacts, 0)


def contact_vector(s: Structure, k: int, t: float) -> tuple[np.ndarray, list[int], np.ndarray]:
    """Shape-function weights ``N`` and the rail DOFs of contact ``k`` at time ``t``."""
    cc = s.contacts[k]
    xc = cc.contact.x0 + cc.contact.speed * t
    n_el = len(s.rail_dofs)
    e = min(int(np.floor((xc - s.rail_x0) / s.rail_L)), n_el - 1)
    if e < 0 or xc > s.rail_x0 + n_el * s.rail_L + 1e-9:
        raise ValueError(f"contact {k} at x = {xc:.4f} m is off the rail")
    xi = (xc - s.rail_x0) / s.rail_L - e
    return hermite_shape(xi, s.rail_L), s.rail_dofs[e], e


class Newmark:
    """Newmark-beta integration of a :class:`Structure` in the compiled kernel.

    Parameters
    ----------
    structure : Structure
    dt_max : float
        Maximal (and, when ``adaptive`` is false, fixed) step, s.
    adaptive : bool
        Halve / grow the step from the local error estimate and Newton failures.
    levels : int
        Number of step sizes ``dt_max / 2**k`` available to the adaptive mode.
    atol, rtol : float
        Local error tolerance ``atol + rtol * max|x|`` (m) on translational DOFs.
    force_limit : float
        A contact force above it (N) stops the run as diverged.
    """

    def __init__(self, structure: Structure, dt_max: float, *, beta: float = 0.25,
                 gamma: float = 0.5, adaptive: bool = False, levels: int = 10,
                 atol: float = 1e-9, rtol: float = 1e-5, force_limit: float = 1e8):
        if dt_max <= 0:
            raise ValueError("dt_max must be > 0")
        self.s = structure
        self.dt_max = float(dt_max)
        self.beta, self.gamma = float(beta), float(gamma)
        self.adaptive = bool(adaptive)
        self.n_levels = int(levels) if adaptive else 1
        self.atol, self.rtol, self.force_limit = float(atol), float(rtol), float(force_limit)
        s = structure
        n = s.n
        # half bandwidth, at least 4 (the track's): the kernel has unrolled paths for 4
        self.b = max(half_bandwidth(s.M), half_bandwidth(s.K), half_bandwidth(s.C), 4)
        self.mc = (diagonals(s.M, self.b), diagonals(s.C, self.b))
        self._factors: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._base: float | None = None
        self._last = None
        self.vec = np.zeros((5, n))  # views: loads f0 + f1 tau, state x, v, a
        self.f0, self.f1, self.x, self.v, self.a = self.vec
        self.f0[:] = s.load
        m = len(s.contacts)
        cc = s.contacts
        self.ci = np.array([[c.wheel for c in cc], [c.rail for c in cc], [c.mode for c in cc]],
                           np.int64).reshape(3, m)
        self.c_wheel, self.c_rail, self.c_mode = self.ci
        self.cf = np.zeros((7, m))
        (self.c_x0, self.c_speed, self.c_K, self.c_p0, self.c_p1, self.c_force,
         self.c_delta) = self.cf
        self.c_x0[:] = [c.contact.x0 for c in cc]
        self.c_speed[:] = [c.contact.speed for c in cc]
        self.c_K[:] = [c.contact.hertz_constant for c in cc]
        self.sc = np.array([self.beta, s.rail_x0, s.rail_L, 0.0, 0.0, self.atol, self.rtol,
                            self.force_limit])
        self.cols = np.zeros((m, 5, n))
        self.col_key = np.full((m, 2), -1, np.int64)
        self.err_mask = np.array([not lab.split("_")[-1].startswith(("theta", "pitch"))
                                  for lab in s.labels], np.bool_)
        self.clock = np.zeros(4, np.int64)  # Newton its, rejected, accepted, above tolerance
        self._no_record = Record.empty(m)
        self.ctl = np.zeros(8, np.int64)
        self.work = np.zeros((5, n + 2 * self.b))
        self.t = 0.0

    # -- factorisations ----------------------------------------------------------------------
    def _factor(self, base: float):
        base = float(f"{base:.11e}")  # one factorisation per step size, whatever the rounding
        if base not in self._factors:
            s, lrows, lcols, coef = self.s, [], [], []
            for level in range(self.n_levels):
                dt = base / 2**level
                be, ga = self.beta, self.gamma
                a = [1 / (be * dt * dt), ga / (be * dt), 1 / (be * dt), 1 / (2 * be) - 1,
                     ga / be - 1, dt * (ga / (2 * be) - 1), dt, ga]
                A = (s.K + a[1] * s.C + a[0] * s.M).tocsr()
                lr, lc = cholesky_band(A, self.b)
                lrows.append(lr)
                lcols.append(lc)
                coef.append(a)
            self._factors[base] = (np.array(lrows), np.array(lcols), np.array(coef))
        if base != self._base:
            self._base = base
            self.col_key[:] = -1
            self.ctl[nk.LEVEL] = 0
        return self._factors[base]

    # -- state -------------------------------------------------------------------------------
    def set_state(self, t: float, x: np.ndarray, v: np.ndarray, a: np.ndarray,
                  contact_force: np.ndarray | None = None) -> None:
        self.t = float(t)
        self.x[:], self.v[:], self.a[:] = x, v, a
        if contact_force is not None:
            self.c_force[:] = contact_force

    def start_static(self, x0: np.ndarray, contact_force: np.ndarray) -> None:
        """At rest at t = 0 in the static state ``x0`` [m] with its contact forces [N] (the
        compressions from the Hertz law)."""
        zero = np.zeros(self.s.n)
        self.set_state(0.0, x0, zero, zero, contact_force)
        self.c_delta[:] = hertz_compression(self.c_K, contact_force)

    def state(self) -> np.ndarray:
        return np.concatenate([[self.t], self.x, self.v, self.a, self.c_force, self.c_delta,
                               [self.ctl[nk.LEVEL], self.ctl[nk.GOOD_STEPS]]])

    def stacked(self, entries: np.ndarray) -> np.ndarray:
        """``entries`` of the stacked state ``[x, v, a]`` (what the kernel records)."""
        return self.vec[nk.VEC_X:].ravel()[entries]

    def restore(self, z: np.ndarray) -> None:
        n, m = self.s.n, len(self.c_force)
        self.t = float(z[0])
        self.vec[nk.VEC_X:].ravel()[:] = z[1:1 + 3 * n]  # x, v, a (a view: rows are contiguous)
        self.c_force[:], self.c_delta[:] = z[1 + 3 * n:1 + 3 * n + m], z[1 + 3 * n + m:-2]
        self.ctl[nk.LEVEL], self.ctl[nk.GOOD_STEPS] = int(z[-2]), int(z[-1])

    # -- stepping ----------------------------------------------------------------------------
    def advance(self, duration: float, record: Record | None = None,
                record_every: float = 0.0) -> int:
        """Integrate over ``duration`` s from ``self.t`` with the loads ``f0 + f1 tau``.

        Steps are ``base / 2**level`` with ``base = duration / ceil(duration / dt_max)``.
        With a ``record``, the recorded quantities are stored every ``record_every`` s
        (rounded to a multiple of the base step); the call returns early when the buffer is
        full (call again to continue).  Returns the number of accepted steps.
        """
        rec = record if record is not None else self._no_record
        last = self._last
        if last is None or last[0] != duration or last[1] != record_every or last[2] is not rec:
            n_base = max(int(np.ceil(duration / self.dt_max - 1e-9)), 1)
            lrow, lcol, coef = self._factor(duration / n_base)
            base = coef[0, 6]
            per = 1 << (self.n_levels - 1)
            every = per * max(int(round(record_every / base)), 1) if record is not None else 0
            args = (*self.mc, lrow, lcol, coef, self.err_mask, self.vec, self.cf, self.ci,
                    self.s.rail_dofs, self.cols, self.col_key, self.clock, self.ctl, self.sc,
                    rec.idx, rec.x, rec.tfy, rec.count, self.work)
            # macro steps repeat: keep the set-up and the entries only it writes (ticks to go,
            # levels, adaptivity, recording interval, tick length)
            ctl = self.ctl
            ctl[nk.TICKS_STOP], ctl[nk.N_LEVELS] = n_base * per, self.n_levels
            ctl[nk.ADAPTIVE], ctl[nk.REC_EVERY] = self.adaptive, every
            self.sc[nk.SC_TICK] = base / per
            last = self._last = (duration, record_every, rec, base / per, args,
                                 compiled(nk.advance, args))
        _, _, _, tick, args, kernel = last
        ctl, clock = self.ctl, self.clock
        ctl[_TICKS] = 0
        t_start = self.sc[_SC_T_START] = self.t
        accepted0 = clock[_ACCEPTED]
        status = kernel(*args)
        if status != nk.DONE:
            self.t = t_start + ctl[_TICKS] * tick
            if status == nk.BUFFER_FULL:
                return int(clock[_ACCEPTED] - accepted0)  # caller flushes and calls again
            raise IntegrationError(status, self.t, force_limit_text(self.c_force, self.force_limit)
                                   if status == nk.FORCE_LIMIT else None)
        self.t = t_start + duration
        return int(clock[_ACCEPTED] - accepted0)


def compiled(dispatcher, args):
    """The machine code of ``dispatcher`` for exactly these argument types: calling it skips
    numba's type dispatch (~0.4 µs of a call with 20 arrays), safe as ``args`` stay these
    arrays (the dispatcher itself if that overload is not found)."""
    sig = tuple(dispatcher.typeof_pyval(a) for a in args)
    if sig not in dispatcher.overloads:
        dispatcher.compile(sig)
    result = dispatcher.overloads.get(sig)
    return getattr(result, "entry_point", dispatcher)


def tolerance_warning(count: int, dt_max: float, levels: int) -> str:
    """'' or a warning that ``count`` adaptive steps were accepted above the tolerance at the
    smallest step, at most ``dt_max / 2**(levels - 1)`` [s]."""
    if not count:
        return ""
    return (f"{int(count)} steps accepted above the tolerance at the smallest step "
            f"(<= {dt_max / 2 ** (levels - 1):.3g} s): raise solver.levels, or solver.atol and "
            "solver.rtol")


def static_equilibrium(s: Structure, load: np.ndarray, prescribed: np.ndarray, t: float,
                       tol: float = 1e-12, maxit: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """Static state ``K x + sum_c b_c f_c(x) = load`` with Hertz contacts (Newton).

    ``prescribed[c]`` is the outside end (wheel displacement or rail deflection) for a contact
    held here, or the force of a prescribed-force contact.  Returns ``(x, contact_forces)``;
    raises :class:`~railcosim.errors.SubsystemDiverged` when Newton does not converge.
    """
    n, m = s.n, len(s.contacts)
    B = np.zeros((m, n))
    offset = np.zeros(m)
    rhs = load.astype(float).copy()
    for k, cc in enumerate(s.contacts):
        N, dofs, _ = contact_vector(s, k, t)
        row = np.zeros(n)
        if cc.wheel >= 0:
            row[cc.wheel] = 1.0
        if cc.rail:
            row[dofs] -= N
        if cc.mode == 1:  # prescribed force acts as a load -b F
            rhs -= row * prescribed[k]
            continue
        B[k] = row
        offset[k] += (0.0 if cc.wheel >= 0 else prescribed[k]) - (0.0 if cc.rail else prescribed[k])
    B = sp.csr_matrix(B)
    hertz = np.array([cc.mode == 0 for cc in s.contacts], bool)
    Kh = np.array([cc.contact.hertz_constant for cc in s.contacts])
    weight = max(abs(rhs).sum() / max(hertz.sum(), 1), 1.0)
    delta0 = hertz_compression(Kh, weight) if m else np.zeros(0)
    x = np.zeros(n)
    K = s.K.tocsc()
    scale = max(np.max(np.abs(rhs)), weight)
    k_norm = float(abs(K).sum(axis=1).max()) if n else 0.0  # |K|_inf: the round-off floor of R
    f = np.zeros(m)
    for it in range(maxit):
        delta = B @ x + offset
        if it == 0:
            delta = np.where(hertz, delta0, 0.0) if m else delta
        pos = np.maximum(delta, 0.0)
        f = np.where(hertz, Kh * pos**1.5, 0.0)
        kt = np.where(hertz, 1.5 * Kh * np.sqrt(np.maximum(pos, 1e-3 * delta0)), 0.0)
        if it == 0:
            f = f - kt * (delta - (B @ x + offset))  # secant start from delta0
        R = K @ x + B.T @ f - rhs
        floor = 100 * np.finfo(float).eps * ((k_norm + np.max(kt, initial=0.0)) * np.max(np.abs(x))
                                             + scale)
        if it > 0 and np.max(np.abs(R)) <= max(1e-11 * scale, floor):
            break
        J = (K + B.T @ sp.diags(kt) @ B).tocsc()
        dx = spla.spsolve(J, -R)
        x = x + dx
        if np.max(np.abs(dx)) <= tol * max(np.max(np.abs(x)), 1e-30) and it > 0:
            break
    else:
        raise SubsystemDiverged("static equilibrium", t, "Newton did not converge")
    delta = B @ x + offset
    f = np.where(hertz, Kh * np.maximum(delta, 0.0) ** 1.5, prescribed if m else 0.0)
    return x, f
