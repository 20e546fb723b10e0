"""Benchmark: one macro step through the FMI interface against in-process (W/R X-T, H = 1e-4 s).

The default wheel case co-simulated (Jacobi, micro-step 1e-6 s and, to expose the interface
cost, H = dt = 1e-4 s with one micro-step), with railcosim's sides in-process, with the lower
(rail + sleepers) or the upper (wheel) side as its exported FMU, or both: wall time per macro
step of ``Master.step`` (best and median of 5 repeats of N steps, after a warm-up); then each
side alone, the cost of each call of a macro step in-process and through the FMU.
Run:  python benchmarks/bench_fmu.py [--quick]
"""
from __future__ import annotations

import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

from timing import macro_step_times


def per_step(case, n: int, repeats: int = 5) -> tuple[float, float]:
    from railcosim.cosim.master import Master
    from railcosim.runs.sides import build_sides

    subs = build_sides(case)
    master = Master(subs, "jacobi", case.cosim.feedthrough)
    master.initialize(0.0)
    times = macro_step_times(master, case.cosim.macro_step, 20, repeats, n)
    for s in subs:
        s.terminate()
    return min(times), statistics.median(times)


def per_call(case, side: str, n: int) -> dict[str, float]:
    """Best-of-3 µs per ``set_inputs``, ``do_step`` and ``get_outputs`` of one side alone."""
    import numpy as np

    from railcosim.runs.sides import build_side, static_inputs

    sub = build_side(case, side)
    inputs = {k: v for k, v in static_inputs(case).items() if k in sub.inputs}
    sub.initialize(0.0, inputs)
    sub.get_outputs()
    clock = {"t": 0.0}
    H = case.cosim.macro_step

    def step():
        sub.do_step(clock["t"], H)
        clock["t"] += H
    calls = {"set_inputs": lambda: sub.set_inputs(inputs), "do_step": step,
             "get_outputs": sub.get_outputs}
    for _ in range(20):
        step()
    out = {}
    for name, call in calls.items():
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            for _ in range(n):
                call()
            best = min(best, (time.perf_counter() - t0) / n)
        out[name] = best * 1e6
    sub.terminate()
    return out


def main(quick: bool = False) -> None:
    import fmpy
    import numpy
    import pythonfmu

    from railcosim.io.case import load_case
    from railcosim.runs.sides import build_side
    from railcosim.transport.fmu_export import export_fmu

    print(f"python {platform.python_version()}, numpy {numpy.__version__}, FMPy "
          f"{fmpy.__version__}, pythonfmu {pythonfmu.__version__}, "
          f"{platform.processor() or platform.machine()}")
    n = 50 if quick else 300
    for dt in (1e-6, 1e-4):
        sets = ["solver.method='cosim'", "cosim.split='wheel_rail'", "cosim.coupling='X-T'",
                "cosim.macro_step=1e-4", f"solver.dt={dt}", "solver.t_end=0.25",
                "output.checkpoint_interval=0", "output.snapshot_times=[]"]
        base = load_case(None, sets)
        with tempfile.TemporaryDirectory() as tmp:
            fmus = {s: export_fmu(base.model_dump(mode="json"), s, build_side(base, s),
                                  Path(tmp) / f"{s}.fmu") for s in ("upper", "lower")}
            rows = []
            for label, sides in (("in-process", ()), ("lower as FMU", ("lower",)),
                                 ("upper as FMU", ("upper",)),
                                 ("both as FMUs", ("upper", "lower"))):
                c = load_case(None, sets + [f"cosim.{s}.fmu='{fmus[s]}'" for s in sides])
                rows.append((label, *per_step(c, n)))
            if dt == 1e-4:
                calls = {(s, how): per_call(load_case(None, sets + (
                    [f"cosim.{s}.fmu='{fmus[s]}'"] if how == "FMU" else [])), s, n)
                    for s in ("upper", "lower") for how in ("in-process", "FMU")}
        ref = rows[0][1]
        print(f"\nmicro-step {dt:g} s, H = 1e-4 s, {n} macro steps x 5")
        print("| sides | best µs/macro step | median | overhead vs in-process (best) |")
        print("|---|---|---|---|")
        for label, best, med in rows:
            print(f"| {label} | {best * 1e6:.1f} | {med * 1e6:.1f} | "
                  f"{(best - ref) * 1e6:+.1f} µs |")
    print("\none side alone, micro-step = H = 1e-4 s: best-of-3 µs per call")
    print("| side | call | in-process | FMU | FMU - in-process |")
    print("|---|---|---|---|---|")
    for side in ("upper", "lower"):
        for name, t in calls[side, "in-process"].items():
            f = calls[side, "FMU"][name]
            print(f"| {side} | {name} | {t:.1f} | {f:.1f} | {f - t:+.1f} |")


if __name__ == "__main__":
    main("--quick" in sys.argv)
