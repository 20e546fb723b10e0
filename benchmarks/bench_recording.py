"""Benchmark: recording cost and result size of the default ``railcosim run`` (250 000 steps).

Compares the whole monolithic run in the solver (``railcosim.runs.simulate`` of the default
case: assembly, static start, stepping with the recording, netCDF writes) with the bare stepping
of the same steps (``Newmark.advance`` over ``t_end`` without a record), alternated, best of
REPEATS each, in wall-clock and in CPU time (this virtual machine is shared: under load the CPU
times scatter less; the ratio of the two bests is the figure).  Also reports the wall time in
the netCDF writes (compression included) and the file size.
Run:  python benchmarks/bench_recording.py [KEY=VALUE ...]   (case overrides, as ``--set``)
"""
from __future__ import annotations

import os
import platform
import sys
import tempfile
import time

REPEATS = 5


def main(overrides: list[str]) -> None:
    import numpy as np

    from railcosim.integrate.newmark import Newmark
    from railcosim.io import results
    from railcosim.io.case import load_case
    from railcosim.model.build import build_system
    from railcosim.runs import simulate
    from railcosim.runs.monolithic import monolithic_static

    case = load_case(None, overrides)
    s, x0, f0 = monolithic_static(build_system(case))
    nm = Newmark(s, **case.integrator_options())
    writes = [0.0, 0.0]  # wall, CPU
    write = results.ResultWriter._write

    def timed_write(self, *args):
        t, c = time.perf_counter(), time.process_time()
        write(self, *args)
        writes[0] += time.perf_counter() - t
        writes[1] += time.process_time() - c

    results.ResultWriter._write = timed_write
    stepping, solver, in_writes, cpu = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "r.nc")
        for k in range(REPEATS + 1):  # the first round loads the compiled kernel
            nm.set_state(0.0, x0, np.zeros(s.n), np.zeros(s.n), f0)
            c0, t0 = time.process_time(), time.perf_counter()
            nm.advance(case.solver.t_end)
            c1, t1 = time.process_time(), time.perf_counter()
            writes[:] = 0.0, 0.0
            simulate(case, out, overwrite=True)
            c2, t2 = time.process_time(), time.perf_counter()
            if k:
                stepping.append(t1 - t0)
                solver.append(t2 - t1)
                in_writes.append(tuple(writes))
                cpu.append((c1 - c0, c2 - c1))
        size = os.path.getsize(out)
    n_steps = int(nm.clock[2]) // (REPEATS + 1)
    print(f"machine: {platform.processor() or platform.machine()}, "
          f"Python {platform.python_version()}; load {os.getloadavg()[0]:.2f}")
    print(f"case overrides: {overrides or 'none'}; {n_steps} steps")
    print(f"  stepping best {min(stepping):.3f} s, whole run in the solver best {min(solver):.3f} s"
          f" (writes {min(w for w, _ in in_writes):.3f} s): ratio "
          f"{min(solver) / min(stepping):.3f}")
    step_cpu, solver_cpu = (min(c) for c in zip(*cpu, strict=True))
    print(f"  CPU time: stepping best {step_cpu:.3f} s, solver best {solver_cpu:.3f} s (writes "
          f"{min(c for _, c in in_writes):.3f} s): ratio {solver_cpu / step_cpu:.3f}")
    print(f"  medians: stepping {np.median(stepping):.3f} s, solver {np.median(solver):.3f} s")
    print(f"  result file {size / 1e6:.2f} MB")


if __name__ == "__main__":
    main(sys.argv[1:])
