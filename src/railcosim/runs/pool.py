"""Worker processes that stop with their parent: :class:`WorkerPool`.

A ``ProcessPoolExecutor`` whose workers run in their own process group (a Ctrl-C at the
terminal reaches only the parent, which then asks each worker once), treat SIGINT, SIGTERM
and SIGHUP as a stop request (``KeyboardInterrupt`` in the running task, which a co-simulation
defers to the end of its macro step and a result file records as ``interrupted``; an idle
worker only notes it), run no further task once asked, and check every second that their
parent is alive: when it is gone (even SIGKILLed), a worker stops its task the same way and
exits.  Leaving the ``with`` block on an exception (e.g. the parent's own Ctrl-C or SIGTERM)
cancels the tasks not started, asks the workers to stop, waits for them at most ``grace``
seconds (a second signal: at once) and kills those still running, so none is left behind.
"""
from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing.connection import wait

from .interrupt import SIGNALS, Terminated, note, quiet_lost

PARENT_POLL = 1.0  # s between a worker's checks that its parent is alive
_state = {"busy": False, "stop": False}  # of this process, when it is a worker


def _stop(signum, _frame) -> None:
    _state["stop"] = True
    if _state["busy"]:
        note(signum)  # a raise lost in library code: the task's next DeferredInterrupt acts
        raise KeyboardInterrupt(signal.Signals(signum).name)


def _watch_parent(ppid: int) -> None:
    while os.getppid() == ppid:
        time.sleep(PARENT_POLL)
    os.kill(os.getpid(), signal.SIGTERM)  # the parent is gone: stop the task, then exit
    while _state["busy"]:
        time.sleep(0.1)
    os._exit(1)


def _init() -> None:
    os.setpgrp()
    for s in SIGNALS:
        signal.signal(s, _stop)
    sys.unraisablehook = quiet_lost()
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True).start()


def _task(fn, *args):
    if _state["stop"]:
        raise KeyboardInterrupt("not started")
    _state["busy"] = True
    try:
        return fn(*args)
    finally:
        _state["busy"] = False


class WorkerPool(ProcessPoolExecutor):
    """``ProcessPoolExecutor`` of stoppable workers (module docstring)."""

    def __init__(self, workers: int, grace: float = 30.0):
        super().__init__(workers, initializer=_init)
        self.grace = grace
        self.killed: list[int] = []  # pids still running after ``grace``

    def submit(self, fn, /, *args):
        return super().submit(_task, fn, *args)

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            return super().__exit__(exc_type, exc, tb)
        # the workers are asked with the parent's signal, so their files name the one sent
        self.stop(getattr(signal, str(exc), signal.SIGINT) if isinstance(exc, Terminated)
                  else signal.SIGINT)
        return False

    def stop(self, signum: int = signal.SIGINT) -> None:
        """Cancel the tasks not started, ask the workers to stop with ``signum`` and wait
        (module docstring)."""
        procs = list((self._processes or {}).values())
        hurry = []
        old = {}
        for s in SIGNALS:
            try:
                old[s] = signal.signal(s, lambda *_: hurry.append(1))
            except ValueError:  # not the main thread
                break
        try:
            self.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                with contextlib.suppress(ProcessLookupError):  # already exited
                    os.kill(p.pid, signum)
            end = time.monotonic() + self.grace
            alive = {p.sentinel: p for p in procs}  # a sentinel is ready once its process exited
            while alive and not hurry and time.monotonic() < end:
                for ready in wait(list(alive), timeout=0.2):
                    del alive[ready]
            for p in alive.values():
                with contextlib.suppress(ProcessLookupError):
                    os.kill(p.pid, signal.SIGKILL)
                    self.killed.append(p.pid)
            self.shutdown(wait=True)
        finally:
            for s, h in old.items():
                signal.signal(s, h)

