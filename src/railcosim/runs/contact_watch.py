"""A warning for co-simulations that look unstable (until a stability map exists).

At each recorded macro step the contact forces ``F`` (N) are compared with the static wheel
load ``F0``: the contact *opened* if some ``F <= 0``; it *left the band* if some
``|F - F0| > BAND * F0``.  The counts live in the run's integer counters (saved in
checkpoints, so a resumed run keeps them).
"""
from __future__ import annotations

import numpy as np

BAND = 0.5  # relative half-width of the band around the static contact force [-]
KEYS = ("contact_rows", "contact_opened", "contact_outside", "contact_peak")


def watch(counters: dict, force, static: float) -> None:
    """Count one recorded row of contact forces ``force`` (N) in ``counters``."""
    f = np.asarray(force, float)
    for k in KEYS:
        counters.setdefault(k, 0)
    counters["contact_rows"] += 1
    counters["contact_opened"] += int(np.any(f <= 0))
    counters["contact_outside"] += int(np.any(np.abs(f - static) > BAND * static))
    counters["contact_peak"] = max(counters["contact_peak"], int(round(float(np.max(f)))))


def contact_warning(counters: dict, static: float) -> str:
    """'' or one sentence: how often the contact opened or left the band, and the peak."""
    n = counters.get("contact_rows", 0)
    opened, outside = counters.get("contact_opened", 0), counters.get("contact_outside", 0)
    if not n or not (opened or outside):
        return ""
    return (f"possibly unstable co-simulation: the contact opened in {opened / n:.1%} and the "
            f"contact force left {static / 1e3:.1f} kN +- {BAND:.0%} in {outside / n:.1%} of "
            f"the {n} recorded macro steps (peak {counters['contact_peak'] / 1e3:.0f} kN); try "
            "cosim.scheme = 'gauss_seidel', a smaller cosim.macro_step or cosim.feedthrough = "
            "'exchange'")
