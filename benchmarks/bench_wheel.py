"""Benchmark: the default wheel case, dt = 1e-6 s, 0.25 s simulated (250 000 steps).

Reports start-up (imports, assembly, static solve, factorisation), compile (first call of the
kernel; cached on disk after the first run), stepping time per step and peak memory, for the
monolithic run and for the co-simulations of the overhead target (W/R X–T, H = 1e-4 s, micro-step
1e-6 s, Jacobi and Gauss–Seidel).  Each timing is repeated 3 times (best and median reported:
this virtual machine's timings scatter by up to 15 %).
Run:  python benchmarks/bench_wheel.py [--quick]
"""
from __future__ import annotations

import platform
import resource
import sys
import time

REPEATS = 3


def main(quick: bool = False) -> None:
    t0 = time.perf_counter()
    import numpy as np

    from railcosim.cosim.master import Master
    from railcosim.integrate.newmark import Newmark, static_equilibrium
    from railcosim.io.case import load_case
    from railcosim.model.assembly import assemble
    from railcosim.model.build import build_system
    from railcosim.runs.sides import build_sides
    t_import = time.perf_counter() - t0
    t_end = 0.025 if quick else 0.25
    case = load_case(None, [f"solver.t_end={max(t_end, 0.25)}"])
    t1 = time.perf_counter()
    system = build_system(case)
    s = assemble(system, list(system.parts))
    x0, f0 = static_equilibrium(s, s.load, np.zeros(1), 0.0)
    nm = Newmark(s, 1e-6)
    nm.set_state(0.0, x0, np.zeros(s.n), np.zeros(s.n), f0)
    nm._factor(1e-6)
    t_setup = time.perf_counter() - t1
    t2 = time.perf_counter()
    nm.advance(1e-6)  # first call: compile or load the cached kernel
    t_compile = time.perf_counter() - t2
    times = []
    for _ in range(REPEATS):
        nm.set_state(0.0, x0, np.zeros(s.n), np.zeros(s.n), f0)
        t3 = time.perf_counter()
        nm.advance(t_end - 1e-6)
        times.append(time.perf_counter() - t3)
    n_steps = int(round((t_end - 1e-6) / 1e-6))
    t_step = min(times)
    print(f"machine: {platform.processor() or platform.machine()}, {platform.python_version()}")
    print(f"monolithic: {s.n} DOFs, {n_steps} steps")
    print(f"  imports {t_import:.2f} s, set-up {t_setup:.3f} s, compile/load {t_compile:.2f} s")
    print(f"  stepping best {t_step:.3f} s = {t_step / n_steps * 1e6:.2f} us/step, median "
          f"{np.median(times):.3f} s of {REPEATS}")
    n_macro = int(round(t_end / 1e-4)) - 1
    mono = t_step * n_macro / (n_steps / 100)  # monolithic time for the same simulated span
    for scheme in ("jacobi", "gauss_seidel"):
        c = load_case(None, ["solver.method='cosim'", "cosim.split='wheel_rail'",
                             "cosim.coupling='X-T'", f"cosim.scheme='{scheme}'",
                             "cosim.macro_step=1e-4"])
        runs = []
        for _ in range(REPEATS):
            subs = build_sides(c)
            master = Master(subs, scheme, c.cosim.feedthrough)
            master.initialize(0.0)
            master.step(1e-4)
            t4 = time.perf_counter()
            for _ in range(n_macro):
                master.step(1e-4)
            runs.append(time.perf_counter() - t4)
        print(f"cosim {scheme} W/R X-T H = 1e-4 s: {n_macro} macro steps, stepping best "
              f"{min(runs):.3f} s, ratio to monolithic best {min(runs) / mono:.3f}, median "
              f"{np.median(runs) / mono:.3f}")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak memory (RSS) {peak:.0f} MiB")


if __name__ == "__main__":
    main("--quick" in sys.argv)
