"""The stability and accuracy map of a case: ``railcosim stability CASE --H 1e-6:1e-3:30``.

For every configuration (split x coupling type x scheme of the paper's eight, or over the soil
the sleeper/soil split's Jacobi and Gauss-Seidel, or for a case split in three, vehicle | track
| soil, its Jacobi and Gauss-Seidel with the case's contact coupling type and order; with the
case's feed-through, predictor and iterations, or the extrapolation orders asked for) and macro
step ``H``, the spectral radius
``rho`` of the one-macro-step map linearised at the static state
(:mod:`railcosim.cosim.stability`), at ``positions`` contact positions across a sleeper bay
(the worst is kept), and a predicted error (rigid foundation only: the soil has no monolithic
reference here): the co-simulation and the monolithic integration of the case over an
accuracy window of ``WINDOW`` s, both started static as a run starts and with the wheel
reaching the case's reference position at the window's end (as the runs reach it at their
snapshot), compared as ``reproduce fig10`` compares runs (:func:`window_error`):

    accuracy = max |w_c - w_m| / max |w_m|    (rail deflection at the window's end)

The one-step map cannot give this: a stable run's error is its response to the moving wheel
load (the bowl and the sleeper-passing excitation), which a map frozen at one contact
position does not contain; this response settles within a few sleeper bays on the
rail/sleeper splits, so a window shorter than the run predicts it (``WINDOW``: 2.8 bays at
300 km/h, past the start transient).  The window is skipped where the first position is
already unstable.

The static states are solved once per contact position and shared by every configuration
and H (rigid: the monolithic statics; soil: the master's coupled static fixed point, once per
configuration); each subsystem factorises its operator once per micro-step size.

Verdicts per (configuration, H), for a run of the case's ``t_end`` (``N = t_end / H`` macro
steps).  First the growth ``g`` over the second half (``m`` applications) of a power
iteration of ``n = growth_steps(H)`` applications of the map (cheap, and unaffected by the
track modes clustered at ``|lambda| = 1`` that keep ARPACK from converging on a stable map),
stopped as soon as ``g`` exceeds ``GROWTH_UNSTABLE``; where it grew (``g > GROWTH_STABLE``),
ARPACK (``ARPACK_RESTARTS`` restarts from the test's final direction) for the spectral
radius, else the power iteration's mean growth per application.
Compounding: the run flags a growth (:func:`railcosim.runs.watch.growing`) when the
contact-force swing of its second half exceeds ``GROWTH`` times that of the quarter before,
i.e. when a mode grows by ``GROWTH`` over about ``N / 2`` macro steps; a measured growth
per macro step ``g^(1/m)`` (or a converged ``rho``) is therefore compounded over ``N / 2``:
The map frozen at one contact position misses growth that the contact's motion across the
bays brings (J W/R X-T at 5e-5 s: no growth over 2000 frozen applications, while the run's
deviation doubles every 5 ms): where it takes at most ``MOVING_CAP`` applications, the same
test is also run along the path (:func:`_moving`), each application the map linearised at
the static state with the contacts where they are at that macro step (``PATH_POINTS``
static states per bay, linear in between), over ``MOVING_TIME`` (at most the run's time
left), from the first position; it is one more position of the verdict.
A decaying transient of the random start can hide a growing mode from a short test (GS R/S
X-T at 5e-4 s: the map has |lambda| = 1.011 at 78 Hz, dense eigenvalues, but the norm of a
start decaying at 0.995 per application dominates for about 350 applications, and the test of
200 measures g = 0.6): where the predicted error is above ``ERROR_BOUND`` and the frozen and
path tests found no growth at the first position, the *long test* repeats the growth test
there over ``LONG_RUNS`` times the run's ``N`` macro steps (:func:`long_steps`: where that
is longer than the growth test and at most ``LONG_CAP`` applications; the cost of about two
runs of the case, for these pairs only); it is one more position of the verdict.
The frozen positions after the first ``PATH_POSITIONS`` are mapped afterwards, only where the
first and the path leave the verdict open (not unstable), and where the path ran only where the
perturbation grew along it (``g > PATH_DECAYED``): a path that crosses them (7 bays on the
default case), its map linearised where the contact is, with the perturbation decaying; they
claim nothing where not mapped.  Their frozen tests at large H were the map's most expensive
part (``200 H / dt`` micro-steps each); the growth along the path of the default case's
stable configurations is at most 1.31, of GS W/R X-T at 1.49e-4 s 1.93 (below
``GROWTH_STABLE``), where frozen positions grow and the run's contact opens.
*Unstable* when at some position ``g > GROWTH_STABLE`` (beyond the norm oscillation of the
neutral modes: stable maps measure up to 1.7) and ``g^(N / 2m) > GROWTH``, or a converged
eigenvalue has ``|lambda| > 1 + RHO_MARGIN`` and ``|lambda|^(N/2) > GROWTH``; *stable* when
at every position ``g <= GROWTH_STABLE`` or the dominant eigenvalues converged within
``1 + RHO_MARGIN``; *undetermined* otherwise; *error above the bound* (2) when it would be
stable but the predicted error exceeds ``ERROR_BOUND``: not counted as stable, its
boundedness not claimed (a growth can stay hidden beyond the long test, or past ``LONG_CAP``).
Resolution: "stable" bounds the growth per macro step of the test's perturbation by
``GROWTH_STABLE^(1/m)`` (1.0014 at n = 1000, 1.007 at n = 200; not that of a mode its
transient still hides, above); compounded over a run of ``N / 2 > m`` macro steps that bound
exceeds ``GROWTH``, so the frozen map alone does not prove a long run bounded: the predicted
error, from the nonlinear co-simulation with the contact moving, is the second check (the
frozen map misses instabilities the moving contact brings: ``docs/conclusions_fig10.md``).
For a stable H the spectral radius reported is the test's measured ``g^(2/n)``.
The largest stable H of a configuration is the largest H of the sweep with every smaller one
stable (verdict 1).

Before a run (:func:`run_warning`): the growth test of the run's own configuration at its H,
at ``CHECK_POSITIONS`` contact positions, compounded over the run's macro steps.
"""
from __future__ import annotations

import sys
import time
from concurrent.futures import FIRST_COMPLETED, wait
from contextlib import nullcontext
from dataclasses import dataclass
from itertools import product
from pathlib import Path

import numpy as np

from ..cosim.split import THREE
from ..cosim.stability import DENSE, StepMap, power_growth
from ..errors import SubsystemDiverged
from ..integrate.newmark import Newmark
from ..io.results import written
from ..model.build import build_system
from .cosim import make_master
from .monolithic import monolithic_static
from .pool import WorkerPool
from .sides import (
    SIDES,
    build_sides,
    integration_order,
    ordered_start,
    structural_side,
    three_subsystems,
)
from .watch import GROWTH

ERROR_BOUND = 0.05  # largest predicted error of a "stable" verdict (of the peak deflection)
WINDOW = 0.02  # accuracy window [s]: 2.8 sleeper bays at 300 km/h, past the start transient
RHO_MARGIN = 1e-3  # above the difference's accuracy and the undamped modes' |lambda| = 1
GROWTH_STABLE, GROWTH_UNSTABLE = 2.0, 10.0
ARPACK_RESTARTS = 1  # where the perturbation grew, from its direction (k = 2)
CHECK_POSITIONS = 2  # contact positions of the check before a run (on a sleeper, mid-bay)
MOVING_TIME = 0.05  # s of the test along the path: 7 bays at 300 km/h (a growth of 60 /s
                    # is e^1.5 over its second half, beyond the neutral modes' oscillation)
MOVING_CAP = 1000  # its applications at most: run where H >= its duration / MOVING_CAP
PATH_POINTS = 16  # static states per sleeper bay along the path (linear in between)
LONG_RUNS = 2  # the long test of an "E" candidate: this many times the run's macro steps,
LONG_CAP = 2000  # at most this many applications (else not run)
PATH_POSITIONS = 1  # frozen positions mapped at every H (with the path and the window)
PATH_DECAYED = 1.0  # the path's growth up to which the others are not mapped (it crosses them)


def growth_steps(H: float) -> int:
    """Applications in the power iteration: 1 ms of simulated time, within [200, 1000]."""
    return int(min(max(round(1e-3 / H), 200), 1000))


def long_steps(H: float, t_end: float) -> int:
    """Applications of the long test: ``LONG_RUNS`` times the run's ``t_end / H`` macro steps
    (0: not run, beyond ``LONG_CAP`` or not longer than :func:`growth_steps`)."""
    n = LONG_RUNS * int(round(t_end / H))
    return n if growth_steps(H) < n <= LONG_CAP else 0


def moving_steps(H: float, path: float) -> int:
    """Applications of the test along a path of ``path`` s (0: not run, above MOVING_CAP)."""
    n = int(round(path / H))
    return n if 2 <= n <= MOVING_CAP else 0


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
    accuracy: np.ndarray       # (config, H) predicted error (NaN: no monolithic reference,
                               # the soil, or unstable at the first position)
    moving: np.ndarray         # (config, H) growth along the path (NaN: not run)
    path: float                # duration of the path [s]
    t_end: float               # the run's duration [s] (the verdict's growth window)
    wall: float
    long: np.ndarray | None = None  # (config, H) growth of the long test (NaN: not run)
    mapped: np.ndarray | None = None  # (config,) finished (None: all; the map interrupted)

    @property
    def status(self) -> str:
        """``completed``, or ``interrupted`` when some configuration was not mapped."""
        return "completed" if self.mapped is None or self.mapped.all() else "interrupted"

    @property
    def worst(self) -> np.ndarray:
        """(config, H): the largest rho over the positions (NaN where none is known)."""
        r = np.where(np.isnan(self.rho), -np.inf, self.rho).max(axis=2)
        return np.where(np.isinf(r), np.nan, r)

    def verdict(self) -> np.ndarray:
        """(config, H): 1 stable, -1 unstable, 0 undetermined, 2 error above the bound
        (module docstring)."""
        out = _verdict(self.rho, self.source, self.growth, self.H, self.t_end, self.accuracy,
                       self.moving, self.path, self.long)
        if self.mapped is not None:
            out[~self.mapped] = 0  # not mapped: undetermined (its positions claim nothing)
        return out

    def largest_stable(self) -> list[float]:
        out = []
        for ok in self.verdict() == 1:
            n = len(ok) if ok.all() else int(np.argmin(ok))
            out.append(float(self.H[n - 1]) if n else float("nan"))
        return out


def _verdict(rho, source, growth, Hs, t_end: float, accuracy=None, moving=None,
             path: float = 0.0, long=None) -> np.ndarray:
    """Verdicts over the last axis (the positions; the one before is ``Hs``) for a run of
    ``t_end`` s (module docstring): 1 stable, -1 unstable, 0 undetermined, 2 not found
    unstable but the predicted error ``accuracy`` above ``ERROR_BOUND``; ``moving``: the
    growth along a path of ``path`` s, ``long``: that of the long test (NaN: not run), each
    one more position.  A position not mapped (``rho`` and ``growth`` NaN) claims nothing."""
    Hs = np.asarray(Hs, float)
    m = np.broadcast_to(np.array([growth_steps(H) - growth_steps(H) // 2 for H in Hs])[:, None],
                        rho.shape)
    for extra, steps in ((moving, lambda H: moving_steps(H, path)),
                         (long, lambda H: long_steps(H, t_end))):
        if extra is None:
            continue
        n = np.array([steps(H) for H in Hs])[:, None]
        m = np.concatenate([m, np.broadcast_to(np.maximum(n - n // 2, 1), extra.shape + (1,))],
                           -1)
        nan = np.full(np.shape(extra) + (1,), np.nan)
        rho, growth = np.concatenate([rho, nan], -1), np.concatenate([growth, extra[..., None]], -1)
        source = np.concatenate([source, np.full(nan.shape, -1)], -1)
    half = (t_end / Hs / 2)[:, None]  # the run's growth window: its second half [macro steps]
    eig = source >= 0
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        run_growth = np.where(eig, rho ** half, growth ** (half / m))
    grows = np.where(eig, rho > 1 + RHO_MARGIN, growth > GROWTH_STABLE) & (run_growth > GROWTH)
    unstable = np.any(grows, axis=-1)
    not_mapped = np.isnan(rho) & np.isnan(growth)  # the path not run, a position skipped
    ok = ((source == 1) & (rho <= 1 + RHO_MARGIN)) | (growth <= GROWTH_STABLE) | not_mapped
    out = np.where(unstable, -1, np.where(np.all(ok, axis=-1), 1, 0))
    if accuracy is not None:
        out = np.where((out == 1) & (accuracy > ERROR_BOUND), 2, out)
    return out


def parse_sweep(text: str) -> np.ndarray:
    """``LO:HI:N`` (log-spaced, N values) or a comma list of macro steps [s]."""
    if ":" in text:
        try:
            lo, hi, n = text.split(":")
            lo, hi, n = float(lo), float(hi), int(n)
        except ValueError:
            lo = hi = n = 0
        if not (0 < lo <= hi and n >= 1):
            raise ValueError(f"--H: {text!r}; expected LO:HI:N with 0 < LO <= HI, N >= 1")
        return np.geomspace(lo, hi, n)
    try:
        values = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise ValueError(f"--H: {text!r}; expected LO:HI:N or a comma list of macro steps "
                         "[s]") from None
    if not np.all(values > 0):
        raise ValueError(f"--H: {text!r}; macro steps must be > 0")
    return values


def configurations(case, extrapolations=None, feedthroughs=None, iterations=None) -> list:
    """The cases of the paper's eight configurations, or over the soil the sleeper/soil
    split's two schemes, or of a case split in three its two schemes with its contact coupling
    (x the extrapolation orders, feed-throughs and iteration limits asked for; the case's own
    otherwise).  Jacobi without interpolation (Gauss-Seidel only: the case's); a
    configuration whose feed-throughs coincide (:func:`feedthrough_matters`) once, with the
    first feed-through asked for."""
    if case.cosim.split == THREE:
        splits = [(THREE, case.cosim.coupling, scheme) for scheme in SCHEMES]
    else:
        splits = SOIL if case.foundation.type == "soil" else PAPER
    out = []
    c = case.cosim
    feeds, passes, orders = (list(dict.fromkeys(asked or [own])) for asked, own in (
        (feedthroughs, c.feedthrough), (iterations, c.iterations.max),
        (extrapolations, c.extrapolation)))
    for (split, coupling, scheme), ft, n, p in product(splits, feeds, passes, orders):
        its = c.iterations.model_copy(update=dict(max=n))
        cosim = c.model_copy(update=dict(
            split=split, coupling=coupling, scheme=scheme, feedthrough=ft, iterations=its,
            extrapolation=p, interpolation=c.interpolation if scheme == "gauss_seidel" else 0))
        if ft == feeds[0] or feedthrough_matters(cosim):
            out.append(case.model_copy(update=dict(cosim=cosim)))
    return out


def feedthrough_matters(cosim) -> bool:
    """Whether ``cosim.feedthrough`` changes the coupling: Jacobi with an output that depends
    on the partner's (the force of an X-T or T-X contact cut, or the split in three's ballast,
    X towards the soil); ``held`` and ``exchange`` coincide for Gauss-Seidel and X-X
    (:mod:`railcosim.cosim.master`)."""
    return cosim.scheme == "jacobi" and (cosim.coupling != "X-X" or cosim.split == THREE)


def label(case, feedthrough: bool = False) -> str:
    """E.g. ``W/R X-T J p0``, ``R/S X-X GS p1 i1 it<=20`` (the Gauss-Seidel interpolation
    order where > 0); ``feedthrough``: with it (``held``) where it matters
    (:func:`feedthrough_matters`)."""
    c = case.cosim
    short = {"wheel_rail": "W/R", "rail_sleeper": "R/S", "sleeper_soil": "S/S",
             THREE: "W/R+S/S"}[c.split]
    ip = f" i{c.interpolation}" if c.interpolation and c.scheme == "gauss_seidel" else ""
    ft = f" {c.feedthrough}" if feedthrough and feedthrough_matters(c) else ""
    it = f" it<={c.iterations.max}" if c.iterations.max > 1 else ""
    return (f"{short} {c.coupling} {'J' if c.scheme == 'jacobi' else 'GS'} p{c.extrapolation}"
            f"{ip}{ft}{it}")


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
    path: float = 0.0  # duration of the path [s]
    path_t: np.ndarray | None = None  # times of the static states along it [s]
    path_x: np.ndarray | None = None

    @classmethod
    def solve(cls, case, times, path: float = 0.0) -> "Statics":
        """Also ``PATH_POINTS`` static states per bay over ``path`` s from ``times[0]``."""
        system = build_system(case)
        s = monolithic_static(system)[0]
        out = cls(system, s, {t: monolithic_static(system, t, s)[1] for t in times})
        if path > 0:
            out.path = path
            dt = case.track.sleeper_spacing / PATH_POINTS / case.motion.speed
            out.path_t = times[0] + dt * np.arange(int(np.ceil(path / dt)) + 1)
            out.path_x = np.array([monolithic_static(system, t, s)[1] for t in out.path_t])
        return out

    def along(self, t: float) -> np.ndarray:
        """The static state with the contacts where they are at ``t`` on the path (linear
        between its points)."""
        dt = self.path_t[1] - self.path_t[0]
        j = min(int((t - self.path_t[0]) / dt), len(self.path_t) - 2)
        w = (t - self.path_t[j]) / dt
        return (1 - w) * self.path_x[j] + w * self.path_x[j + 1]

    def index(self, labels) -> np.ndarray:
        where = {lab: i for i, lab in enumerate(self.structure.labels)}
        return np.array([where[lab] for lab in labels], int)


def window_case(case):
    """``case`` over the accuracy window: the wheel reaches its reference position at
    ``t = WINDOW`` (as a run reaches it at its snapshot), started static at ``t = 0``."""
    return case.model_copy(update=dict(motion=case.motion.model_copy(
        update=dict(reference_time=WINDOW))))


def window_steps(H: float) -> int:
    """Macro steps of the accuracy window at ``H`` (at least one)."""
    return max(int(round(WINDOW / H)), 1)


def window_reference(case, Hs) -> list[np.ndarray]:
    """The monolithic rail deflection at the window's end ``window_steps(H) H`` per H."""
    from ..cosim.structural import StructureRecording
    c = window_case(case)
    system = build_system(c)
    s, x0, f0 = monolithic_static(system)
    nm = Newmark(s, **c.integrator_options())
    nm.start_static(x0, f0)
    rec = StructureRecording(system, s, contacts=True, **c.recording_options())
    ends = [window_steps(H) * H for H in Hs]
    out = {}
    for te in sorted(set(ends)):
        if te > nm.t:
            nm.advance(te - nm.t)
        out[te] = rec.snapshot(nm.x)["rail_deflection"].copy()
    return [out[te] for te in ends]


def window_error(c, Hs, reference, skip) -> np.ndarray:
    """Per H the accuracy indicator ``max |w_c - w_m| / max |w_m|`` of the rail deflection at
    the window's end (module docstring; ``inf``: the co-simulation diverged, NaN: ``skip``)."""
    c = window_case(c)
    sides = build_sides(c)
    order = integration_order(c, *sides)
    out = np.full(len(Hs), np.nan)
    try:
        for hi, H in enumerate(Hs):
            if skip[hi]:
                continue
            master = make_master(c, order)
            master.initialize(0.0)
            try:
                for _ in range(window_steps(H)):
                    master.step(H)
            except SubsystemDiverged:
                out[hi] = np.inf
                continue
            w = np.concatenate([sub.snapshot().get("rail_deflection", []) for sub in sides])
            ref = reference[hi]
            out[hi] = float(np.max(np.abs(w - ref)) / np.max(np.abs(ref)))
    finally:
        for sub in sides:
            sub.terminate()
    return out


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


def _moving(master, sides, statics: Statics, H: float, n: int) -> float:
    """The growth over the second half of the power iteration along the path: the map at
    each macro step ``k`` linearised at the static state with the contacts at ``t_k``."""
    where = [statics.index(sub.labels()) for sub in sides]

    def maps():
        for k in range(n):
            t = statics.path_t[0] + k * H
            x = statics.along(t)
            for sub, i in zip(sides, where, strict=True):
                sub.start = x[i]
            master.initialize(t)
            master.predictor.reset(t, master.u)
            yield StepMap(master, H)
    return power_growth(maps(), n, GROWTH_UNSTABLE)[0]


def _map_one(c, Hs, times, statics: Statics | None, reference=None, mapped=None):
    """``(rho, source, growth, accuracy, moving, long)`` of configuration ``c`` over ``Hs`` (x
    ``times``, the contact positions; only at the H where ``mapped`` is true, default all,
    NaN elsewhere); with the monolithic ``reference``, the accuracy (:func:`window_error`),
    the growth along the path (:func:`_moving`), NaN without or where the first position is
    already unstable, and where the accuracy is above ``ERROR_BOUND`` the long test at the
    first position (:func:`long_steps`; NaN not run)."""
    master, sides, starts = _started(c, times, statics)
    shape = (len(Hs), len(times))
    rho, src, grow = np.full(shape, np.nan), np.full(shape, -1), np.full(shape, np.nan)
    for pi, (t, start) in enumerate(zip(times, starts, strict=True)):
        for hi, H in enumerate(Hs):
            if mapped is not None and not mapped[hi]:
                continue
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
    acc, moving, long = (np.full(len(Hs), np.nan) for _ in range(3))
    if reference is not None:
        t_end = c.solver.t_end
        unstable = _verdict(rho[:, :1], src[:, :1], grow[:, :1], Hs, t_end) == -1
        for hi, H in enumerate(Hs):
            n = moving_steps(H, statics.path)
            if n and not unstable[hi]:
                try:
                    moving[hi] = _moving(master, sides, statics, H, n)
                except SubsystemDiverged:
                    moving[hi] = np.inf
        acc = window_error(c, Hs, reference, unstable)
        unstable |= _verdict(rho[:, :1], src[:, :1], grow[:, :1], Hs, t_end, None, moving,
                             statics.path) == -1
        for hi, H in enumerate(Hs):  # an "E" candidate: the long test at the first position
            n = long_steps(H, t_end)
            if n and acc[hi] > ERROR_BOUND and not unstable[hi]:
                master.restore_state(starts[0])
                master.predictor.reset(times[0], master.u)
                try:
                    long[hi] = StepMap(master, H).growth(n, GROWTH_UNSTABLE)[0]
                except SubsystemDiverged:
                    long[hi] = np.inf
    for sub in sides:
        sub.terminate()
    return rho, src, grow, acc, moving, long


def _others(rho, source, growth, Hs, t_end: float, moving, path: float) -> np.ndarray:
    """Per H whether the frozen positions after the first ones (``rho``, ``source``,
    ``growth``) are mapped: where those and the path did not already call it unstable, and,
    where the path ran (``moving`` not NaN), only where the perturbation grew along it
    (``moving > PATH_DECAYED``)."""
    decided = _verdict(rho, source, growth, Hs, t_end, None, moving, path) == -1
    with np.errstate(invalid="ignore"):
        return ~decided & (np.isnan(moving) | (moving > PATH_DECAYED))


def stability_map(case, Hs, positions: int = 4, extrapolations=None, log=None,
                  jobs: int = 1, feedthroughs=None, iterations=None) -> StabilityMap:
    """The map over ``Hs`` for the configurations of ``case`` (:func:`configurations`; module
    docstring), the (configuration, group of positions) tasks shared among ``jobs`` processes;
    ``log`` is told when each configuration starts and when it is mapped.  Interrupted
    (``KeyboardInterrupt``), the exception carries the configurations finished as ``partial``
    (a map of status ``interrupted``, the others NaN, verdict 0)."""
    t_wall = time.perf_counter()
    cases = configurations(case, extrapolations, feedthroughs, iterations)
    names = [label(c, feedthrough=len(set(feedthroughs or ())) > 1) for c in cases]
    fractions = np.arange(positions) / positions
    times = contact_times(case, fractions)
    Hs = np.asarray(Hs, float)
    path = min(MOVING_TIME, case.solver.t_end - times[0])
    shape = (len(cases), len(Hs), len(times))
    rho, src, grow = np.full(shape, np.nan), np.full(shape, -1), np.full(shape, np.nan)
    acc, moving, long = (np.full(shape[:2], np.nan) for _ in range(3))
    done, spent = np.zeros(len(cases), bool), np.zeros(len(cases))
    statics = None

    def result() -> StabilityMap:
        for a in (rho, grow, acc, moving, long):
            a[~done] = np.nan
        src[~done] = -1
        return StabilityMap(names, Hs, fractions, rho, src, grow, acc, moving,
                            statics.path if statics else 0.0, case.solver.t_end,
                            time.perf_counter() - t_wall, long, done)
    try:
        statics = None if case.foundation.type == "soil" else Statics.solve(case, times, path)
        reference = window_reference(case, Hs) if statics else None
        # a task maps a configuration at some of its positions, building its sides and their
        # factorisations once for them; on the rigid foundation the first PATH_POSITIONS with
        # the path and the window, then the others where those leave the verdict open
        # (_others), queued first so that the configurations finish one after another
        every = list(range(len(times)))
        first, rest = (every, []) if statics is None else (every[:PATH_POSITIONS],
                                                           every[PATH_POSITIONS:])
        # the start line from the process that maps the configuration (a worker: stdout)
        say = log if jobs == 1 else (_say if log else None)
        queue = [((ci, True), (say, names[ci], _map_one, c, Hs, [times[i] for i in first],
                               statics, reference)) for ci, c in enumerate(cases)]
        with WorkerPool(jobs, grace=5.0) if jobs > 1 else nullcontext() as pool:
            run, pending = pool.submit if pool else _Now, {}
            while queue or pending:
                while queue and len(pending) < jobs:  # a task only for a free process
                    key, args = queue.pop(0)
                    pending[run(_timed, *args)] = key
                for fut in _next_done(pending, pool):
                    ci, at_first = pending.pop(fut)
                    out, seconds = fut.result()
                    spent[ci] += seconds
                    if not at_first:
                        rho[ci][:, rest], src[ci][:, rest], grow[ci][:, rest] = out[:3]
                    else:
                        (rho[ci][:, first], src[ci][:, first], grow[ci][:, first], acc[ci],
                         moving[ci], long[ci]) = out
                        if rest:
                            undecided = _others(rho[ci][:, first], src[ci][:, first],
                                                grow[ci][:, first], Hs, case.solver.t_end,
                                                moving[ci], path)
                            queue.insert(0, ((ci, False), (None, names[ci], _map_one,
                                                           cases[ci], Hs,
                                                           [times[i] for i in rest], statics,
                                                           None, undecided)))
                            continue
                    done[ci] = True
                    if log:
                        log(f"{names[ci]} mapped in {spent[ci]:.1f} s ({done.sum()} of "
                            f"{len(cases)}; {time.perf_counter() - t_wall:.1f} s since the "
                            "start)")
    except KeyboardInterrupt as exc:
        exc.partial = result()
        raise
    return result()


def _say(line: str) -> None:
    """``line`` to stdout in one write (the workers share it: lines not interleaved)."""
    sys.stdout.write(f"{line}\n")
    sys.stdout.flush()


def _timed(say, name: str, fn, *args):
    """``(fn(*args), its wall time [s])``, ``say`` (None: quiet) told ``NAME started`` first."""
    if say:
        say(f"{name} started")
    t = time.perf_counter()
    return fn(*args), time.perf_counter() - t


def _next_done(pending: dict, pool) -> list:
    """The tasks of ``pending`` to collect next: those a ``pool`` finished (waiting for one),
    else (computed here when collected) all."""
    return wait(pending, return_when=FIRST_COMPLETED).done if pool else list(pending)


class _Now:
    """A computation in this process with the interface of a future."""

    def __init__(self, fn, *args):
        self.fn, self.args = fn, args

    def result(self):
        return self.fn(*self.args)


def run_checked(case) -> bool:
    """Whether :func:`run_warning` checks ``case``: ``cosim.check_stability``, a fixed macro
    step, explicit coupling (an iterated map needs its passes converged to 1e-13: minutes),
    railcosim's own sides on the rigid foundation or the split in three."""
    c = case.cosim
    return (c.check_stability and case.solver.method == "cosim" and not c.adaptive
            and c.iterations.max == 1 and not (c.upper.fmu or c.lower.fmu)
            and (case.foundation.type == "rigid" or c.split == THREE))


def run_warning(case) -> str | None:
    """The warning before a run whose configuration the map calls unstable at its macro step
    (``CHECK_POSITIONS`` contact positions, the growth test only: about a second), None when
    it does not or the check does not apply (:func:`run_checked`)."""
    if not run_checked(case):
        return None
    c = case.cosim
    three = c.split == THREE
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
            if _verdict(np.ones((1, 1)), np.full((1, 1), -1), np.full((1, 1), g), [H],
                        case.solver.t_end)[0] == -1:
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
    """``out`` (.nc, its ``status`` attribute ``completed`` or ``interrupted``) and
    ``out.png``, each written to a temporary name and renamed."""
    import xarray as xr
    out = Path(out)
    ds = xr.Dataset(
        {"spectral_radius": (("configuration", "H", "position"), result.rho,
                             {"long_name": "spectral radius of the one-macro-step map (see "
                              "rho_source; NaN: position not mapped)"}),
         "rho_source": (("configuration", "H", "position"), result.source.astype(np.int8),
                        {"flag_values": "1 ARPACK converged, 0 ARPACK partial (lower bound), "
                         "-1 growth-test bound, -2 growth per macro step"}),
         "growth": (("configuration", "H", "position"), result.growth,
                    {"long_name": "growth of a perturbation over the second half of the test"}),
         "moving_growth": (("configuration", "H"), result.moving,
                           {"long_name": "the same along the path, the map at the contact "
                            f"positions of successive macro steps over {result.path:g} s "
                            "(NaN: not run)"}),
         "long_growth": (("configuration", "H"), result.long,
                         {"long_name": f"the same at the first position over {LONG_RUNS} x the "
                          "run's macro steps where the predicted error is above the bound "
                          "(NaN: not run)"}),
         "worst_spectral_radius": (("configuration", "H"), result.worst,
                                   {"long_name": "the largest spectral_radius over the "
                                    "positions; where rho_source = -1 a bound from the growth "
                                    "test (g^(2/n), up to ~1.007 on stable maps): the verdict, "
                                    "the growth compounded over the run, decides"}),
         "verdict": (("configuration", "H"), result.verdict().astype(np.int8),
                     {"flag_values": "1 stable, -1 unstable, 0 undetermined, 2 not found "
                      f"unstable but predicted error above {ERROR_BOUND:g} (not stable)"}),
         "accuracy": (("configuration", "H"), result.accuracy,
                      {"long_name": "predicted error: max |rail deflection error| / max "
                       f"|monolithic| at the end of a {WINDOW:g} s window (NaN: not computed)"}),
         "largest_stable_H": (("configuration",), np.array(result.largest_stable()),
                              {"units": "s"}),
         "mapped": (("configuration",), (np.ones(len(result.labels), bool) if result.mapped
                                         is None else result.mapped).astype(np.int8),
                    {"flag_values": "1 mapped, 0 not (the map was interrupted first: NaN, "
                     "verdict 0)"})},
        coords={"configuration": result.labels, "H": ("H", result.H, {"units": "s"}),
                "position": ("position", result.positions,
                             {"long_name": "contact position in the bay / sleeper spacing"})},
        attrs={"configurations": LEGEND, "rho_margin": RHO_MARGIN, "error_bound": ERROR_BOUND,
               "window_s": WINDOW, "run_t_end_s": result.t_end, "wall_time_s": result.wall,
               "status": result.status})
    with written(out, overwrite=True) as tmp:  # the CLI checked the name (--overwrite)
        ds.to_netcdf(tmp)
    return out, redraw_map(out)


VERDICT_COLOURS = {-1: ("unstable", "#d62728"), 0: ("undetermined", "#bbbbbb"),
                   1: ("stable", "#2ca02c"), 2: (f"error > {ERROR_BOUND:.0%}", "#ff7f0e")}


def redraw_map(nc: Path) -> Path:
    """Draw again the PNG of a map written by :func:`write_map` from its netCDF file."""
    import matplotlib
    import xarray as xr
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    with xr.open_dataset(nc) as ds:
        fig = _draw([str(v) for v in ds["configuration"].values], ds["H"].values,
                    ds["verdict"].values, ds["largest_stable_H"].values,
                    ds["accuracy"].values, plt)
        if ds.attrs.get("status") == "interrupted":
            fig.suptitle(f"interrupted: {int(ds['mapped'].sum())} of {ds['mapped'].size} "
                         "configurations mapped (grey: not mapped)", fontsize=10)
            fig.tight_layout()
    png = Path(nc).with_suffix(".png")
    with written(png, overwrite=True) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return png


def _draw(labels, H, verdict, largest, accuracy, plt):
    """The map's figure: the verdict of every (configuration, H) as a grid, the largest stable
    H marked; the predicted error where not unstable, one colour per configuration without
    its extrapolation order, one line style per order."""
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch
    H, verdict, accuracy = np.asarray(H, float), np.asarray(verdict), np.asarray(accuracy)
    n = len(labels)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(13, max(4.5, 1.8 + 0.24 * n)),
                                 gridspec_kw={"width_ratios": [1, 1.15]})
    edges = np.sqrt(H[:-1] * H[1:]) if len(H) > 1 else np.array([])
    edges = np.concatenate([[H[0] ** 1.5 / H[1] ** 0.5 if len(H) > 1 else H[0] / 1.2], edges,
                            [H[-1] ** 1.5 / H[-2] ** 0.5 if len(H) > 1 else H[0] * 1.2]])
    keys = sorted(VERDICT_COLOURS)
    cmap = ListedColormap([VERDICT_COLOURS[k][1] for k in keys])
    norm = BoundaryNorm(np.arange(len(keys) + 1) - 0.5, len(keys))
    a1.pcolormesh(edges, np.arange(n + 1) - 0.5, np.searchsorted(keys, verdict), cmap=cmap,
                  norm=norm, edgecolors="white", linewidth=0.3)
    largest = np.asarray(largest, float)
    a1.plot(largest, np.arange(n), "k|", ms=12, mew=2)
    a1.set(xscale="log", xlabel="H [s]", yticks=np.arange(n), title="verdict over the bay "
           "(| largest stable H)", ylim=(n - 0.5, -0.5))
    a1.set_yticklabels(labels, fontsize=8)
    a1.legend(handles=[Patch(color=c, label=t) for t, c in VERDICT_COLOURS.values()],
              fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=4)
    bases, styles = [], ["-", "--", ":", "-."]
    for i, lab in enumerate(labels):
        words = lab.split()
        order = next((int(w[1:]) for w in words if w[:1] == "p" and w[1:].isdigit()), 0)
        base = " ".join(w for w in words if not (w[:1] == "p" and w[1:].isdigit()))
        if base not in bases:
            bases.append(base)
        shown = np.where(verdict[i] == -1, np.nan, accuracy[i])
        a2.loglog(H, shown, label=lab, color=plt.get_cmap("tab10")(bases.index(base) % 10),
                  ls=styles[order % len(styles)], lw=1.3)
    a2.axhline(ERROR_BOUND, color="k", lw=0.8, ls="--")
    a2.set(xlabel="H [s]", ylabel=f"predicted error ({WINDOW:g} s window)",
           title="accuracy where not unstable")
    a2.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    return fig


LEGEND = ("configuration: split (W/R wheel/rail, R/S rail/sleeper, S/S sleeper/soil), coupling "
          "type, scheme (J Jacobi, GS Gauss-Seidel), pN: extrapolation order N, iN: "
          "Gauss-Seidel interpolation order N (Jacobi: none), held/exchange: the feed-through "
          "(where several are mapped; Gauss-Seidel and X-X: they coincide, mapped once, no "
          "token), it<=N: passes per macro step; largest stable H: with every smaller H of the "
          "sweep stable")


def summary(result: StabilityMap) -> list[str]:
    """One line per configuration: largest stable H, worst rho, and the most accurate stable
    configuration per H."""
    w = max(24, *map(len, result.labels))
    lines = [LEGEND, f"{'configuration':{w}s} {'largest stable H':>17s} {'unstable':>9s} "
             f"{'undetermined':>13s} {'error > ' + format(ERROR_BOUND, '.0%'):>12s}"]
    verdict = result.verdict()
    for lab, hs, v in zip(result.labels, result.largest_stable(), verdict, strict=False):
        largest = "none" if np.isnan(hs) else f"{hs:.3g} s"
        lines.append(f"{lab:{w}s} {largest:>17s} {int(np.sum(v == -1)):9d} "
                     f"{int(np.sum(v == 0)):13d} {int(np.sum(v == 2)):12d}")
    for hi, H in enumerate(result.H):
        ok = verdict[:, hi] == 1
        acc = np.where(ok & ~np.isnan(result.accuracy[:, hi]), result.accuracy[:, hi], np.inf)
        if np.isfinite(acc).any():
            best = int(np.argmin(acc))
            lines.append(f"H = {H:.3g} s: most accurate stable: {result.labels[best]} "
                         f"(predicted error {acc[best]:.3g})")
        elif ok.any():  # no monolithic reference (the soil)
            stable = ", ".join(lab for lab, k in zip(result.labels, ok, strict=True) if k)
            lines.append(f"H = {H:.3g} s: stable: {stable}")
        else:
            lines.append(f"H = {H:.3g} s: no stable configuration")
    return lines
