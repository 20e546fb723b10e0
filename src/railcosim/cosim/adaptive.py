"""Adaptive macro step: a local error estimate per macro step, on an integer grid of ticks.

Time is counted in ticks of ``H_min`` (``t = ticks * H_min``, never a sum of floats); a macro
step is ``n`` ticks, ``n_min = 1 <= n <= n_max = H_max / H_min``.  The local error estimate is,
per named array ``b`` of the coupling vector, the defect of the input a subsystem integrated
with: the value exchanged at ``t + H`` against the one the receiver assumed there,

* an extrapolated input (all of Jacobi's, the later subsystems' outputs in Gauss–Seidel):
  the predictor of order ``p`` (``cosim.extrapolation``; ``p = 0``: the value held from
  ``t``), a defect of order ``q_b = p + 1`` in ``H``;
* an earlier subsystem's output passed on within a Gauss–Seidel pass and held at ``t + H``
  (``interpolation = 0``): the receiver saw ``u(t + H)`` over the whole step where the output
  went from ``u(t)``, a defect ``u(t + H) - u(t)`` of order ``q_b = 1``; interpolated
  (``interpolation >= 1``): estimated like an extrapolated input (order ``p + 1``);

    err_b = max|u_b(t + H) - u_ref,b(t + H)| / (rtol max|u_b(t + H)| + atol)

(``atol`` in the units of each array — m, m/s, N — a floor for arrays near zero).  An input
defect ``d`` held over a step changes the receiver's state by about ``H d``: holding ``d`` at
the tolerance is error per unit step, so the global error is about ``T rtol`` times the
sensitivity, whatever the number of steps (the estimate depends on the current values only,
so a run resumed from a checkpoint takes the same steps).
A macro step with ``max_b err_b > 1`` is rejected (the caller restores the master's saved
state) and retried shorter; the next ``n`` is ``n * min_b min(GROW, max(0.2, 0.9 err_b^(-1 /
q_b)))``, rounded down to whole ticks (at least one more tick when the factor is 1.2 or more).
"""
from __future__ import annotations

import math

import numpy as np

GROW = 1.5  # largest growth of the macro step from one step to the next


class MacroStepControl:
    """Step-size control of the module docstring over a master's coupling vector."""

    def __init__(self, H_min: float, H_max: float, rtol: float, atol: float, master,
                 interpolation: int = 0):
        if not 0 < H_min <= H_max:
            raise ValueError(f"H_min, H_max: {H_min!r}, {H_max!r}; need 0 < H_min <= H_max")
        self.tick = float(H_min)
        self.n_max = max(int(math.floor(H_max / H_min + 1e-9)), 1)
        self.rtol, self.atol = float(rtol), float(atol)
        lay, p = master.layout, master.predictor.order
        guessed = master.extrapolated
        held = [e for e in lay.entries if e not in guessed and not interpolation]
        self.blocks = [e.slice for e in lay.entries]
        # per block: the defect of the input against its reference, then the consistency
        self.orders = [1 if e in held else p + 1 for e in lay.entries] + [p + 1] * len(lay.entries)
        self._held = lay.index(held)
        self._predicted = lay.index([e for e in lay.entries if e not in held]) if p else None
        self._feeding = [master.layout.targets(i) for i, sub in enumerate(master.subs)
                         if sub.feedthrough]
        self.master = master

    def ticks(self, t: float) -> int:
        """The tick count of time ``t`` (a multiple of the tick)."""
        return int(round(t / self.tick))

    def clamp(self, n: int) -> int:
        return min(max(int(n), 1), self.n_max)

    def consistent(self) -> np.ndarray:
        """The coupling vector with the feed-through outputs read again under the inputs the
        subsystems now hold (after an exchange: those of its time)."""
        m = self.master
        v = m.u.copy()
        for targets in self._feeding:
            m.layout.gather(v, targets, m.t, m.config)
        return v

    def reference(self, ticks_end: int, v0: np.ndarray) -> np.ndarray:
        """Before a step to ``ticks_end`` from the consistent values ``v0``: the values each
        receiver assumes at its end."""
        m, idx = self.master, self._predicted
        ref = m.u.copy()
        ref[self._held] = v0[self._held]
        if idx is not None:
            ref[idx] = m.predictor.predict(ticks_end * self.tick, idx)
        return ref

    def error(self, u: np.ndarray, reference: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The scaled error estimates of a macro step ending with the exchanged ``u`` (and
        ``v``, :meth:`consistent`): per block, the input's defect, then the feed-through
        outputs' change under the exchanged inputs."""
        err = np.zeros(2 * len(self.blocks))
        for i, b in enumerate(self.blocks):
            scale = self.rtol * float(np.max(np.abs(u[b]))) + self.atol
            for j, other in ((i, reference), (i + len(self.blocks), v)):
                d = float(np.max(np.abs(u[b] - other[b])))
                err[j] = d / scale if scale > 0 else (0.0 if d == 0 else math.inf)
        return err

    def propose(self, n: int, err: np.ndarray) -> int:
        """The next step in ticks after a step of ``n`` ticks with errors ``err``."""
        factor = min((GROW if e == 0 else min(GROW, max(0.2, 0.9 * e ** (-1 / q))))
                     for e, q in zip(err, self.orders, strict=True))
        grown = math.floor(n * factor)
        return self.clamp(n + 1 if factor >= 1.2 and grown == n else grown)  # small n can grow
