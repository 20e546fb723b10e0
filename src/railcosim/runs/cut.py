"""The coupling residual and the energy created at the cut of a co-simulation, per macro step.

Both are computed by one compiled call per macro step (:class:`Cut`) from the master's
coupling vector ``u`` at ``t + H``, a copy of it at ``t`` and the master's rates; the
:class:`~railcosim.runs.watch.Watch` turns them into run-end warnings.

**Coupling residual** (explicit schemes): the defect between the input a subsystem integrated
with at the end of the step, ``u_in(t + H)`` (held ``u(t)``, or ``u(t) + H rate`` for a predictor
of order 1, 2), and the value exchanged at ``t + H``, per named array ``b`` of the inputs the
scheme holds or extrapolates (Jacobi: all; Gauss–Seidel: those from later subsystems), scaled
by the array's static magnitude ``S_b = max|u_b(0)|``:

    r = max_b max|u_b(t + H) - u_in,b(t + H)| / S_b          (the adaptive controller's estimate)

Velocity arrays (zero at the static start, no scale) are left out: their positions carry the
same defect.

**Energy created at the cut** (the power bond of Sadjina et al. 2017, libcosim's ECCO).  A cut
element of force ``F`` (N, compression positive) joins tip ``a`` (upper) and ``b`` (lower), both
positive down, compression ``delta = x_a - x_b``, strain energy ``V(delta)``, ``V' = f``.  Over
a macro step each input follows a path (:func:`paths`): ``HOLD`` — from the value at ``t``,
held or ramped at the master's rate to ``u_in(t + H)``, then a jump to the exchanged value;
``JUMP`` — Gauss–Seidel's later subsystem with ``interpolation = 0``: the exchanged value at
``t + H`` from the start; ``RAMP`` — interpolation 1 or 2: linear from ``u(t)`` to ``u(t + H)``
(the parabola of 2 as its chord).  The energy created over the step is the sum over the two
sides of the work they received through the cut, minus the change of the element's energy —
zero in the monolithic system [J, positive: energy created]:

* X–T (the upper side X holds the element, receives ``x_b``; the lower T receives ``F``): the X
  side's energy, the element's ``V(x_a - x_b^in)`` included, changes by ``-int F^X dx_b^in``
  along the path of its input; the T side's by ``+int F^in dx_b`` along its own tip's motion.
  So, with ``sigma = +1``,

      dE = sigma (int F^in dx_b - int F^X dx_b^in);

  T–X is the same with the tip ``a`` and ``sigma = -1``.  ``int F^in dx_b`` is the trapezoid of
  the T side's force path times ``Delta x_b = x_b(t + H) - x_b(t)`` (exact for a held force);
  on the X side a ramp ``R`` counts ``(F(t) + F^-) R / 2`` and a jump ``J`` of the far end at
  the force ``F^-`` before it ``F^- J - sigma f'(F^-) J^2 / 2`` (exact for a linear element), the
  forces being the X side's exchanged outputs (with ``feedthrough = "exchange"`` Jacobi's force
  at ``t + H`` is the one after the jump: ``F^- = F + sigma f' J``).  For held Jacobi inputs
  this is ``dE = -Delta F Delta x_b + f' Delta x_b^2 / 2``; for converged iterations it is 0.
* X–X (each side holds a copy of the element, receives the other's tip): the upper copy's far
  end ``b`` and the lower copy's far end ``a`` follow their input paths, with the element's law
  (jumps exactly ``Delta V``, ramps by the trapezoid of ``f``); the element's energy is counted
  once, at the exchanged tips:

      dE = int f(x_a^in - x_b) dx_a^in - int f(x_a - x_b^in) dx_b^in
           - (V(delta(t + H)) - V(delta(t))),

  for held inputs the mixed second difference of ``V``: ``-k Delta x_a Delta x_b`` for a
  linear element.

Velocities, where exchanged, are not used (``int F v dt = int F dx``); the laws
(:func:`laws`) are Hertz for the contact and the springs of the railpads and ballast — their
dampers are left out, so the estimate is the elastic energy created.  The reference energy is
the static strain energy of the cut elements, ``sum V(delta_0)``.
"""
from __future__ import annotations

import numba
import numpy as np

from ..model.system import hertz_compression, hertz_force

RESIDUAL_GROWTH = 2.0  # late / early peak coupling residual above which it grows [-]
RESIDUAL_FLOOR = 0.05  # ... when the late peak is also above this (relative to S_b) [-]
ENERGY_GROWTH = 4.0  # created at a mean power over the second half above this factor times
#                      that over the second quarter [-]: power goes as amplitude^2, so the
#                      residual's 2x (measured: stable runs 0.8-1.9, the soft soil's response
#                      building up; unstable ones 10-60) ...
ENERGY_FRACTION = 0.1  # ... and beyond the second quarter's power by this fraction of the
#                        static strain energy of the cut elements [-]
HOLD, JUMP, RAMP = 0, 1, 2  # the path of an input over the macro step (:func:`paths`)
NONE, HERTZ, LINEAR = 0, 1, 2  # the constitutive law of a cut element (:func:`laws`)
# the state of the checks (floats, :func:`step_checks`); ``Watch`` keeps integer images of them
(E, E_QUARTER, E_HALF, T_QUARTER, T_HALF, T_ENERGY, R_EARLY, R_LATE, R_BLOCK, T_RESIDUAL,
 T_PREV, T_END, REFERENCE) = range(13)
NS = REFERENCE + 1  # its length
CFG_RATED, CFG_RESIDUAL, CFG_AFTER = range(3)  # flags in the int configuration array


def laws(case) -> dict[str, tuple[int, float]]:
    """The law of each cut group of ``case`` (module docstring): ``group -> (kind, constant)``;
    other groups (the equivalent foundation) have none."""
    t = case.track
    return {"contact": (HERTZ, case.contact.hertz_constant),
            "railpad": (LINEAR, t.railpad_stiffness), "ballast": (LINEAR, t.ballast_stiffness)}


def paths(master, interpolation: int) -> dict[str, int]:
    """The path of each coupling input (entry name) over a macro step (module docstring)."""
    held = master.scheme == "jacobi"  # Jacobi holds every input; Gauss-Seidel those from later
    return {e.name: HOLD if held or e.src > e.dst else (JUMP if not interpolation else RAMP)
            for e in master.layout.entries}


class Cut:
    """The checks of ``master`` (built at its static start) with the cut ``laws``, Gauss–Seidel's
    ``interpolation``, for a run to ``t_end``: :attr:`reference` the static strain energy [J] of
    the cut elements with a law (0: none), :attr:`names` the residual's arrays, :attr:`state`
    the state of :func:`step_checks`; :meth:`start`, then :meth:`step` after each macro step."""

    def __init__(self, master, laws: dict, interpolation: int = 0, one_way: bool = False,
                 t_end: float = np.inf):
        self.m = master
        lay, u = master.layout, master.u
        by = {e.name: e for e in lay.entries}
        path = paths(master, interpolation)
        held = [e for e in lay.entries if path[e.name] == HOLD and not e.name.endswith(".v")]
        self.names = [e.name for e in held]
        it = lay.index(held).astype(np.int64)
        bounds = np.cumsum([0] + [e.slice.stop - e.slice.start for e in held]).astype(np.int64)
        scale = np.array([float(np.max(np.abs(u[e.slice]))) for e in held])
        cfg = np.array([master.predictor.order > 0 or master.max_iterations > 1,  # CFG_RATED
                        master.max_iterations == 1 and not one_way,  # CFG_RESIDUAL
                        master.scheme == "jacobi" and master.feedthrough == "exchange"],
                       np.int64)  # CFG_AFTER: Jacobi's force at t + H after the kinematics
        xt, xx, op = [], [], []
        for g in dict.fromkeys(name.split(".")[0] for name in by):
            kind, c = laws.get(g, (NONE, 0.0))
            f, a, b = by.get(f"{g}.force"), by.get(f"{g}.a.x"), by.get(f"{g}.b.x")
            if f is not None:  # X-T (the T side sends b) or T-X (a)
                x, sign = (b, 1.0) if b is not None else (a, -1.0)
                for i in range(f.slice.stop - f.slice.start):
                    xt.append((f.slice.start + i, x.slice.start + i, path[f.name],
                               path[x.name], kind, sign, c))
                    op += [(f.slice.start + i, -1)] if g == "contact" else []
            elif a is not None and b is not None:  # X-X
                for i in range(a.slice.stop - a.slice.start):
                    xx += [(a.slice.start + i, b.slice.start + i, path[a.name], path[b.name],
                            kind, c)] if kind != NONE else []
                    op += [(a.slice.start + i, b.slice.start + i)] if g == "contact" else []
        if one_way:  # no feedback: nothing is created at the cut
            xt, xx = [], []
        self.reference = (sum(_static_energy(r[4], r[6], u[r[0]]) for r in xt)
                          + sum(float(_potential(r[4], r[5], u[r[0]] - u[r[1]])) for r in xx))
        xt_ix = np.array([r[:5] for r in xt], np.int64).reshape(-1, 5).T
        xt_val = np.array([r[5:] for r in xt], float).reshape(-1, 2).T
        xx_ix = np.array([r[:5] for r in xx], np.int64).reshape(-1, 5).T
        xx_val = np.array([r[5:] for r in xx], float).reshape(-1, 1).T
        op = np.array(op, np.int64).reshape(-1, 2).T
        # two flat arrays (a compiled call's cost grows with its arguments): the integers
        # cfg | it | bounds | xt_ix | xx_ix | op after their sizes, the floats state | prev |
        # scale | xt_val | xx_val (:func:`step_checks`)
        parts = [cfg, it, bounds, xt_ix.ravel(), xx_ix.ravel(), op.ravel()]
        sizes = [p.size for p in parts] + [xt_ix.shape[1], xx_ix.shape[1], op.shape[1]]
        self.ix = np.concatenate([np.array(sizes), *parts]).astype(np.int64)
        state = np.zeros(NS)
        state[[T_ENERGY, R_BLOCK, T_RESIDUAL]] = -1.0
        state[T_END], state[REFERENCE] = t_end, self.reference
        self.fs = np.concatenate([state, u, scale, xt_val.ravel(), xx_val.ravel()])
        self.state, self.prev = self.fs[:NS], self.fs[NS:NS + u.size]
        self.start()

    def start(self) -> None:
        """From the master's values and time now (the start, or a restored checkpoint)."""
        self.prev[:] = self.m.u
        self.state[T_PREV] = self.m.t

    def step(self) -> bool:
        """After a macro step of the master: the checks (:func:`step_checks`); a contact open?"""
        m = self.m
        return step_checks(self.fs, self.ix, m.u, m.rate, m.t)


def _static_energy(kind: int, c: float, force: float) -> float:
    """V(delta_0) of an element carrying ``force`` [J]: ``0.4 F delta_0`` with
    ``delta_0 = (F / c)^(2/3)`` (Hertz), ``F^2 / (2 c)`` (linear), 0 without a law."""
    if kind == HERTZ:
        return 0.4 * force * float(hertz_compression(c, force))
    return force * force / (2 * c) if kind == LINEAR else 0.0


@numba.njit(cache=True)
def _force(kind, c, delta):
    """Element force f(delta) [N] of the law ``kind`` with constant ``c`` at compression
    ``delta`` [m]: Hertz ``c max(delta, 0)^1.5``, linear ``c delta``."""
    if kind == HERTZ:
        return hertz_force(c, delta)
    return c * delta if kind == LINEAR else 0.0


@numba.njit(cache=True)
def _potential(kind, c, delta):
    """Strain energy V(delta) = int_0^delta f [J]: ``0.4 c delta^2.5`` (Hertz), ``c delta^2/2``."""
    if kind == HERTZ:
        return 0.4 * c * max(delta, 0.0) ** 2.5
    return 0.5 * c * delta * delta if kind == LINEAR else 0.0


@numba.njit(cache=True)
def _tangent(kind, c, force):
    """df/ddelta at the force ``force`` [N/m]: Hertz ``1.5 c^(2/3) F^(1/3)``, linear ``c``."""
    if kind == HERTZ:
        return 1.5 * c ** (2.0 / 3.0) * max(force, 0.0) ** (1.0 / 3.0)
    return c if kind == LINEAR else 0.0


@numba.njit(cache=True)
def _xt_energy(u, prev, rate, H, rated, ix, val, after):
    """Energy created over the macro step at the X–T / T–X cut elements: ``ix`` rows force
    index, kinematics index, their paths, law; ``val`` rows sign, law constant."""
    out = 0.0
    for i in range(ix.shape[1]):
        f, k, mf, mk, q = ix[0, i], ix[1, i], ix[2, i], ix[3, i], ix[4, i]
        F0, F1, x0, x1, s, c = prev[f], u[f], prev[k], u[k], val[0, i], val[1, i]
        dx = x1 - x0
        Fa, Fb = F0, F0  # the force the T side integrated with, at both ends of the step
        if mf == HOLD and rated:
            Fb = F0 + H * rate[f]
        elif mf == JUMP:
            Fa, Fb = F1, F1
        elif mf == RAMP:
            Fb = F1
        work_t = 0.5 * (Fa + Fb) * dx
        if mk == HOLD:  # ramp R, then the jump J to the exchanged value at t + H
            R = H * rate[k] if rated else 0.0
            J = dx - R
            Fe = F1 + s * _tangent(q, c, F1) * J if after else F1  # the force before the jump
            work_x = 0.5 * (F0 + Fe) * R + Fe * J - 0.5 * s * _tangent(q, c, Fe) * J * J
        elif mk == JUMP:  # to the exchanged value at t + H when the step begins
            work_x = F0 * dx - 0.5 * s * _tangent(q, c, F0) * dx * dx
        else:
            work_x = 0.5 * (F0 + F1) * dx
        out += s * (work_t - work_x)
    return out


@numba.njit(cache=True)
def _far_work(q, c, path, sg, own0, own1, far0, far1, farm):
    """``int f dx_far`` of a copy of the element whose own tip moves ``own0 -> own1`` and whose
    far end follows ``path`` (``farm``: the end of a ramp), compression ``sg (own - far)``:
    a ramp by the trapezoid of ``f``, a jump exactly (``Delta V``)."""
    if path == HOLD:  # ramp far0 -> farm, then the jump to far1 at own1
        return (0.5 * (_force(q, c, sg * (own0 - far0)) + _force(q, c, sg * (own1 - farm)))
                * (farm - far0) + sg * (_potential(q, c, sg * (own1 - farm))
                                        - _potential(q, c, sg * (own1 - far1))))
    if path == JUMP:  # to far1 at own0
        return sg * (_potential(q, c, sg * (own0 - far0)) - _potential(q, c, sg * (own0 - far1)))
    return 0.5 * (_force(q, c, sg * (own0 - far0)) + _force(q, c, sg * (own1 - far1))) * (
        far1 - far0)


@numba.njit(cache=True)
def _xx_energy(u, prev, rate, H, rated, ix, val):
    """Energy created over the macro step at the X–X cut elements: ``ix`` rows index of tip a,
    of tip b, their paths, law; ``val`` row law constant."""
    out = 0.0
    for i in range(ix.shape[1]):
        ia, ib, ma, mb, q, c = ix[0, i], ix[1, i], ix[2, i], ix[3, i], ix[4, i], val[0, i]
        a0, a1, b0, b1 = prev[ia], u[ia], prev[ib], u[ib]
        am = a0 + (H * rate[ia] if rated else 0.0)  # the ends of HOLD paths' ramps
        bm = b0 + (H * rate[ib] if rated else 0.0)
        upper = _far_work(q, c, mb, 1.0, a0, a1, b0, b1, bm)  # leaves the upper copy
        lower = _far_work(q, c, ma, -1.0, b0, b1, a0, a1, am)  # enters the lower copy
        out += lower - upper - (_potential(q, c, a1 - b1) - _potential(q, c, a0 - b0))
    return out


@numba.njit(cache=True)
def _defect(u, prev, rate, H, rated, it, bounds, scale):
    """``(max_b max|u_b(t + H) - u_in,b(t + H)| / scale_b, b)`` over the blocks of ``it`` with
    a scale (the input at the end of the step: held ``prev``, or ``prev + H rate``)."""
    worst, where = 0.0, -1.0
    for j in range(scale.size):
        if scale[j] <= 0:
            continue
        for p in range(bounds[j], bounds[j + 1]):
            i = it[p]
            d = abs(u[i] - prev[i] - (H * rate[i] if rated else 0.0)) / scale[j]
            if d > worst:
                worst, where = d, float(j)
    return worst, where




@numba.njit(cache=True)
def steady_energy(e_quarter, e_half, t_quarter, t_half, t):
    """The energy created over ``(t_half, t]`` at the mean power of ``(t_quarter, t_half]``
    (none when that is negative) [J]."""
    if t_half <= t_quarter:
        return 0.0
    return max(e_half - e_quarter, 0.0) * (t - t_half) / (t_half - t_quarter)


@numba.njit(cache=True)
def _opened(u, op):
    """Any contact open: ``u[i] <= 0`` (a force, ``j < 0``) or ``u[i] - u[j] <= 0`` (the
    compression from the tips), over the columns ``(i, j)`` of ``op``."""
    for p in range(op.shape[1]):
        i, j = op[0, p], op[1, p]
        if (u[i] if j < 0 else u[i] - u[j]) <= 0:
            return True
    return False


@numba.njit(cache=True)
def step_checks(fs, ix, u, rate, t):
    """The checks of the macro step ending at ``t`` on the flat arrays of :class:`Cut`."""
    sizes, p = ix[:9], 9
    cfg, p = ix[p:p + sizes[0]], p + sizes[0]
    it, p = ix[p:p + sizes[1]], p + sizes[1]
    bounds, p = ix[p:p + sizes[2]], p + sizes[2]
    nxt, nxx, nop = sizes[6], sizes[7], sizes[8]
    xt_ix, p = ix[p:p + 5 * nxt].reshape((5, nxt)), p + 5 * nxt
    xx_ix, p = ix[p:p + 5 * nxx].reshape((5, nxx)), p + 5 * nxx
    op = ix[p:p + 2 * nop].reshape((2, nop))
    q, nb = NS + u.size, sizes[2] - 1
    scale, q = fs[q:q + nb], q + nb
    xt_val, q = fs[q:q + 2 * nxt].reshape((2, nxt)), q + 2 * nxt
    xx_val = fs[q:q + nxx].reshape((1, nxx))
    return _checks(fs[:NS], u, fs[NS:NS + u.size], rate, t, cfg, op, it, bounds, scale, xt_ix,
                   xt_val, xx_ix, xx_val)


@numba.njit(cache=True)
def _checks(s, u, prev, rate, t, cfg, op, it, bounds, scale, xt_ix, xt_val, xx_ix, xx_val):
    """The macro step ``s[T_PREV] -> t`` into the state ``s`` (indices ``E``, ...); ``prev``
    (the values at the start of the step) becomes ``u``; returns whether a contact is open.
    The residual's windows are the swing check's: early ``(t_end/4, t_end/2]``, late
    ``(t_end/2, t_end]``; the energy is kept (with the time) at the last steps up to ``t_end/4``
    and ``t_end/2``."""
    H, t_end, rated = t - s[T_PREV], s[T_END], cfg[CFG_RATED] > 0
    s[E] += (_xt_energy(u, prev, rate, H, rated, xt_ix, xt_val, cfg[CFG_AFTER] > 0)
             + _xx_energy(u, prev, rate, H, rated, xx_ix, xx_val))
    early, late = t_end / 4 < t <= t_end / 2, t > t_end / 2
    if late and s[T_ENERGY] < 0 and s[REFERENCE] > 0:  # the run-end test, as if it ended now
        created = s[E] - s[E_HALF]
        steady = steady_energy(s[E_QUARTER], s[E_HALF], s[T_QUARTER], s[T_HALF], t)
        if created > ENERGY_GROWTH * steady and created - steady > ENERGY_FRACTION * s[REFERENCE]:
            s[T_ENERGY] = t
    if t <= t_end / 4:
        s[E_QUARTER], s[T_QUARTER] = s[E], t
    if t <= t_end / 2:
        s[E_HALF], s[T_HALF] = s[E], t
    if cfg[CFG_RESIDUAL] > 0:
        d, block = _defect(u, prev, rate, H, rated, it, bounds, scale)
        if early:
            s[R_EARLY] = max(s[R_EARLY], d)
        elif late:
            if d > s[R_LATE]:
                s[R_LATE], s[R_BLOCK] = d, block
            if s[T_RESIDUAL] < 0 and d > max(RESIDUAL_FLOOR, RESIDUAL_GROWTH * s[R_EARLY]):
                s[T_RESIDUAL] = t
    s[T_PREV] = t
    prev[:] = u
    return _opened(u, op)
