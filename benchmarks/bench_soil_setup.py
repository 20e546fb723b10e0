"""Soil set-up time with the on-disk cache cold and warm: ``python benchmarks/bench_soil_setup.py``.

Runs ``railcosim run paper/wheel_medium_GS --set solver.t_end=H`` (one macro step, so the wall
time is the set-up: imports, mesh, assembly, factorisations, static start) as a fresh process,
first with an empty cache folder (cold), then again (warm); best of ``REPEATS`` each.  Prints a
markdown row with the machine and its load.
"""
from __future__ import annotations

import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPEATS = 2
TARGET_FREQUENCY = 29.0  # Hz: about 64k soil DOFs on the medium soil


def run(cache: Path, out: Path) -> float:
    env = {**os.environ, "RAILCOSIM_CACHE_DIR": str(cache)}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "railcosim.cli", "run", "paper/wheel_medium_GS.toml",
                    "--set", "solver.t_end=1e-3", "--set", "output.snapshot_times=[]",
                    "--set", f"foundation.target_frequency={TARGET_FREQUENCY}",
                    "-o", str(out), "--no-plot"], env=env, check=True, capture_output=True)
    return time.perf_counter() - t0


def main() -> None:
    cold, warm = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(REPEATS):
            cache = Path(tmp) / f"cache{k}"
            cold.append(run(cache, Path(tmp) / f"cold{k}.nc"))
            warm.append(run(cache, Path(tmp) / f"warm{k}.nc"))
    load = os.getloadavg()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f}")
    print("| soil set-up (medium soil, about 64k DOFs; one macro step) | cold cache | warm cache |")
    print("|---|---|---|")
    print(f"| wall time of the command, best of {REPEATS} | {min(cold):.1f} s | "
          f"{min(warm):.1f} s |")


if __name__ == "__main__":
    main()
