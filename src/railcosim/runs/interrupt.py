"""Signals held until the end of a macro step, so that an interrupted co-simulation leaves a
checkpoint it can be resumed from (``railcosim run --resume``).

Inside :class:`DeferredInterrupt` a SIGINT, SIGTERM or SIGHUP is only recorded; the driver
asks :attr:`pending` after each macro step, writes its checkpoint, then calls :meth:`deliver`,
which restores the previous handlers and acts as they would have (``KeyboardInterrupt`` for
Ctrl-C, the command line's own SIGTERM/SIGHUP handling, the default action otherwise).  A second
signal before the step ends is delivered at once.  Outside the main thread nothing is deferred.

:func:`terminate_as_interrupt` turns SIGTERM and SIGHUP into :class:`Terminated` (a
``KeyboardInterrupt``), so that the command line stops on them as on Ctrl-C.
"""
from __future__ import annotations

import contextlib
import os
import signal
import threading

SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                if hasattr(signal, name))


class DeferredInterrupt:
    """Context manager holding :data:`SIGNALS` until :meth:`deliver` (module docstring)."""

    def __init__(self):
        self.pending: int | None = None
        self._old: dict[int, object] = {}

    def __enter__(self) -> DeferredInterrupt:
        if threading.current_thread() is threading.main_thread():
            for s in SIGNALS:
                self._old[s] = signal.signal(s, self._record)
        return self

    def _record(self, signum, frame) -> None:
        if self.pending is not None:  # asked twice: at once
            self.deliver()
        self.pending = signum

    def _restore(self) -> None:
        for s, old in self._old.items():
            signal.signal(s, old)
        self._old = {}

    def deliver(self) -> None:
        """Act on the pending signal as the handlers before :meth:`__enter__` would."""
        signum, old = self.pending, self._old.get(self.pending)
        self.pending = None
        self._restore()
        if signum is None or old == signal.SIG_IGN:
            return
        if callable(old):
            old(signum, None)  # e.g. Python's KeyboardInterrupt, the CLI's Terminated
        elif old == signal.SIG_DFL:
            os.kill(os.getpid(), signum)
        raise KeyboardInterrupt

    def __exit__(self, *exc) -> bool:
        self._restore()
        return False


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP received (handled like Ctrl-C)."""


@contextlib.contextmanager
def terminate_as_interrupt():
    """SIGTERM and SIGHUP raise :class:`Terminated` in the main thread while the block runs."""
    def handler(signum, _frame):
        raise Terminated(signal.Signals(signum).name)

    old = {}
    for sig in (signal.SIGTERM, signal.SIGHUP):
        with contextlib.suppress(ValueError):  # not the main thread: leave them alone
            old[sig] = signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, previous in old.items():
            signal.signal(sig, previous)
