"""Cost of the run-end checks per macro step (:class:`railcosim.runs.watch.Watch.check`: contact
opened, coupling residual, energy created at the cut — one compiled call) against one macro step
of the master, W/R X–T and X–X Jacobi at H = 1e-6 s (the issue's reference configuration).

    python benchmarks/bench_watch.py [repeats]

Prints best-of-``repeats`` microseconds per call (CPU time of this process: on a shared machine
the wall time also counts the waits for a core) of: ``Watch.check``; the previous release's
numpy contact test alone (``np.min(u[force]) <= 0``, what the compiled call replaces); and
``Master.step``; with the machine and its load (``uptime``).
"""
from __future__ import annotations

import os
import platform
import sys
import time

import numpy as np

from railcosim.cosim.master import MacroReport
from railcosim.io.case import load_case
from railcosim.runs.connect import connect_sides
from railcosim.runs.cosim import make_master
from railcosim.runs.sides import integration_order
from railcosim.runs.watch import Watch

H, N = 1e-6, 20000


def best(f, repeats: int, n: int = N) -> float:
    """Best mean CPU time [us] of ``n`` calls of ``f``, ``repeats`` times."""
    out = []
    for _ in range(repeats):
        t0 = time.process_time()
        for _ in range(n):
            f()
        out.append((time.process_time() - t0) / n * 1e6)
    return min(out)


def measure(coupling: str, repeats: int) -> str:
    case = load_case("paper/wheel_rigid_cosim_WR_XT_J", [
        f"cosim.coupling='{coupling}'", f"cosim.macro_step={H}", "solver.t_end=0.01",
        "output.snapshot_times=[]"])
    upper, lower = connect_sides(case, "bench.nc")
    master = make_master(case, integration_order(case, upper, lower))
    master.initialize(0.0)
    for _ in range(50):
        master.step(H)
    watch = Watch(master, {}, case)
    watch.start()
    report = MacroReport(master.t)
    force, u = master.layout.entries[0].slice, master.u
    check = best(lambda: watch.check(1, report), repeats)
    numpy_test = best(lambda: np.min(u[force]) <= 0, repeats)
    step = best(lambda: master.step(H), max(repeats // 2, 1), 2000)
    for sub in (upper, lower):
        sub.terminate()
    return (f"W/R {coupling} Jacobi, H = {H:g} s: Watch.check {check:.2f} us, numpy contact "
            f"test alone {numpy_test:.2f} us, Master.step {step:.1f} us")


def main(repeats: int) -> None:
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
          f"load {os.getloadavg()[0]:.1f}")
    for coupling in ("X-T", "X-X"):
        print(measure(coupling, repeats))
    print(f"load {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 7)
