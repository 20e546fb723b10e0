"""Run-end warnings of a co-simulation: contact opened or far from its static value, iterations
left above their tolerance.

Checked every macro step on the master's coupling vector (no copies), and on the recorded rows:

* **contact opened** — a cut wheel/rail contact whose coupling force is ``<= 0`` (X–T, T–X) or
  whose compression ``contact.a.x - contact.b.x`` (wheel minus rail, positive down) is
  ``<= 0`` (X–X), every macro step; a recorded ``contact_force <= 0`` (any split), every
  recorded row.  On a smooth rail the contact of the paper's cases never opens, so an opening
  is the chatter of an unstable or too large macro step;
* **contact force outside the band** — a recorded contact force ``F`` with
  ``|F - F0| > BAND F0`` around the static wheel load ``F0`` (and the peak force);
* **unconverged iterations** — macro steps ending with the coupling residual above
  ``cosim.iterations.tolerance`` (``cosim.iterations.max`` passes reached).

The counts and the time of the first of each (integer ns: the counters are integers) live in
the driver's ``counters`` (checkpointed, so a resumed run keeps them).
"""
from __future__ import annotations

import numpy as np

BAND = 0.5  # relative half-width of the band around the static contact force [-]


class Watch:
    """Per-macro-step and per-row checks of ``master`` (module docstring); ``static`` is the
    static wheel load F0 [N]."""

    def __init__(self, master, counters: dict, static: float):
        self.m, self.c, self.static = master, counters, float(static)
        by = {e.name: e.slice for e in master.layout.entries}
        self._force = by.get("contact.force")
        self._gap = (by["contact.a.x"], by["contact.b.x"]) if (
            self._force is None and "contact.a.x" in by and "contact.b.x" in by) else None
        self._last: dict[str, int] = {}
        for k in ("contact_opened", "unconverged"):
            counters.setdefault(k, 0)
            counters.setdefault(f"first_{k}", -1)
        for k in ("contact_rows", "contact_outside", "contact_peak"):
            counters.setdefault(k, 0)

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
        if c["unconverged"]:
            out.append(f"{c['unconverged']} macro steps ended above cosim.iterations.tolerance "
                       f"(first at t = {c['first_unconverged'] * 1e-9:.6g} s): raise "
                       "cosim.iterations.max")
        return "; ".join(out)
