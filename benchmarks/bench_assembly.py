"""Benchmark: set-up time and step time against the track length (issue 8, item 14).

For each ``track.n_sleepers`` (default 81, 1 000, 10 000, 100 000; the wheel case, monolithic):

* set-up: build the system, assemble it, static equilibrium, Newmark set-up with its
  factorisation (best of ``--repeats``, wall time, each phase its own best);
* stepping: ``--steps`` Newmark steps of dt = 1e-6 s without recording (best of ``--repeats``,
  after one step that loads the compiled kernel);
* peak memory: the maximum resident set of a fresh process that does only this size.

Each size runs in its own process (``--one N`` prints one JSON line).  The markdown table, with
the machine (``lscpu`` model name, cores, load average before and after), is printed and
written to ``--out`` (default ``benchmarks/assembly_results.md``, between the ``MARK`` lines: the
rest of the file is kept; ``--out -`` writes nothing).
Run:  python benchmarks/bench_assembly.py [--sizes 81,1000] [--repeats 3] [--steps 2000]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

DT = 1e-6
PHASES = ("build", "assemble", "static", "newmark")
MARK = ("<!-- bench_assembly.py: begin -->", "<!-- bench_assembly.py: end -->")


def one(n_sleepers: int, repeats: int, steps: int) -> dict:
    """Timings of one size in this process (see the module docstring)."""
    import numpy as np

    from railcosim.integrate.newmark import Newmark, static_equilibrium
    from railcosim.io.case import load_case
    from railcosim.model.assembly import assemble
    from railcosim.model.build import build_system

    case = load_case(None, [f"track.n_sleepers={n_sleepers}", f"solver.dt={DT}",
                            "solver.t_end=0.01", "output.snapshot_times=[]"])
    best = dict.fromkeys(PHASES, np.inf)
    for _ in range(repeats):
        t = [time.perf_counter()]
        system = build_system(case)
        t.append(time.perf_counter())
        s = assemble(system, list(system.parts))
        t.append(time.perf_counter())
        x0, f0 = static_equilibrium(s, s.load, np.zeros(len(s.contacts)), 0.0)
        t.append(time.perf_counter())
        integ = Newmark(s, **case.integrator_options())
        integ._factor(DT)
        t.append(time.perf_counter())
        for phase, dt in zip(PHASES, np.diff(t), strict=True):
            best[phase] = min(best[phase], dt)
    out = {"n_sleepers": n_sleepers, "dofs": s.n, **best, "setup": sum(best.values())}
    if steps:
        zero = np.zeros(s.n)
        integ.set_state(0.0, x0, zero, zero, f0)
        integ.advance(DT)  # load (or compile) the kernel
        runs = []
        for _ in range(repeats):
            integ.set_state(0.0, x0, zero, zero, f0)
            t0 = time.perf_counter()
            integ.advance(steps * DT)
            runs.append(time.perf_counter() - t0)
        out["us_per_step"] = min(runs) / steps * 1e6
    out["peak_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def machine() -> str:
    lscpu = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
    model = next((line.split(":", 1)[1].strip() for line in lscpu.splitlines()
                  if line.startswith("Model name")), platform.processor())
    return f"{model}, {os.cpu_count()} cores, Python {platform.python_version()}"


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def table(rows: list[dict], steps: int) -> str:
    head = ("| n_sleepers | DOFs | build [s] | assemble [s] | static [s] | Newmark set-up [s] "
            f"| set-up total [s] | µs/step ({steps} steps) | µs/step per 1 000 DOFs "
            "| peak RSS [MiB] |")
    lines = [head, "|" + "---|" * head.count(" | ") + "---|"]
    for r in rows:
        us = r.get("us_per_step")
        step = f"{us:.1f} | {us / r['dofs'] * 1e3:.2f}" if us else "– | –"
        lines.append(f"| {r['n_sleepers']:,} | {r['dofs']:,} | {r['build']:.3f} | "
                     f"{r['assemble']:.3f} | {r['static']:.3f} | {r['newmark']:.3f} | "
                     f"{r['setup']:.3f} | {step} | {r['peak_mib']:.0f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="81,1000,10000,100000")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--out", default=str(Path(__file__).with_name("assembly_results.md")))
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one(args.one, args.repeats, args.steps)))
        return
    load_before, rows = load(), []
    for n in (int(v) for v in args.sizes.split(",")):
        done = subprocess.run([sys.executable, __file__, "--one", str(n), "--repeats",
                               str(args.repeats), "--steps", str(args.steps)],
                              capture_output=True, text=True, check=True)
        rows.append(json.loads(done.stdout.splitlines()[-1]))
        print(f"n_sleepers = {n}: set-up {rows[-1]['setup']:.3f} s", file=sys.stderr)
    text = (f"Machine: {machine()}; load average (1, 5, 15 min) {load_before} before, "
            f"{load()} after; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
            f"best of {args.repeats}.\n\n{table(rows, args.steps)}\n")
    print(text)
    if args.out != "-":
        out = Path(args.out)
        old = out.read_text() if out.exists() else f"{MARK[0]}\n{MARK[1]}\n"
        head, rest = old.split(MARK[0], 1)
        out.write_text(f"{head}{MARK[0]}\n{text}{MARK[1]}{rest.split(MARK[1], 1)[1]}")


if __name__ == "__main__":
    main()
