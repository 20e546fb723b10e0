"""Compiled Newmark time loop for a linear banded structure with moving Hertz contacts.

Equations (downward positive): ``M a + C v + K x = f0 + f1 tau - sum_c b_c f_c``, with
``tau = t - t_start`` (inputs held or linearly varied over a macro step) and, for each
contact ``c``, the compression ``delta_c = b_c . x + (prescribed parts)`` where
``b_c = +1`` on the wheel DOF and ``-N(xi)`` on the 4 DOFs of the rail element under the
wheel (Hermite shape functions, Nielsen & Abrahamsson 1992).  Hertz:
``f_c = K_c max(delta_c, 0)^(3/2)``.

Newmark (displacement form, Hughes 2000 §9.1): ``A x_{n+1} = r`` with
``A = K + a1 C + a0 M`` (factorised once per step size),
``r = f_{n+1} + M (a0 x + a2 v + a3 a) + C (a1 x + a4 v + a5 a)``.
The non-linearity is solved exactly by superposition: ``x_{n+1} = x_lin - sum_d f_d A^-1 b_d``,
so ``delta_c = delta_lin_c - sum_d G_cd f_d`` with ``G = b^T A^-1 b``, a small Newton problem
in the contact forces only.  The columns ``A^-1 e_k`` for the DOFs of the element under each
wheel are recomputed only when the wheel enters a new element or the step size changes.

Adaptive stepping (``adaptive = 1``): local error estimate of Zienkiewicz & Xie (1991),
``e = dt^2 (beta - 1/6) (a_{n+1} - a_n)``; a step is rejected and halved when
``max|e| > atol + rtol max|x|`` (translational DOFs) or when Newton fails (at the smallest
step an error above the tolerance is accepted, counted in neither statistic; a Newton failure
stops the run); the step is doubled
after ``GROW_AFTER`` accepted steps with ``err < GROW_BELOW`` when the time is aligned with the
coarser grid, never beyond the maximal step ``dt0``.  Times are integer *ticks* of the finest
level so that macro-step ends and output times are hit exactly.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

# status codes returned by ``advance``
DONE, BUFFER_FULL, NEWTON_FAILED, NON_FINITE, FORCE_LIMIT, OFF_RAIL = 0, 1, -1, -2, -3, -4
# fast-math without "nnan"/"ninf": the divergence checks must still see NaN and infinity
FAST = {"contract", "arcp", "nsz", "reassoc", "afn"}
GROW_AFTER = 8
GROW_BELOW = 0.05
NEWTON_MAXIT = 60
# slots of the packed arrays of ``advance`` (compile-time constants in the kernel)
VEC_F0, VEC_F1, VEC_X, VEC_V, VEC_A = range(5)  # vec: loads f0 + f1 tau, state x, v, a
(CF_X0, CF_SPEED, CF_K, CF_P0, CF_P1, CF_FORCE, CF_DELTA) = range(7)  # cf, per contact
CI_WHEEL, CI_RAIL, CI_MODE = range(3)  # ci, per contact
NEWTON_ITS, REJECTED, ACCEPTED, ABOVE_TOL = range(4)  # clock (accumulated)
(TICKS, TICKS_STOP, LEVEL, N_LEVELS, ADAPTIVE, GOOD_STEPS, REC_EVERY,
 SINCE_CHECK) = range(8)  # ctl
(SC_BETA, SC_RAIL_X0, SC_RAIL_L, SC_T_START, SC_TICK, SC_ATOL, SC_RTOL,
 SC_FORCE_LIMIT) = range(8)  # sc


@njit(cache=True, fastmath=FAST)
def band_solve(lrow, lcol, rhs, out):
    """Solve ``L D L^T out = rhs`` (``out`` may be ``rhs``); factors of ``banded.cholesky_band``.

    Half bandwidth 4: the last four results stay in registers and each row depends on the
    previous one through one multiply-add; with a twisted factor (12 extra rows of ``lrow``)
    the top and bottom sweeps run interleaved.  Other widths take the generic loops.
    """
    n = rhs.shape[0]
    b = lrow.shape[1] - 1
    if b == 4 and lrow.shape[0] == n + 12:
        _twisted_solve(lrow, lcol, rhs, out)
        return
    if b == 4:
        y1 = y2 = y3 = y4 = 0.0
        for i in range(n):
            t = rhs[i] - lrow[i, 4] * y4 - lrow[i, 3] * y3 - lrow[i, 2] * y2
            t = t - lrow[i, 1] * y1
            out[i] = t
            y4, y3, y2, y1 = y3, y2, y1, t
        y1 = y2 = y3 = y4 = 0.0
        for j in range(n - 1, -1, -1):
            t = out[j] * lrow[j, 0] - lcol[j, 4] * y4 - lcol[j, 3] * y3 - lcol[j, 2] * y2
            t = t - lcol[j, 1] * y1
            out[j] = t
            y4, y3, y2, y1 = y3, y2, y1, t
        return
    for i in range(n):
        t = rhs[i]
        for k in range(min(b, i), 0, -1):
            t -= lrow[i, k] * out[i - k]
        out[i] = t
    for i in range(n):
        out[i] *= lrow[i, 0]
    for j in range(n - 1, -1, -1):
        t = out[j]
        for k in range(min(b, n - 1 - j), 0, -1):
            t -= lcol[j, k] * out[j + k]
        out[j] = t


@njit(cache=True, fastmath=FAST)
def _twisted_solve(lrow, lcol, rhs, out):
    """The solve of a twisted factor (see ``banded.cholesky_band``): both ends at once."""
    n = rhs.shape[0]
    k = (n - 4) // 2
    nb = n - k - 4
    t1 = t2 = t3 = t4 = 0.0
    u1 = u2 = u3 = u4 = 0.0
    for j in range(max(k, nb)):  # forward: T top-down, B bottom-up
        if j < k:
            t = rhs[j] - lrow[j, 4] * t4 - lrow[j, 3] * t3 - lrow[j, 2] * t2
            t = t - lrow[j, 1] * t1
            out[j] = t
            t4, t3, t2, t1 = t3, t2, t1, t
        if j < nb:
            i = n - 1 - j
            u = rhs[i] - lrow[i, 4] * u4 - lrow[i, 3] * u3 - lrow[i, 2] * u2
            u = u - lrow[i, 1] * u1
            out[i] = u
            u4, u3, u2, u1 = u3, u2, u1, u
    # separator: Schur complement, with the last 4 rows of each block (q = 0..3)
    rs = np.empty(4)
    for a in range(4):
        acc = rhs[k + a]
        for q in range(4):
            it = k - 4 + q  # T rows k-4 .. k-1
            ib = k + 7 - q  # B rows, bottom-up: k+7 .. k+4
            acc -= lrow[n + q, a] * lrow[it, 0] * out[it]
            acc -= lrow[n + 4 + q, a] * lrow[ib, 0] * out[ib]
        rs[a] = acc
    for a in range(4):
        acc = 0.0
        for c in range(4):
            acc += lrow[n + 8 + a, c] * rs[c]
        out[k + a] = acc
    for q in range(4):  # w = y - Z x_S on the blocks' last rows (scaled by D^-1 below)
        it = k - 4 + q
        ib = k + 7 - q
        zt = 0.0
        zb = 0.0
        for c in range(4):
            zt += lrow[n + q, c] * out[k + c]
            zb += lrow[n + 4 + q, c] * out[k + c]
        out[it] -= zt
        out[ib] -= zb
    t1 = t2 = t3 = t4 = 0.0
    u1 = u2 = u3 = u4 = 0.0
    for j in range(max(k, nb) - 1, -1, -1):  # backward: T bottom-up, B top-down
        if j < k:
            t = out[j] * lrow[j, 0] - lcol[j, 4] * t4 - lcol[j, 3] * t3 - lcol[j, 2] * t2
            t = t - lcol[j, 1] * t1
            out[j] = t
            t4, t3, t2, t1 = t3, t2, t1, t
        if j < nb:
            i = n - 1 - j
            u = out[i] * lrow[i, 0] - lcol[i, 4] * u4 - lcol[i, 3] * u3 - lcol[i, 2] * u2
            u = u - lcol[i, 1] * u1
            out[i] = u
            u4, u3, u2, u1 = u3, u2, u1, u


@njit(cache=True, fastmath=FAST)
def load_and_inertia(f0, f1, tau, Md, p, Cd, q, r):
    """``r = f0 + f1 tau + M p + C q`` with ``M``, ``C`` as ``2w + 1`` diagonals.

    ``Md[w + o, i] = M[i, i + o]`` for ``|o| <= w``; ``p``, ``q`` are zero-padded by ``w`` on
    each side.  ``w = 4`` (the track's half bandwidth) has an unrolled, vectorised path.
    """
    n = r.shape[0]
    w = (Md.shape[0] - 1) // 2
    if w == 4:
        for i in range(n):
            r[i] = (f0[i] + f1[i] * tau
                    + Md[0, i] * p[i] + Md[1, i] * p[i + 1] + Md[2, i] * p[i + 2]
                    + Md[3, i] * p[i + 3] + Md[4, i] * p[i + 4] + Md[5, i] * p[i + 5]
                    + Md[6, i] * p[i + 6] + Md[7, i] * p[i + 7] + Md[8, i] * p[i + 8]
                    + Cd[0, i] * q[i] + Cd[1, i] * q[i + 1] + Cd[2, i] * q[i + 2]
                    + Cd[3, i] * q[i + 3] + Cd[4, i] * q[i + 4] + Cd[5, i] * q[i + 5]
                    + Cd[6, i] * q[i + 6] + Cd[7, i] * q[i + 7] + Cd[8, i] * q[i + 8])
        return
    for i in range(n):
        acc = f0[i] + f1[i] * tau
        for d in range(2 * w + 1):
            acc += Md[d, i] * p[i + d] + Cd[d, i] * q[i + d]
        r[i] = acc


@njit(cache=True, fastmath=FAST)
def subtract_columns(x, cols, w0, w1, w2, w3, w4):
    """``x -= sum_k w_k cols[k]`` for the five cached columns of one contact (one pass)."""
    c0, c1, c2, c3, c4 = cols[0], cols[1], cols[2], cols[3], cols[4]
    for i in range(x.shape[0]):
        x[i] -= w0 * c0[i] + w1 * c1[i] + w2 * c2[i] + w3 * c3[i] + w4 * c4[i]


@njit(cache=True, fastmath=FAST)
def newmark_update(x, v, a, xn, a0, a1, a2, a3, a4, a5, dt, gamma, p, q, b):
    """``a' = a0 (x' - x) - a2 v - a3 a``, ``v' = v + dt ((1 - gamma) a + gamma a')``, ``x = x'``;
    also the next step's ``p = a0 x + a2 v + a3 a`` and ``q = a1 x + a4 v + a5 a``
    (offset ``b``)."""
    for i in range(x.shape[0]):
        xi = xn[i]
        ai = a0 * (xi - x[i]) - a2 * v[i] - a3 * a[i]
        vi = v[i] + dt * ((1.0 - gamma) * a[i] + gamma * ai)
        x[i], v[i], a[i] = xi, vi, ai
        p[b + i] = a0 * xi + a2 * vi + a3 * ai
        q[b + i] = a1 * xi + a4 * vi + a5 * ai


@njit(cache=True)
def _hermite(xi, L, N):
    xi2 = xi * xi
    xi3 = xi2 * xi
    N[0] = 1.0 - 3.0 * xi2 + 2.0 * xi3
    N[1] = L * (xi - 2.0 * xi2 + xi3)
    N[2] = 3.0 * xi2 - 2.0 * xi3
    N[3] = L * (xi3 - xi2)


@njit(cache=True)
def contact_geometry(c, t, c_x0, c_speed, rail_x0, rail_L, n_el, N):
    """Element index under wheel ``c`` at time ``t`` (``-1`` if off the rail); fills ``N``."""
    xc = c_x0[c] + c_speed[c] * t
    s = (xc - rail_x0) / rail_L
    e = int(math.floor(s))
    if e == n_el and s - n_el < 1e-9:
        e = n_el - 1
    if e < 0 or e >= n_el:
        return -1
    _hermite(s - e, rail_L, N)
    return e


@njit(cache=True, fastmath=FAST)
def compression(c, x, tau, ci, cf, Ns, e, rail_dofs):
    """Compression ``delta_c = b_c . x + prescribed ends`` (m) of contact ``c`` over the rail
    element ``e`` (shape functions ``Ns[c]``): the wheel DOF, or the prescribed wheel end
    ``p0 + p1 tau`` of a Hertz contact without it, minus the rail under the wheel, or the
    prescribed rail end.  0 for a prescribed-force contact without wheel and rail."""
    d = 0.0
    if ci[CI_WHEEL, c] >= 0:
        d = x[ci[CI_WHEEL, c]]
    elif ci[CI_MODE, c] == 0:
        d = cf[CF_P0, c] + cf[CF_P1, c] * tau
    if ci[CI_RAIL, c]:
        for s in range(4):
            d -= Ns[c, s] * x[rail_dofs[e, s]]
    elif ci[CI_MODE, c] == 0:
        d -= cf[CF_P0, c] + cf[CF_P1, c] * tau
    return d


@njit(cache=True)
def _refresh_columns(c, e, level, c_wheel, c_rail, rail_dofs, lrow, lcol, cols, col_key, unit):
    """Columns ``A^-1 e_k`` for the wheel DOF (slot 0) and the rail DOFs of element ``e``."""
    if col_key[c, 0] == e and col_key[c, 1] == level:
        return
    if c_wheel[c] >= 0 and col_key[c, 1] != level:
        unit[:] = 0.0
        unit[c_wheel[c]] = 1.0
        band_solve(lrow[level], lcol[level], unit, cols[c, 0])
    if c_rail[c]:
        for s in range(4):
            unit[:] = 0.0
            unit[rail_dofs[e, s]] = 1.0
            band_solve(lrow[level], lcol[level], unit, cols[c, 1 + s])
    col_key[c, 0] = e
    col_key[c, 1] = level


@njit(cache=True)
def _solve_small(J, R, dx, m):
    """Gaussian elimination with partial pivoting of ``J dx = R`` (m x m, destroys J, R)."""
    for k in range(m):
        p = k
        for i in range(k + 1, m):
            if abs(J[i, k]) > abs(J[p, k]):
                p = i
        if p != k:
            for j in range(m):
                J[k, j], J[p, j] = J[p, j], J[k, j]
            R[k], R[p] = R[p], R[k]
        for i in range(k + 1, m):
            f = J[i, k] / J[k, k]
            for j in range(k, m):
                J[i, j] -= f * J[k, j]
            R[i] -= f * R[k]
    for k in range(m - 1, -1, -1):
        s = R[k]
        for j in range(k + 1, m):
            s -= J[k, j] * dx[j]
        dx[k] = s / J[k, k]


@njit(cache=True)
def solve_contact_forces(dlin, G, Kh, hertz, f, work_J, work_R, work_dx, tol):
    """Newton on ``f_c = K_c max(dlin_c - sum_d G_cd f_d, 0)^1.5`` for the Hertz contacts.

    ``f`` holds the initial guess on entry and the solution on exit; returns the number of
    iterations, or ``-1`` without convergence.  For one contact the residual is concave and
    increasing in ``f`` so the iteration converges monotonically from any start.
    """
    m = f.shape[0]
    for it in range(1, NEWTON_MAXIT + 1):
        err = 0.0
        scale = 0.0
        for c in range(m):
            if not hertz[c]:
                work_R[c] = 0.0
                for d in range(m):
                    work_J[c, d] = 1.0 if c == d else 0.0
                continue
            delta = dlin[c]
            for d in range(m):
                delta -= G[c, d] * f[d]
            if delta > 0.0:
                sq = math.sqrt(delta)
                h = Kh[c] * delta * sq
                dh = 1.5 * Kh[c] * sq
            else:
                h = 0.0
                dh = 0.0
            work_R[c] = h - f[c]
            for d in range(m):
                work_J[c, d] = (1.0 if c == d else 0.0) + dh * G[c, d]
            err = max(err, abs(work_R[c]))
            scale = max(scale, abs(f[c]), h)
        if err <= tol * scale + 1e-9:
            return it
        _solve_small(work_J, work_R, work_dx, m)
        for c in range(m):
            f[c] = max(f[c] + work_dx[c], 0.0)
    return -1


@njit(cache=True, fastmath=FAST)
def advance(Md, Cd, lrow, lcol, coef, err_mask, vec, cf, ci, rail_dofs, cols, col_key, clock,
            ctl, sc, rec_idx, rec_x, rec_tfy, rec_count, work):
    """Step until ``ticks == ticks_stop`` (or the record buffer is full); return a status code.

    Arguments (packed so that a call is cheap):

    * ``Md, Cd``: M and C as ``2w + 1`` diagonals; ``lrow, lcol``: L D L^T factors per level;
      ``coef[level] = (a0, a1, a2, a3, a4, a5, dt, gamma)``; ``err_mask``: translational DOFs;
    * ``vec = [f0, f1, x, v, a]`` (loads ``f0 + f1 tau``, state);
    * ``cf = [x0, speed, K, p0, p1, force, delta]`` and ``ci = [wheel, rail, mode]`` per contact
      (``wheel = -1`` outside; ``rail`` 1 inside; ``mode`` 0 Hertz, 1 prescribed force
      ``p0 + p1 tau``; otherwise ``p0 + p1 tau`` is the prescribed outside end; ``delta`` is
      the Hertz compression, meaningless for a prescribed force);
    * ``rail_dofs[e]``: the 4 DOFs of rail element e; ``cols, col_key``: cached columns;
    * ``clock = [newton_iterations, rejected_steps, accepted_steps, above_tolerance]``
      (accumulated; the last counts steps accepted at the finest level above the tolerance);
      ``ctl = [ticks, ticks_stop, level, n_levels, adaptive, good_steps, rec_every_ticks,
      steps_since_finite_check]``;
    * ``sc = [beta, rail_x0, rail_L, t_start, tick, atol, rtol, force_limit]``;
    * records: entries ``rec_idx`` of the stacked state ``[x, v, a]`` into ``rec_x``,
      ``[t, forces, compressions]`` into ``rec_tfy``;
    * ``work``: a ``(5, n + 2w)`` zeroed scratch array (rows: r, x_new, p, q, unit).
    """
    f0, f1, x, v, a = vec[VEC_F0], vec[VEC_F1], vec[VEC_X], vec[VEC_V], vec[VEC_A]
    c_x0, c_speed, c_K = cf[CF_X0], cf[CF_SPEED], cf[CF_K]
    c_p0, c_p1, c_force, c_delta = cf[CF_P0], cf[CF_P1], cf[CF_FORCE], cf[CF_DELTA]
    c_wheel, c_rail, c_mode = ci[CI_WHEEL], ci[CI_RAIL], ci[CI_MODE]
    beta, rail_x0, rail_L, t_start = sc[SC_BETA], sc[SC_RAIL_X0], sc[SC_RAIL_L], sc[SC_T_START]
    tick, atol, rtol, force_limit = sc[SC_TICK], sc[SC_ATOL], sc[SC_RTOL], sc[SC_FORCE_LIMIT]
    n = x.shape[0]
    m = c_wheel.shape[0]
    rec_t = rec_tfy[:, 0]
    rec_f = rec_tfy[:, 1:1 + m]
    rec_y = rec_tfy[:, 1 + m:1 + 2 * m]
    n_el = rail_dofs.shape[0]
    b = (work.shape[1] - n) // 2
    r = work[0, :n]
    xn = work[1, :n]
    p = work[2]
    q = work[3]
    unit = work[4, :n]
    N = np.zeros(4)
    Ns = np.zeros((m, 4))
    elem = np.zeros(m, np.int64)
    dlin = np.zeros(m)
    G = np.zeros((m, m))
    fw = np.zeros(m)
    wJ = np.zeros((m, m))
    wR = np.zeros(m)
    wdx = np.zeros(m)
    hertz = c_mode == 0
    cap = rec_t.shape[0]
    n_levels = ctl[N_LEVELS]
    adaptive = ctl[ADAPTIVE]
    rec_every = ctl[REC_EVERY]
    pq_level = -1
    while ctl[TICKS] < ctl[TICKS_STOP]:
        if rec_every > 0 and rec_count[0] >= cap:
            return BUFFER_FULL
        level = ctl[LEVEL]
        step = 1 << (n_levels - 1 - level)  # ticks; the dyadic grid always lands on ticks_stop
        t_new = t_start + (ctl[TICKS] + step) * tick
        tau = t_new - t_start
        a0, a1, a2, a3 = coef[level, 0], coef[level, 1], coef[level, 2], coef[level, 3]
        a4, a5, dt, gamma = coef[level, 4], coef[level, 5], coef[level, 6], coef[level, 7]
        # right-hand side: loads + M p + C q
        if pq_level != level:  # p, q are left by the previous accepted step of this level
            for i in range(n):
                p[b + i] = a0 * x[i] + a2 * v[i] + a3 * a[i]
                q[b + i] = a1 * x[i] + a4 * v[i] + a5 * a[i]
            pq_level = level
        load_and_inertia(f0, f1, tau, Md, p, Cd, q, r)
        # geometry of the contacts; prescribed-force contacts act as loads
        for c in range(m):
            e = contact_geometry(c, t_new, c_x0, c_speed, rail_x0, rail_L, n_el, N)
            if e < 0 and c_rail[c]:
                return OFF_RAIL
            elem[c] = e
            for s in range(4):
                Ns[c, s] = N[s]
            if c_mode[c] == 1:
                fc = c_p0[c] + c_p1[c] * tau
                c_force[c] = fc
                if c_wheel[c] >= 0:
                    r[c_wheel[c]] -= fc
                if c_rail[c]:
                    for s in range(4):
                        r[rail_dofs[e, s]] += N[s] * fc
        band_solve(lrow[level], lcol[level], r, xn)
        # Hertz contacts: superposition + Newton on the contact forces
        newton_ok = True
        if m > 0:
            for c in range(m):
                if hertz[c]:
                    _refresh_columns(c, elem[c], level, c_wheel, c_rail, rail_dofs,
                                     lrow, lcol, cols, col_key, unit)
            for c in range(m):
                dlin[c] = (compression(c, xn, tau, ci, cf, Ns, elem[c], rail_dofs)
                           if hertz[c] else 0.0)
            for c in range(m):
                for dd in range(m):
                    g = 0.0
                    if hertz[c] and hertz[dd]:
                        # b_c^T A^-1 b_dd from the cached columns of contact dd
                        for sd in range(5):
                            if sd == 0:
                                if c_wheel[dd] < 0:
                                    continue
                                bd = 1.0
                            else:
                                if not c_rail[dd]:
                                    break
                                bd = -Ns[dd, sd - 1]
                            col = cols[dd, sd]
                            acc = 0.0
                            if c_wheel[c] >= 0:
                                acc += col[c_wheel[c]]
                            if c_rail[c]:
                                for s in range(4):
                                    acc -= Ns[c, s] * col[rail_dofs[elem[c], s]]
                            g += bd * acc
                    G[c, dd] = g
            for c in range(m):
                fw[c] = c_force[c] if hertz[c] else 0.0
            its = solve_contact_forces(dlin, G, c_K, hertz, fw, wJ, wR, wdx, 1e-12)
            if its < 0:
                newton_ok = False
            else:
                clock[NEWTON_ITS] += its
                for c in range(m):
                    if not hertz[c] or fw[c] == 0.0:
                        continue
                    fc = fw[c]
                    w0 = fc if c_wheel[c] >= 0 else 0.0
                    wr = -fc if c_rail[c] else 0.0
                    subtract_columns(xn, cols[c], w0, wr * Ns[c, 0], wr * Ns[c, 1],
                                     wr * Ns[c, 2], wr * Ns[c, 3])
        # error estimate (adaptive), then the Newmark update in place
        err = 0.0
        if newton_ok and adaptive:
            xmax = 0.0
            emax = 0.0
            fac = dt * dt * (beta - 1.0 / 6.0)
            for i in range(n):
                if err_mask[i]:
                    ai = a0 * (xn[i] - x[i]) - a2 * v[i] - a3 * a[i]
                    xmax = max(xmax, abs(xn[i]))
                    emax = max(emax, abs(fac * (ai - a[i])))
            err = emax / (atol + rtol * xmax)
        if (not newton_ok) or not err <= 1.0:  # also rejects a NaN estimate
            if adaptive and level + 1 < n_levels:
                ctl[LEVEL] = level + 1
                ctl[GOOD_STEPS] = 0
                clock[REJECTED] += 1
                continue
            if not newton_ok:
                return NEWTON_FAILED
            clock[ABOVE_TOL] += 1  # adaptive at the finest level: accepted above the tolerance
        newmark_update(x, v, a, xn, a0, a1, a2, a3, a4, a5, dt, gamma, p, q, b)
        for c in range(m):
            if hertz[c]:
                c_force[c] = fw[c]
            c_delta[c] = compression(c, x, tau, ci, cf, Ns, elem[c], rail_dofs)
            if not (c_force[c] < force_limit):  # also catches NaN
                return FORCE_LIMIT
        ctl[TICKS] += step
        clock[ACCEPTED] += 1
        if adaptive:
            if err < GROW_BELOW:
                ctl[GOOD_STEPS] += 1
            else:
                ctl[GOOD_STEPS] = 0
            if ctl[GOOD_STEPS] >= GROW_AFTER and level > 0 and (ctl[TICKS] % (2 * step)) == 0:
                ctl[LEVEL] = level - 1
                ctl[GOOD_STEPS] = 0
        ctl[SINCE_CHECK] += 1
        if ctl[SINCE_CHECK] >= 64:
            ctl[SINCE_CHECK] = 0
            s = 0.0
            for i in range(n):
                s += x[i] + v[i]
            if not math.isfinite(s):
                return NON_FINITE
        if rec_every > 0 and ctl[TICKS] % rec_every == 0:
            k = rec_count[0]
            rec_t[k] = t_new
            for j in range(rec_idx.shape[0]):  # entries of the stacked state [x, v, a]
                rec_x[k, j] = vec[VEC_X + rec_idx[j] // n, rec_idx[j] % n]
            for c in range(m):
                rec_f[k, c] = c_force[c]
                rec_y[k, c] = c_delta[c]
            rec_count[0] = k + 1
    return DONE
