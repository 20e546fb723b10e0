"""A local worker process serving one side: ``python -m railcosim.runs.worker CASE.json SIDE
ADDRESS PARENT_PID [OUT]`` (started by :func:`~railcosim.runs.connect.start_workers`).

Prints ``ready ADDRESS`` once bound; exits when the master terminates it, falls silent for
``cosim.timeout`` or dies (its parent process id changes).
"""
from __future__ import annotations

import json
import sys

from ..io.case import case_from_dict
from .connect import serve_side


def main(argv: list[str]) -> int:
    case_file, side, address, parent = argv[:4]
    out = argv[4] if len(argv) > 4 else None
    with open(case_file) as f:
        case = case_from_dict(json.load(f))
    try:
        serve_side(case, side, address, out=out, parent=int(parent),
                   ready=lambda a: print("ready", a, flush=True))
    except ValueError as exc:
        print(f"railcosim worker ({side}): {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
