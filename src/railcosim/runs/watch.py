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
  ``cosim.iterations.tolerance`` (``cosim.iterations.max`` passes reached).

The counts, the time of the first of each (integer ns) and the swings (integer mN: the counters
are integers) live in the driver's ``counters`` (checkpointed, so a resumed run keeps them); the
result file gets them as ``watch_*`` attributes (:meth:`Watch.attrs`).
"""
from __future__ import annotations

import numpy as np

BAND = 0.5  # relative half-width of the band around the static contact force [-]
GROWTH = 1.5  # late / early peak swing of the contact force above which it grows [-]
SWING_FLOOR = 0.05  # ... when the late swing is also above this fraction of F0 [-]


class Watch:
    """Per-macro-step and per-row checks of ``master`` (module docstring); ``static`` is the
    static wheel load F0 [N], ``t_end`` the end of the run [s]."""

    def __init__(self, master, counters: dict, static: float, t_end: float):
        self.m, self.c, self.static, self.t_end = master, counters, float(static), float(t_end)
        by = {e.name: e.slice for e in master.layout.entries}
        self._force = by.get("contact.force")
        self._gap = (by["contact.a.x"], by["contact.b.x"]) if (
            self._force is None and "contact.a.x" in by and "contact.b.x" in by) else None
        self._last: dict[str, int] = {}
        for k in ("contact_opened", "unconverged"):
            counters.setdefault(k, 0)
            counters.setdefault(f"first_{k}", -1)
        for k in ("contact_rows", "contact_outside", "contact_peak", "macro_steps",
                  "swing_early", "swing_late"):
            counters.setdefault(k, 0)
        counters.setdefault("static", int(round(self.static)))  # F0 [N]

    def _count(self, key: str, k: int) -> None:
        if self._last.get(key) == k:  # once per macro step
            return
        self._last[key] = k
        self.c[key] += 1
        if self.c[f"first_{key}"] < 0:  # the master's time: macro steps may vary (adaptive)
            self.c[f"first_{key}"] = int(round(self.m.t * 1e9))

    def check(self, k: int, step) -> None:
        """After macro step ``k`` (its :class:`~railcosim.cosim.master.MacroReport`)."""
        u = self.m.u
        self.c["macro_steps"] = k
        if self._force is not None:
            opened = np.min(u[self._force]) <= 0
        elif self._gap is not None:
            opened = np.min(u[self._gap[0]] - u[self._gap[1]]) <= 0
        else:
            opened = False
        if opened:
            self._count("contact_opened", k)
        if self.m.max_iterations > 1 and step.residual > self.m.tolerance:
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
        out, c = [], self.c
        if c["contact_opened"]:
            out.append(f"the wheel/rail contact opened in {c['contact_opened']} macro steps "
                       f"(first at t = {c['first_contact_opened'] * 1e-9:.6g} s): chatter of the "
                       "coupling; lower cosim.macro_step, use cosim.scheme = 'gauss_seidel' or "
                       "iterate (cosim.iterations), see railcosim stability")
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
        return "; ".join(out)

    def attrs(self) -> dict[str, int]:
        """The counters as result-file attributes (``watch_<counter>``)."""
        return {f"watch_{k}": int(self.c[k]) for k in WATCHED}


WATCHED = ("contact_opened", "first_contact_opened", "unconverged", "first_unconverged",
           "contact_rows", "contact_outside", "contact_peak", "macro_steps", "swing_early",
           "swing_late", "static")


def growing(c: dict) -> bool:
    """The swing of the second half above ``GROWTH`` times that of the second quarter and
    above ``SWING_FLOOR F0`` (swings in mN, F0 in N)."""
    late = c.get("swing_late", 0)
    return (c.get("swing_early", 0) > 0 and late > GROWTH * c["swing_early"]
            and late > SWING_FLOOR * 1e3 * c.get("static", 0))


def verdict(attrs: dict) -> tuple[str, str]:
    """Instability criterion of a finished co-simulation from its result attributes:
    ``("unstable", why)`` when it diverged, its contact opened in any macro step (on a smooth
    rail the monolithic contact never opens) or its contact-force swing grew (:func:`growing`);
    ``("stable", "")`` otherwise; ``("unknown", why)`` without the ``watch_*`` attributes."""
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
    return "stable", ""
