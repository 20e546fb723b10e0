"""Soil set-up time with the on-disk cache cold and warm: ``python benchmarks/bench_soil_setup.py``.

Runs ``railcosim run paper/wheel_medium_GS --set solver.t_end=H`` (one macro step, so the wall
time is the set-up: imports, mesh, assembly, factorisations, static start) as a fresh process,
first with an empty cache folder (cold), then again (warm); best of ``REPEATS`` (or the first
argument) each, wall time and the command's CPU time (user + system, all threads).  Prints a
markdown row with the machine and its load before and after.
"""
from __future__ import annotations

import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPEATS = 3
TARGET_FREQUENCY = 29.0  # Hz: 80 514 reduced soil DOFs on the medium soil (issue 11: "about 64k")


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run(cache: Path, out: Path) -> tuple[float, float]:
    """Wall and CPU time [s] of one command."""
    env = {**os.environ, "RAILCOSIM_CACHE_DIR": str(cache)}
    t0, c0 = time.perf_counter(), _cpu()
    subprocess.run([sys.executable, "-m", "railcosim.cli", "run", "paper/wheel_medium_GS.toml",
                    "--set", "solver.t_end=1e-3", "--set", "output.snapshot_times=[]",
                    "--set", f"foundation.target_frequency={TARGET_FREQUENCY}",
                    "-o", str(out), "--no-plot"], env=env, check=True, capture_output=True)
    return time.perf_counter() - t0, _cpu() - c0


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else REPEATS
    before = os.getloadavg()
    cold, warm = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(repeats):
            cache = Path(tmp) / f"cache{k}"
            cold.append(run(cache, Path(tmp) / f"cold{k}.nc"))
            warm.append(run(cache, Path(tmp) / f"warm{k}.nc"))
    after = os.getloadavg()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average (1 min) {before[0]:.2f} before, {after[0]:.2f} after")
    print("| soil set-up (medium soil, 80.5k DOFs; one macro step) | cold cache | warm cache |")
    print("|---|---|---|")
    for k, what in ((0, "wall"), (1, "CPU (user + system)")):
        print(f"| {what} time of the command, best of {repeats} | "
              f"{min(r[k] for r in cold):.1f} s | {min(r[k] for r in warm):.1f} s |")


if __name__ == "__main__":
    main()
