"""The stability and accuracy map of a case: ``railcosim stability CASE --H 1e-6:1e-3:30``.

For every configuration (split x coupling type x scheme of the paper's eight, or over the soil
the sleeper/soil split's Jacobi and Gauss-Seidel, or for a case split in three, vehicle | track
| soil, its Jacobi and Gauss-Seidel with the case's contact coupling type and order; with the
case's feed-through, predictor and iterations, or the extrapolation orders asked for) and macro
step ``H``, the spectral radius
``rho`` of the one-macro-step map linearised at the static state
(:mod:`railcosim.cosim.stability`), at ``positions`` contact positions across a sleeper bay
(the worst is kept), and an accuracy indicator: the relative deviation of the co-simulated
one-step map from the monolithic one (same micro-step) on the loaded shape set in motion
(``v = 2 pi PROBE_HZ x_static``, ``x = a = 0``, coupling values consistent), at the first
position (rigid foundation only: the soil has no monolithic reference here):

    accuracy = max(|dx_c - dx_m| / |dx_m|, |dv_c - dv_m| / |dv_m|)   (infinity norms)

The static states are solved once per contact position and shared by every configuration
and H (rigid: the monolithic statics; soil: the master's coupled static fixed point, once per
configuration); each subsystem factorises its operator once per micro-step size.

Verdicts per (configuration, H).  First the growth ``g`` over the second half of a power
iteration of ``n = growth_steps(H)`` applications of the map (cheap, and unaffected by the
track modes clustered at ``|lambda| = 1`` that keep ARPACK from converging on a stable map),
stopped as soon as ``g`` exceeds ``GROWTH_UNSTABLE``; where it grew (``g > GROWTH_STABLE``),
ARPACK (``ARPACK_RESTARTS`` restarts from the test's final direction) for the spectral
radius, else the power iteration's mean growth per application.
*Unstable* when at some position a converged eigenvalue exceeds ``1 + RHO_MARGIN`` in
magnitude or ``g > GROWTH_UNSTABLE``; *stable* when at every position ``g <= GROWTH_STABLE``
or the dominant eigenvalues converged within ``1 + RHO_MARGIN``; *undetermined* otherwise.
Resolution: "stable" bounds the growth per macro step by ``GROWTH_STABLE^(2/n)`` (1.0014 at
n = 1000, 1.007 at n = 200), i.e. a mode growing more slowly than that over the test's
``n H`` seconds is not seen.  For a stable H the spectral radius reported is that bound.
The largest stable H of a configuration is the largest H of the sweep with every smaller one
stable.

Before a run (:func:`run_warning`): the growth test of the run's own configuration at its H,
at ``CHECK_POSITIONS`` contact positions.
"""
from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..cosim.split import THREE
from ..cosim.stability import DENSE, EPS, StepMap
from ..errors import SubsystemDiverged
from ..integrate.newmark import Newmark
from ..io.results import written
from ..model.build import build_system
from .cosim import make_master
from .monolithic import monolithic_static
from .sides import (
    SIDES,
    build_sides,
    integration_order,
    ordered_start,
    structural_side,
    three_subsystems,
)

PROBE_HZ = 50.0  # frequency of the accuracy probe (the wheel-on-track P2 band) [Hz]
RHO_MARGIN = 1e-3  # above the difference's accuracy and the undamped modes' |lambda| = 1
GROWTH_STABLE, GROWTH_UNSTABLE = 2.0, 10.0
ARPACK_RESTARTS = 1  # where the perturbation grew, from its direction (k = 2)
CHECK_POSITIONS = 2  # contact positions of the check before a run (on a sleeper, mid-bay)


def growth_steps(H: float) -> int:
    """Applications in the power iteration: 1 ms of simulated time, within [200, 1000]."""
    return int(min(max(round(1e-3 / H), 200), 1000))


PAPER = [(split, coupling, scheme) for split in ("wheel_rail", "rail_sleeper")
         for coupling in ("X-X", "X-T") for scheme in ("jacobi", "gauss_seidel")]
SCHEMES = ("jacobi", "gauss_seidel")
SOIL = [("sleeper_soil", "X-T", scheme) for scheme in SCHEMES]


@dataclass
class StabilityMap:
    labels: list[str]
    H: np.ndarray
    positions: np.ndarray      # contact position in the bay, fraction of the sleeper spacing
    rho: np.ndarray            # (config, H, position)
    source: np.ndarray         # (config, H, position) of rho: 1 ARPACK converged, 0 ARPACK
                               # partial (a lower bound), -1 the growth test's bound, -2 its
                               # growth per macro step (ARPACK found nothing)
    growth: np.ndarray         # (config, H, position) growth test (NaN: dense map)
    accuracy: np.ndarray       # (config, H) (NaN: no monolithic reference, the soil)
    wall: float

    @property
    def worst(self) -> np.ndarray:
        """(config, H): the largest rho over the positions (NaN where none is known)."""
        r = np.where(np.isnan(self.rho), -np.inf, self.rho).max(axis=2)
        return np.where(np.isinf(r), np.nan, r)

    def verdict(self) -> np.ndarray:
        """(config, H): 1 stable, -1 unstable, 0 undetermined (module docstring)."""
        return _verdict(self.rho, self.source, self.growth)

    def largest_stable(self) -> list[float]:
        out = []
        for ok in self.verdict() == 1:
            n = len(ok) if ok.all() else int(np.argmin(ok))
            out.append(float(self.H[n - 1]) if n else float("nan"))
        return out


def _verdict(rho, source, growth) -> np.ndarray:
    """Verdicts over the last axis (the positions): 1 stable, -1 unstable, 0 undetermined."""
    eig = source >= 0
    unstable = np.any((eig & (rho > 1 + RHO_MARGIN)) | (growth > GROWTH_UNSTABLE), axis=-1)
    stable = np.all(((source == 1) & (rho <= 1 + RHO_MARGIN)) | (growth <= GROWTH_STABLE),
                    axis=-1)
    return np.where(unstable, -1, np.where(stable, 1, 0))


def parse_sweep(text: str) -> np.ndarray:
    """``LO:HI:N`` (log-spaced, N values) or a comma list of macro steps [s]."""
    if ":" in text:
        lo, hi, n = text.split(":")
        lo, hi, n = float(lo), float(hi), int(n)
        if not (0 < lo <= hi and n >= 1):
            raise ValueError(f"--H: {text!r}; expected LO:HI:N with 0 < LO <= HI, N >= 1")
        return np.geomspace(lo, hi, n)
    values = np.array([float(v) for v in text.split(",")])
    if not np.all(values > 0):
        raise ValueError(f"--H: {text!r}; macro steps must be > 0")
    return values


def configurations(case, extrapolations=None) -> list:
    """The cases of the paper's eight configurations, or over the soil the sleeper/soil
    split's two schemes, or of a case split in three its two schemes with its contact coupling
    (x the extrapolation orders asked for)."""
    if case.cosim.split == THREE:
        splits = [(THREE, case.cosim.coupling, scheme) for scheme in SCHEMES]
    else:
        splits = SOIL if case.foundation.type == "soil" else PAPER
    out = []
    for split, coupling, scheme in splits:
        for p in extrapolations or [case.cosim.extrapolation]:
            cosim = case.cosim.model_copy(update=dict(split=split, coupling=coupling,
                                                      scheme=scheme, extrapolation=p))
            out.append(case.model_copy(update=dict(cosim=cosim)))
    return out


def label(case) -> str:
    c = case.cosim
    short = {"wheel_rail": "W/R", "rail_sleeper": "R/S", "sleeper_soil": "S/S",
             THREE: "W/R+S/S"}[c.split]
    it = f" it<={c.iterations.max}" if c.iterations.max > 1 else ""
    return f"{short} {c.coupling} {'J' if c.scheme == 'jacobi' else 'GS'} p{c.extrapolation}{it}"


def contact_times(case, fractions) -> list[float]:
    """Times at which the front contact is ``fraction`` of a bay past the sleeper just ahead
    of its start [s]."""
    sp = case.track.sleeper_spacing
    x = np.ceil(case.x_front_at_zero / sp) * sp + np.asarray(fractions, float) * sp
    return list((x - case.x_front_at_zero) / case.motion.speed)


@dataclass
class Statics:
    """The rigid-foundation system's static states with the contacts at ``times``, solved
    once (:func:`~railcosim.runs.monolithic.monolithic_static`) and shared by every
    configuration."""

    system: object
    structure: object
    x: dict

    @classmethod
    def solve(cls, case, times) -> "Statics":
        system = build_system(case)
        s = monolithic_static(system)[0]
        return cls(system, s, {t: monolithic_static(system, t, s)[1] for t in times})

    def index(self, labels) -> np.ndarray:
        where = {lab: i for i, lab in enumerate(self.structure.labels)}
        return np.array([where[lab] for lab in labels], int)

    def monolithic_step(self, case, t: float, H: float, v: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Perturbation of (x, v) after one step H from x_static + 0, v (difference)."""
        x0 = self.x[t]
        opts = case.integrator_options()
        ends = []
        for scale in (0.0, 1.0):
            nm = Newmark(self.structure, opts["dt_max"], force_limit=opts["force_limit"])
            nm.set_state(t, x0, scale * v, np.zeros_like(x0))
            nm.advance(H)
            ends.append((nm.x.copy(), nm.v.copy()))
        return ends[1][0] - ends[0][0], ends[1][1] - ends[0][1]


def _probe(statics: Statics, t: float) -> np.ndarray:
    """The accuracy probe's velocity field: the loaded shape set in motion at PROBE_HZ."""
    return 2 * np.pi * PROBE_HZ * statics.x[t]


def monolithic_probes(case, statics: Statics, t: float, Hs) -> list:
    """``(dx_m, dv_m)`` per H: the monolithic one-step response to the probe (per unit eps)."""
    v, out = _probe(statics, t), []
    for H in Hs:
        dx, dv = statics.monolithic_step(case, t, H, v * EPS)
        out.append((dx / EPS, dv / EPS))
    return out


def _accuracy(step: StepMap, sides, statics: Statics, t: float, reference) -> float:
    """The indicator of the module docstring (``reference``: the monolithic response)."""
    v = _probe(statics, t)
    d = np.zeros(step.n)
    pos, where = 0, []
    for sub in step.m.subs:
        n = len(sub.labels())
        idx = statics.index(sub.labels())
        d[pos + n:pos + 2 * n] = v[idx] / step.scale[pos + n:pos + 2 * n]
        where.append((pos, n, idx))
        pos += 3 * n
    out = step.apply(d, exchange=True) * step.scale
    dx_c, dv_c = np.zeros_like(v), np.zeros_like(v)
    for p, n, idx in where:
        dx_c[idx], dv_c[idx] = out[p:p + n], out[p + n:p + 2 * n]
    dx_m, dv_m = reference
    return max(float(np.max(np.abs(dx_c - dx_m)) / np.max(np.abs(dx_m))),
               float(np.max(np.abs(dv_c - dv_m)) / np.max(np.abs(dv_m))))


def _started(c, times, statics: Statics | None):
    """The master of configuration ``c``, its subsystems (``[upper, lower]``, or vehicle,
    track and soil) and its saved static states with the contact at each of ``times`` (all
    solved before any step: the soil keeps its static factor for them)."""
    if c.cosim.iterations.max > 1:  # the map's difference needs a far tighter fixed point
        its = c.cosim.iterations.model_copy(update=dict(tolerance=1e-13))
        c = c.model_copy(update=dict(cosim=c.cosim.model_copy(update=dict(iterations=its))))
    if statics is None:  # over the soil: the coupled static fixed point at each time
        sides = three_subsystems(c) if c.cosim.split == THREE else build_sides(c)
        order, guess = ordered_start(c, sides)
    else:
        sides = [structural_side(c, side, statics.system, (statics.structure, statics.x[t]))
                 for side, t in zip(SIDES, times[:1] * 2, strict=True)]
        order, guess = integration_order(c, *sides), None
    master = make_master(c, order)
    states = []
    for t in times:
        if statics is not None:
            for sub in sides:
                sub.start = statics.x[t][statics.index(sub.labels())]
        master.initialize(t, guess)
        states.append(master.save_state())
    return master, sides, states


def _map_one(c, Hs, times, statics: Statics | None, probes=None):
    """``(rho, source, growth, accuracy)`` of configuration ``c`` over ``Hs`` (x ``times``,
    the contact positions) (accuracy at ``times[0]`` against the monolithic ``probes``, NaN
    without)."""
    master, sides, starts = _started(c, times, statics)
    shape = (len(Hs), len(times))
    rho, src, grow = np.full(shape, np.nan), np.full(shape, -1), np.full(shape, np.nan)
    acc = np.full(len(Hs), np.nan)
    for pi, (t, start) in enumerate(zip(times, starts, strict=True)):
        for hi, H in enumerate(Hs):
            master.restore_state(start)
            master.predictor.reset(t, master.u)
            step = StepMap(master, H)
            n = growth_steps(H)
            g, rate = step.growth(n, GROWTH_UNSTABLE) if step.n > DENSE else (np.nan, np.nan)
            grow[hi, pi] = g
            if g <= GROWTH_STABLE:
                rho[hi, pi] = g ** (2 / n)
            else:
                r, ok = step.spectral_radius(k=2, restarts=ARPACK_RESTARTS, v0=step.last)
                rho[hi, pi], src[hi, pi] = (r, int(ok)) if np.isfinite(r) else (rate, -2)
            if probes is not None and pi == 0:
                acc[hi] = _accuracy(step, sides, statics, t, probes[hi])
    for sub in sides:
        sub.terminate()
    return rho, src, grow, acc


def stability_map(case, Hs, positions: int = 4, extrapolations=None, log=None,
                  jobs: int = 1) -> StabilityMap:
    """The map over ``Hs`` for the configurations of ``case`` (module docstring), the
    (configuration, position) pairs shared among ``jobs`` processes."""
    t_wall = time.perf_counter()
    cases = configurations(case, extrapolations)
    fractions = np.arange(positions) / positions
    times = contact_times(case, fractions)
    Hs = np.asarray(Hs, float)
    statics = None if case.foundation.type == "soil" else Statics.solve(case, times)
    probes = monolithic_probes(case, statics, times[0], Hs) if statics else None
    shape = (len(cases), len(Hs), len(times))
    rho, src, grow = np.full(shape, np.nan), np.full(shape, -1), np.full(shape, np.nan)
    acc = np.full(shape[:2], np.nan)
    # a task maps a configuration at its positions, building its sides and their
    # factorisations once for all of them; (configuration, position) tasks on the rigid
    # foundation when processes share them (balance: X-X configurations cost twice X-T)
    every = list(range(len(times)))
    groups = [[i] for i in every] if statics and jobs > 1 else [every]
    with ProcessPoolExecutor(jobs) if jobs > 1 else nullcontext() as pool:
        run = pool.submit if pool else _Now
        futures = {(ci, tuple(g)): run(_map_one, c, Hs, [times[i] for i in g], statics,
                                       probes if g[0] == 0 else None)
                   for ci, c in enumerate(cases) for g in groups}
        for (ci, g), fut in futures.items():
            rho[ci][:, g], src[ci][:, g], grow[ci][:, g], a = fut.result()
            if g[0] == 0:
                acc[ci] = a
            if log and g[-1] == len(times) - 1:
                log(f"{label(cases[ci])} mapped ({time.perf_counter() - t_wall:.1f} s)")
    return StabilityMap([label(c) for c in cases], Hs, fractions, rho, src, grow, acc,
                        time.perf_counter() - t_wall)


class _Now:
    """A computation in this process with the interface of a future."""

    def __init__(self, fn, *args):
        self.fn, self.args = fn, args

    def result(self):
        return self.fn(*self.args)


def run_warning(case) -> str | None:
    """The warning before a run whose configuration the map calls unstable at its macro step
    (``CHECK_POSITIONS`` contact positions, the growth test only: about a second), None when
    it does not or the check does not apply (``cosim.check_stability = false``, neither a
    rigid-foundation co-simulation with railcosim's own sides nor the split in three, an
    adaptive macro step)."""
    c = case.cosim
    three = c.split == THREE
    if (not c.check_stability or case.solver.method != "cosim" or c.adaptive
            or (case.foundation.type != "rigid" and not three) or c.upper.fmu or c.lower.fmu):
        return None
    H = c.macro_step
    times = contact_times(case, np.arange(CHECK_POSITIONS) / CHECK_POSITIONS)
    statics = None if three else Statics.solve(case, times)
    n = growth_steps(H)
    master, sides, starts = _started(case, times, statics)
    try:
        for t, start in zip(times, starts, strict=True):
            master.restore_state(start)
            try:
                g, rate = StepMap(master, H).growth(n, GROWTH_UNSTABLE)
            except SubsystemDiverged as exc:
                return (f"the stability check's perturbed macro step diverged ({exc}): the "
                        f"configuration may be unstable at H = {H:g} s")
            if g > GROWTH_UNSTABLE:
                x = case.x_front_at_zero + case.motion.speed * t
                return (f"the stability map calls this configuration unstable at H = {H:g} s "
                        f"(a perturbation grows about {rate:.4g}x per macro step with the "
                        f"contact at x = {x:.3f} m); `railcosim stability` maps H, "
                        "cosim.check_stability = false skips this check")
        return None
    finally:
        for sub in sides:
            sub.terminate()


def write_map(result: StabilityMap, out: Path) -> tuple[Path, Path]:
    """``out`` (.nc) and ``out.png``, each written to a temporary name and renamed."""
    import matplotlib
    import xarray as xr
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out = Path(out)
    ds = xr.Dataset(
        {"spectral_radius": (("configuration", "H", "position"), result.rho,
                             {"long_name": "spectral radius of the one-macro-step map (see "
                              "rho_source)"}),
         "rho_source": (("configuration", "H", "position"), result.source.astype(np.int8),
                        {"flag_values": "1 ARPACK converged, 0 ARPACK partial (lower bound), "
                         "-1 growth-test bound, -2 growth per macro step"}),
         "growth": (("configuration", "H", "position"), result.growth,
                    {"long_name": "growth of a perturbation over the second half of the test"}),
         "worst_spectral_radius": (("configuration", "H"), result.worst),
         "verdict": (("configuration", "H"), result.verdict().astype(np.int8),
                     {"flag_values": "1 stable, -1 unstable, 0 undetermined"}),
         "accuracy": (("configuration", "H"), result.accuracy,
                      {"long_name": "relative deviation of the one-step map from the monolithic"}),
         "largest_stable_H": (("configuration",), np.array(result.largest_stable()),
                              {"units": "s"})},
        coords={"configuration": result.labels, "H": ("H", result.H, {"units": "s"}),
                "position": ("position", result.positions,
                             {"long_name": "contact position in the bay / sleeper spacing"})},
        attrs={"rho_margin": RHO_MARGIN, "wall_time_s": result.wall})
    with written(out, overwrite=True) as tmp:  # the CLI checked the name (--overwrite)
        ds.to_netcdf(tmp)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.5))
    for i, lab in enumerate(result.labels):
        a1.loglog(result.H, result.worst[i], label=lab)
        a2.loglog(result.H, result.accuracy[i], label=lab)
    a1.axhline(1 + RHO_MARGIN, color="k", lw=0.8, ls="--")
    a1.set(xlabel="H [s]", ylabel="worst spectral radius over the bay", title="stability")
    a2.set(xlabel="H [s]", ylabel="deviation from the monolithic step", title="accuracy")
    a1.legend(fontsize=7)
    fig.tight_layout()
    png = out.with_suffix(".png")
    with written(png, overwrite=True) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return out, png


def summary(result: StabilityMap) -> list[str]:
    """One line per configuration: largest stable H, worst rho, and the most accurate stable
    configuration per H."""
    lines = [f"{'configuration':24s} {'largest stable H':>17s} {'unstable':>9s} "
             f"{'undetermined':>13s}"]
    verdict = result.verdict()
    for lab, hs, v in zip(result.labels, result.largest_stable(), verdict, strict=False):
        lines.append(f"{lab:24s} {hs:17.3g} {int(np.sum(v == -1)):9d} {int(np.sum(v == 0)):13d}")
    for hi, H in enumerate(result.H):
        ok = verdict[:, hi] == 1
        acc = np.where(ok & ~np.isnan(result.accuracy[:, hi]), result.accuracy[:, hi], np.inf)
        if np.isfinite(acc).any():
            best = int(np.argmin(acc))
            lines.append(f"H = {H:.3g} s: most accurate stable: {result.labels[best]} "
                         f"(deviation {acc[best]:.3g})")
        elif ok.any():  # no monolithic reference (the soil)
            stable = ", ".join(lab for lab, k in zip(result.labels, ok, strict=True) if k)
            lines.append(f"H = {H:.3g} s: stable: {stable}")
        else:
            lines.append(f"H = {H:.3g} s: no stable configuration")
    return lines
