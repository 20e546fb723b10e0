"""A local worker process serving one side: ``python -m railcosim.runs.worker CASE.json SIDE
ADDRESS PARENT_PID [OUT]`` (started by :func:`~railcosim.runs.connect.start_workers`).

Prints ``ready ADDRESS`` once bound; exits when the master terminates it, falls silent for
``cosim.timeout`` or dies: on Linux the kernel sends SIGTERM when the parent dies (also while
the side is still being built), and the serving loop watches the parent process id.
"""
from __future__ import annotations

import ctypes
import json
import os
import signal
import sys

PR_SET_PDEATHSIG = 1


def _exit_with_parent(parent: int) -> None:
    """SIGTERM when ``parent`` dies (set before the heavy imports: it kills a worker still
    building its side; once serving, :func:`_ready` makes it a clean exit).  Ctrl-C in the
    terminal reaches the whole process group: the master handles it, the worker ignores it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != parent:  # died before the watch was set
        sys.exit(0)


def _ready(address: str) -> None:
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))  # the server terminates its side
    try:
        print("ready", address, flush=True)
    except BrokenPipeError:  # the master is gone
        sys.exit(0)


def main(argv: list[str]) -> int:
    case_file, side, address, parent = argv[:4]
    _exit_with_parent(int(parent))
    from ..io.case import case_from_dict
    from .connect import serve_side
    out = argv[4] if len(argv) > 4 else None
    with open(case_file) as f:
        case = case_from_dict(json.load(f))
    try:
        serve_side(case, side, address, out=out, parent=int(parent), ready=_ready)
    except ValueError as exc:
        print(f"railcosim worker ({side}): {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
