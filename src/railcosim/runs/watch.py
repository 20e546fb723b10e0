"""Run-end warnings of a co-simulation: contact opened or far from its static value, a growing
contact-force swing, iterations left above their tolerance; and the instability criterion of a
finished run (:func:`verdict`) on the quantities it records.

Checked every macro step on the master's coupling vector (no copies), and on the recorded rows:

* **contact opened** — a cut wheel/rail contact whose coupling force is ``<= 0`` (X–T, T–X) or
  whose compression ``contact.a.x - contact.b.x`` (wheel minus rail, positive down) is
  ``<= 0`` (X–X), every macro step; a recorded ``contact_force <= 0`` (any split), every
  recorded row.  On a smooth rail the contact of the paper's cases never opens, so an opening
  is the chatter of an unstable or too large macro step;
* **contact force outside the band** — a recorded contact force ``F`` with
  ``|F - F0| > BAND F0`` around the static wheel load ``F0`` (and the peak force);
* **growing swing** — the peak swing ``|F - F0|`` of the recorded contact force over the second
  half of the run, ``(t_end/2, t_end]``, above ``GROWTH`` times its peak over the second
  quarter, ``(t_end/4, t_end/2]`` (a stable run on the periodic track repeats its sleeper-passing
  swing: measured ratios 0.7–1.2) and above ``SWING_FLOOR F0`` (a run shorter than a sleeper
  bay has no periodic swing: its small swing may double while the wheel moves on);
* **unconverged iterations** — macro steps ending with the coupling residual above
  ``cosim.iterations.tolerance`` (``cosim.iterations.max`` passes reached);
* **growing coupling residual** (explicit schemes, :mod:`.cut`) — the peak over the second half
  of the run of the defect between the inputs the subsystems integrated with and the values
  exchanged at the end of each macro step, relative to the array's static value, above
  ``RESIDUAL_GROWTH`` times its peak over the second quarter and above ``RESIDUAL_FLOOR``
  (stable runs repeat their sleeper-passing defect, as the swing);
* **energy created at the cut** (:mod:`.cut`) — the energy the coupling created at the cut
  elements over the second half of the run at a mean power above ``ENERGY_GROWTH`` times that
  over the second quarter and beyond it by more than ``ENERGY_FRACTION`` of their static strain
  energy (a steady creation, e.g. the ``f' Delta x^2 / 2`` of Gauss–Seidel X–T per step, is
  dissipated by the damping of a stable run).

The counts, the time of the first of each (integer ns), the swings (integer mN), the residuals
(integer 1e-9) and the energies (integer uJ: the counters are integers) live in the driver's
``counters`` (checkpointed, so a resumed run keeps them); the
result file gets them as ``watch_*`` attributes (:meth:`Watch.attrs`).
"""
from __future__ import annotations

import numpy as np

from ..cosim.master import OneWay
from . import cut as cutmod
from .cut import Cut, laws, steady_energy

BAND = 0.5  # relative half-width of the band around the static contact force [-]
GROWTH = 1.5  # late / early peak swing of the contact force above which it grows [-]
SWING_FLOOR = 0.05  # ... when the late swing is also above this fraction of F0 [-]


class Watch:
    """Per-macro-step and per-row checks of ``master`` (module docstring) for ``case`` (its
    static wheel load F0 [N], ``solver.t_end`` [s], the laws of its cut elements);
    :meth:`start` once the master is at the first step's start (initialised or resumed)."""

    def __init__(self, master, counters: dict, case):
        self.m, self.c = master, counters
        self.static, self.t_end = float(case.static_wheel_load), float(case.solver.t_end)
        self.jacobi = case.cosim.scheme == "jacobi"  # the remedies named by warning()
        self.cut = Cut(master, laws(case), master.interpolation, isinstance(master, OneWay),
                       self.t_end)
        self._s = self.cut.state
        self._last: dict[str, int] = {}
        for k in ("contact_opened", "unconverged"):
            counters.setdefault(k, 0)
            counters.setdefault(f"first_{k}", -1)
        for k in ("contact_rows", "contact_outside", "contact_peak", "macro_steps",
                  "swing_early", "swing_late"):
            counters.setdefault(k, 0)
        counters.setdefault("static", int(round(self.static)))  # F0 [N]
        counters.setdefault("energy_reference", int(round(self.cut.reference * 1e6)))  # uJ
        for k, (_, _, timed) in STATE.items():
            counters.setdefault(k, -1 if timed else 0)

    def start(self) -> None:
        """The state of the checks from the counters and the master (its values and time now)."""
        s = self._s
        for k, (i, unit, timed) in STATE.items():
            v = self.c[k]
            s[i] = -1.0 if timed and v < 0 else v / unit
        self.cut.start()

    def sync(self) -> None:
        """The counters from the state of the checks (before a checkpoint or the attributes)."""
        for k, (i, unit, timed) in STATE.items():
            v = self._s[i]
            self.c[k] = -1 if timed and v < 0 else int(round(v * unit))

    def _count(self, key: str, k: int) -> None:
        if self._last.get(key) == k:  # once per macro step
            return
        self._last[key] = k
        self.c[key] += 1
        if self.c[f"first_{key}"] < 0:  # the master's time: macro steps may vary (adaptive)
            self.c[f"first_{key}"] = int(round(self.m.t * 1e9))

    def check(self, k: int, step) -> None:
        """After macro step ``k`` (its :class:`~railcosim.cosim.master.MacroReport`)."""
        self.c["macro_steps"] = k
        if self.cut.step():
            self._count("contact_opened", k)
        m = self.m
        if m.max_iterations > 1 and step.residual > m.tolerance:
            self._count("unconverged", k)

    def row(self, k: int, row: dict) -> None:
        """A recorded row after macro step ``k`` (also a contact inside a subsystem)."""
        f = row.get("contact_force")
        if f is None:
            return
        f = np.asarray(f, float)
        if np.min(f) <= 0:
            self._count("contact_opened", k)
        c = self.c
        c["contact_rows"] += 1
        c["contact_outside"] += int(np.any(np.abs(f - self.static) > BAND * self.static))
        c["contact_peak"] = max(c["contact_peak"], int(round(float(np.max(f)))))
        t = float(row["t"])
        if t > self.t_end / 4:
            key = "swing_early" if t <= self.t_end / 2 else "swing_late"
            c[key] = max(c[key], int(round(1e3 * float(np.max(np.abs(f - self.static))))))

    def warning(self) -> str:
        """The warnings of the run so far ('' when none)."""
        self.sync()
        out, c = [], self.c
        if c["contact_opened"]:
            out.append(f"the wheel/rail contact opened in {c['contact_opened']} macro steps "
                       f"(first at t = {c['first_contact_opened'] * 1e-9:.6g} s): chatter of the "
                       "coupling; lower cosim.macro_step, "
                       + ("use cosim.scheme = 'gauss_seidel' or " if self.jacobi else "")
                       + "iterate (cosim.iterations), see railcosim stability")
        if c["contact_outside"]:
            out.append(f"the contact force left {self.static / 1e3:.1f} kN +- {BAND:.0%} in "
                       f"{c['contact_outside'] / c['contact_rows']:.1%} of the "
                       f"{c['contact_rows']} recorded macro steps (peak "
                       f"{c['contact_peak'] / 1e3:.0f} kN)")
        if growing(c):
            out.append(f"the contact force's swing about its static value grew "
                       f"{c['swing_late'] / c['swing_early']:.1f}x from the second quarter of the "
                       f"run to its second half (peak {c['swing_early'] * 1e-6:.3g} kN to "
                       f"{c['swing_late'] * 1e-6:.3g} kN): a growing instability")
        if c["unconverged"]:
            out.append(f"{c['unconverged']} macro steps ended above cosim.iterations.tolerance "
                       f"(first at t = {c['first_unconverged'] * 1e-9:.6g} s): raise "
                       "cosim.iterations.max")
        if residual_grows(c):
            out.append(f"the coupling residual of {self.cut.names[c['residual_block']]} grew "
                       f"{c['residual_late'] / c['residual_early']:.1f}x from the second quarter "
                       f"of the run to its second half (peak {c['residual_early'] * 1e-9:.3g} to "
                       f"{c['residual_late'] * 1e-9:.3g} of its static value; first above "
                       f"{cutmod.RESIDUAL_GROWTH:g}x and {cutmod.RESIDUAL_FLOOR:g} at t = "
                       f"{c['first_residual'] * 1e-9:.6g} s): a growing instability")
        if energy_grows(c):
            early, late, steady = energy_created(c)
            out.append(f"the coupling created {late:.3g} J at the cut over the second half of "
                       f"the run, {late / steady if steady > 0 else np.inf:.3g}x what the mean "
                       f"power of its second quarter creates (static strain "
                       f"energy of the cut elements {c['energy_reference'] * 1e-6:.3g} J; above "
                       f"{cutmod.ENERGY_GROWTH:g}x the steady creation and "
                       f"{cutmod.ENERGY_FRACTION:.0%} of it first at t = "
                       f"{c['first_energy'] * 1e-9:.6g} s): a growing instability")
        return "; ".join(out)

    def attrs(self) -> dict[str, int | str]:
        """The counters as result-file attributes (``watch_<counter>``) and their units
        (``watch_units``)."""
        self.sync()
        return {**{f"watch_{k}": int(self.c[k]) for k in WATCHED}, "watch_units": UNITS}


# the counters of the compiled checks: (index in their state, integer unit, a time or index?)
STATE = {"energy": (cutmod.E, 1e6, False), "energy_quarter": (cutmod.E_QUARTER, 1e6, False),
         "energy_half": (cutmod.E_HALF, 1e6, False),
         "energy_t_quarter": (cutmod.T_QUARTER, 1e9, False),
         "energy_t_half": (cutmod.T_HALF, 1e9, False), "t_last": (cutmod.T_PREV, 1e9, False),
         "first_energy": (cutmod.T_ENERGY, 1e9, True),
         "residual_early": (cutmod.R_EARLY, 1e9, False),
         "residual_late": (cutmod.R_LATE, 1e9, False),
         "residual_block": (cutmod.R_BLOCK, 1.0, True),
         "first_residual": (cutmod.T_RESIDUAL, 1e9, True)}
UNITS = ("integers: counts of macro steps or rows; times (first_*, t_last, *_t_*) in ns "
         "(-1: never); swing_early, swing_late in mN; contact_peak, static in N; energies "
         "(energy*) in uJ; residual_early, residual_late in 1e-9 (relative); residual_block: "
         "an index (-1: none)")
WATCHED = ("contact_opened", "first_contact_opened", "unconverged", "first_unconverged",
           "contact_rows", "contact_outside", "contact_peak", "macro_steps", "swing_early",
           "swing_late", "static", "energy_reference", *STATE)


def growing(c: dict) -> bool:
    """The swing of the second half above ``GROWTH`` times that of the second quarter and
    above ``SWING_FLOOR F0`` (swings in mN, F0 in N)."""
    late = c.get("swing_late", 0)
    return (c.get("swing_early", 0) > 0 and late > GROWTH * c["swing_early"]
            and late > SWING_FLOOR * 1e3 * c.get("static", 0))


def residual_grows(c: dict) -> bool:
    """The coupling residual's late peak above ``RESIDUAL_GROWTH`` times its early one and above
    ``RESIDUAL_FLOOR`` (counters in 1e-9)."""
    late, early = c.get("residual_late", 0), c.get("residual_early", 0)
    return (early > 0 and late > cutmod.RESIDUAL_GROWTH * early
            and late > cutmod.RESIDUAL_FLOOR * 1e9)


def energy_created(c: dict) -> tuple[float, float, float]:
    """The energy created at the cut over ``(t_end/4, t_end/2]`` and ``(t_end/2, t_end]``, and
    what the first one's mean power creates over the second [J] (the last steps up to
    ``t_end/4``, ``t_end/2`` and the end bound them; counters in uJ and ns)."""
    q, h, e = (c.get(k, 0) * 1e-6 for k in ("energy_quarter", "energy_half", "energy"))
    tq, th = c.get("energy_t_quarter", 0) * 1e-9, c.get("energy_t_half", 0) * 1e-9
    return h - q, e - h, float(steady_energy(q, h, tq, th, c.get("t_last", 0) * 1e-9))


def energy_grows(c: dict) -> bool:
    """The energy created over the second half of the run above ``ENERGY_GROWTH`` times what
    the mean power of the second quarter creates over it, and beyond that by more than
    ``ENERGY_FRACTION`` of the reference (the test of :func:`~.cut.step_checks`)."""
    _, late, steady = energy_created(c)
    ref = c.get("energy_reference", 0) * 1e-6
    return (ref > 0 and late > cutmod.ENERGY_GROWTH * steady
            and late - steady > cutmod.ENERGY_FRACTION * ref)


def verdict(attrs: dict) -> tuple[str, str]:
    """Instability criterion of a finished co-simulation from its result attributes:
    ``("unstable", why)`` when it diverged, its contact opened in any macro step (on a smooth
    rail the monolithic contact never opens), its contact-force swing grew (:func:`growing`), its
    coupling residual grew (:func:`residual_grows`) or the power created at the cut grew
    (:func:`energy_grows`; on the fig10 sweep the last two flag only runs the others call
    unstable too); ``("stable", "")`` otherwise; ``("unknown", why)`` without the ``watch_*``
    attributes."""
    if attrs.get("status") == "diverged":
        return "unstable", "diverged"
    c = {k[len("watch_"):]: v for k, v in attrs.items() if k.startswith("watch_")}
    if attrs.get("status") != "completed" or "macro_steps" not in c:
        return "unknown", f"status {attrs.get('status')!r}, no watch_* attributes"
    if c["contact_opened"]:
        return "unstable", (f"contact opened in {c['contact_opened'] / c['macro_steps']:.1%} "
                            "of the macro steps")
    if growing(c):
        return "unstable", f"contact-force swing grew {c['swing_late'] / c['swing_early']:.1f}x"
    if residual_grows(c):
        return "unstable", (f"coupling residual grew "
                            f"{c['residual_late'] / c['residual_early']:.1f}x")
    if energy_grows(c):
        _, late, steady = energy_created(c)
        grew = f"{late / steady:.1f}x" if steady > 0 else "from none"
        return "unstable", f"power created at the cut grew {grew}"
    return "stable", ""
