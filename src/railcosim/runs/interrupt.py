"""Signals held until the end of a macro step, so that an interrupted co-simulation leaves a
checkpoint it can be resumed from (``railcosim run --resume``).

Inside :class:`DeferredInterrupt` a SIGINT, SIGTERM or SIGHUP is only recorded; the driver
asks :attr:`pending` after each macro step, writes its checkpoint, then calls :meth:`deliver`,
which restores the previous handlers and acts as they would have (``KeyboardInterrupt`` for
Ctrl-C, the command line's own SIGTERM/SIGHUP handling, the default action otherwise).  A second
signal before the step ends is delivered at once.  Outside the main thread nothing is deferred.

:func:`terminate_as_interrupt` turns SIGTERM and SIGHUP into :class:`Terminated` (a
``KeyboardInterrupt``), so that the command line stops on them as on Ctrl-C.

A handler that raises may run inside library code that swallows the exception (a weakref
callback of importlib prints "Exception ignored", some compiled code clears it): so the
raising handlers also :func:`note` their signal, a :class:`DeferredInterrupt` entered later
treats a noted signal as pending (the run stops after its first step instead of completing),
and the lost exception's "Exception ignored" report is not printed (:func:`quiet_lost`).
"""
from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading

SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                if hasattr(signal, name))


_noted: list[int] = []  # signals whose handler raised (the raise may have been lost)


def note(signum: int) -> None:
    """Record that a raising handler ran for ``signum`` (module docstring)."""
    _noted.append(signum)


def forget() -> None:
    """Clear the noted signals (a new command in this process)."""
    _noted.clear()


def quiet_lost(hook=None):
    """An ``sys.unraisablehook`` that drops a ``KeyboardInterrupt`` (a noted signal's lost
    raise) and passes anything else to ``hook`` (default: the one installed now)."""
    hook = hook or sys.unraisablehook

    def unraisable(u) -> None:
        if not (_noted and isinstance(u.exc_value, KeyboardInterrupt)):
            hook(u)
    return unraisable


class DeferredInterrupt:
    """Context manager holding :data:`SIGNALS` until :meth:`deliver` (module docstring)."""

    def __init__(self):
        self.pending: int | None = None
        self._old: dict[int, object] = {}

    def __enter__(self) -> DeferredInterrupt:
        if threading.current_thread() is threading.main_thread():
            for s in SIGNALS:
                self._old[s] = signal.signal(s, self._record)
            if _noted:  # a signal came before and its exception was lost: act on it
                self.pending = _noted[-1]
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
    """SIGTERM and SIGHUP raise :class:`Terminated` in the main thread while the block runs,
    SIGINT ``KeyboardInterrupt``; each signal :func:`note`-d (module docstring)."""
    def handler(signum, _frame):
        note(signum)
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise Terminated(signal.Signals(signum).name)

    old, hook = {}, sys.unraisablehook
    forget()
    for sig in SIGNALS:
        with contextlib.suppress(ValueError):  # not the main thread: leave them alone
            old[sig] = signal.signal(sig, handler)
    sys.unraisablehook = quiet_lost(hook)
    try:
        yield
    finally:
        sys.unraisablehook = hook
        for sig, previous in old.items():
            signal.signal(sig, previous)
        forget()
