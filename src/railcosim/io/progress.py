"""Progress of a run for a person: set-up stages, then simulated time, rate and ETA.

A :class:`ProgressReport` is the ``progress`` object of :func:`railcosim.runs.simulate`: the
drivers call ``progress.stage(name)`` at each set-up phase and ``progress(t)`` as the
simulated time ``t`` [s] advances.  On a terminal ``bar(t)`` draws (e.g. a rich bar);
otherwise (a log file, a pipe) a line is printed every ``every`` seconds of wall time.
"""
from __future__ import annotations

import time
from collections.abc import Callable


class ProgressReport:
    """Stage lines and progress lines through ``say(line)``; ``bar(t)`` instead of the lines
    when given (a terminal)."""

    def __init__(self, say: Callable[[str], None], t_end: float,
                 bar: Callable[[float], None] | None = None, every: float = 10.0,
                 clock: Callable[[], float] = time.monotonic):
        self.say, self.t_end, self.bar, self.every, self.clock = say, t_end, bar, every, clock
        self._start = self._last = clock()
        self._first: tuple[float, float] | None = None  # (wall, t) of the first progress call

    def stage(self, name: str) -> None:
        self.say(f"[{self.clock() - self._start:6.1f} s] {name}")

    def __call__(self, t: float) -> None:
        if self.bar is not None:
            self.bar(t)
            return
        now = self.clock()
        if self._first is None:
            self._first = (now, t)
        if now - self._last < self.every:
            return
        self._last = now
        wall, t0 = now - self._first[0], t - self._first[1]
        rate = t0 / wall if wall > 0 else 0.0
        eta = f"ETA {max(self.t_end - t, 0.0) / rate:.0f} s" if rate > 0 else "ETA unknown"
        self.say(f"[{now - self._start:6.1f} s] t = {t:.4g} s of {self.t_end:g} s "
                 f"({t / self.t_end:.0%}), {rate:.3g} s simulated per s, {eta}")
