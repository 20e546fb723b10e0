"""Adaptive macro step: a local error estimate per macro step, on an integer grid of ticks.

Time is counted in ticks of ``H_min`` (``t = ticks * H_min``, never a sum of floats); a macro
step is ``n`` ticks, ``n_min = 1 <= n <= n_max = H_max / H_min``.  The local error estimate is
the difference between the coupling values exchanged at ``t + H`` and those the predictor of
order ``p`` had extrapolated to ``t + H`` (the inputs the subsystems integrated with; for
``p = 0`` the held values), per named array ``b``:

    err = max_b max|u_b(t + H) - u_p,b(t + H)| / (rtol max|u_b(t + H)| + atol)

(``atol`` in the units of each array — m, m/s, N — a floor for arrays near zero, such as
velocities at rest).  The estimate depends on the current values only, so a run resumed from a
checkpoint takes the same steps.
A macro step with ``err > 1`` is rejected (the caller restores the master's saved state) and
retried shorter; the next ``n`` is ``n * min(GROW, max(0.2, 0.9 err^(-1/(p + 1))))``, rounded
down to whole ticks (at least one more tick when the factor is 1.2 or more).
"""
from __future__ import annotations

import math

import numpy as np

GROW = 1.5  # largest growth of the macro step from one step to the next


class MacroStepControl:
    """Step-size control of the module docstring on the coupling vector's ``blocks``."""

    def __init__(self, H_min: float, H_max: float, rtol: float, atol: float, order: int,
                 blocks: list[slice]):
        if not 0 < H_min <= H_max:
            raise ValueError(f"H_min, H_max: {H_min!r}, {H_max!r}; need 0 < H_min <= H_max")
        self.tick = float(H_min)
        self.n_max = max(int(math.floor(H_max / H_min + 1e-9)), 1)
        self.rtol, self.atol, self.order = float(rtol), float(atol), int(order)
        self.blocks = blocks

    def ticks(self, t: float) -> int:
        """The tick count of time ``t`` (a multiple of the tick)."""
        return int(round(t / self.tick))

    def clamp(self, n: int) -> int:
        return min(max(int(n), 1), self.n_max)

    def error(self, u: np.ndarray, predicted: np.ndarray) -> float:
        """The scaled error estimate of a macro step ending with ``u``."""
        err = 0.0
        for b in self.blocks:
            scale = self.rtol * float(np.max(np.abs(u[b]))) + self.atol
            d = float(np.max(np.abs(u[b] - predicted[b])))
            err = max(err, d / scale if scale > 0 else (0.0 if d == 0 else math.inf))
        return err

    def propose(self, n: int, err: float) -> int:
        """The next step in ticks after a step of ``n`` ticks with error ``err``."""
        factor = GROW if err == 0 else min(GROW, max(0.2, 0.9 * err ** (-1 / (self.order + 1))))
        grown = math.floor(n * factor)
        return self.clamp(n + 1 if factor >= 1.2 and grown == n else grown)  # small n can grow
