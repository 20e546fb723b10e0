"""Soil subsystem benchmark and absorbing-boundary study.

    python benchmarks/soil_benchmark.py timing [--sizes 50k 100k 200k 400k]
    python benchmarks/soil_benchmark.py absorbing

``timing``: paper geometry (81 sleepers 0.6 m apart, hemisphere R = 30 m, medium soil, P1,
symmetry; one P2 case) at several mesh densities, each in a fresh process: mesh + assembly, HHT
factorisation, time per HHT step (H = 1 ms), stable-step estimate, time per explicit step,
peak resident memory.

``absorbing``: what comes back from the boundary.  The surface displacement at r = 4 m under
a 40 ms sin^2 force pulse on a centred footing is computed in a kernel of R = 10 m and in a
reference kernel of R = 30 m (same element sizes, no Rayleigh damping, HHT, H = 0.5 ms) over
the window before waves reflected at 30 m return to the probe; the reflection is
max |w_10 - w_30| / max |w_30| (and the same in the L2 norm) in %, with and without dashpots.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import resource
import subprocess
import sys
import time

import numpy as np

from railcosim.cosim.soil import SoilSubsystem
from railcosim.integrate.explicit import stable_time_step
from railcosim.model.soil import SOIL_PRESETS, build_model, soil_mesh, soil_model

# (target_frequency [Hz], track_element_size [m], size_growth, element_order) per nominal size
SIZES = {"50k": (25.0, 0.2, 0.3, 1), "100k": (35.0, 0.2, 0.25, 1), "200k": (45.0, 0.125, 0.2, 1),
         "400k": (60.0, 0.1, 0.15, 1), "200k-P2": (20.0, 0.25, 0.35, 2)}
SLEEPERS = (np.arange(81) - 40) * 0.6


def _peak_memory_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20


def _timed(fn, *args, **kw):
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t0


def time_one(size: str, hht_steps: int = 20, explicit_steps: int = 200) -> dict:
    f, h, g, order = SIZES[size]
    params = SOIL_PRESETS["medium"].with_(radius=30.0, target_frequency=f, track_element_size=h,
                                          size_growth=g, element_order=order)
    (mesh, footprints), t_mesh = _timed(soil_mesh, params, SLEEPERS)
    model, t_asm = _timed(build_model, params, footprints, mesh)
    forces = {"ballast_force": np.full(len(SLEEPERS), 20e3)}
    row = {"size": size, "dofs": model.n_dofs, "elements": mesh.nelements,
           "mesh_s": t_mesh, "assembly_s": t_asm}
    soil = SoilSubsystem(params, SLEEPERS, model=model, method="hht", dt=1e-3)
    _, row["static_s"] = _timed(soil.initialize, 0.0, forces)
    _, row["hht_factorisation_s"] = _timed(soil._integrator, 1e-3)
    t0 = time.perf_counter()
    for k in range(hht_steps):
        soil.set_inputs({"ballast_force": forces["ballast_force"] * (1 + 0.1 * np.sin(k))})
        soil.do_step(k * 1e-3, 1e-3)
    row["hht_step_s"] = (time.perf_counter() - t0) / hht_steps
    del soil
    m = model.m_lumped
    dt, row["stable_dt_estimate_s"] = _timed(stable_time_step, m, model.C, model.K,
                                             params.rayleigh_beta)
    row["explicit_dt"] = dt
    soil = SoilSubsystem(params, SLEEPERS, model=model, method="explicit", dt=dt)
    soil.initialize(0.0, forces)
    integ = soil._integrator(dt)
    integ.restore(soil.save_state())
    f_load = integ.f.copy()
    t0 = time.perf_counter()
    for _ in range(explicit_steps):
        integ.step(f_load)
    row["explicit_step_s"] = (time.perf_counter() - t0) / explicit_steps
    row["peak_memory_gib"] = _peak_memory_gib()
    return row


def _probe_history(params, radius, t_end, H, pulse, r_probe, dashpots=True):
    p = params.with_(radius=radius)
    model = soil_model(p, [0.0])
    if not dashpots:
        model = dataclasses.replace(model, C=0 * model.C)
    soil = SoilSubsystem(p, [0.0], probes=[("probe", 0.0, r_probe)], model=model)
    soil.initialize(0.0, {"ballast_force": np.zeros(1)})
    w = np.empty(round(t_end / H))
    for k in range(w.size):
        t = k * H
        force = 1e5 * np.sin(np.pi * t / pulse) ** 2 if t < pulse else 0.0
        soil.set_inputs({"ballast_force": np.array([force])})
        soil.do_step(t, H)
        w[k] = soil.probes()["probe"][0]
    return w, model.n_dofs


def absorbing_study(r_small: float = 10.0, r_big: float = 30.0, r_probe: float = 4.0) -> dict:
    """Reflection from the R = r_small boundary, measured against an R = r_big kernel."""
    params = SOIL_PRESETS["medium"].with_(target_frequency=40.0, rayleigh_beta=0.0,
                                          footing_width=0.5, footing_length=1.0,
                                          size_growth=0.3, elements_per_wavelength=6.0)
    H, pulse = 5e-4, 0.04  # sin^2 pulse of 40 ms: content below about 50 Hz
    # waves reflected at r_big come back to the probe after (2 r_big - r_probe) / c_p
    t_end = (2 * r_big - r_probe) / params.pressure_wave_speed
    ref, n_big = _probe_history(params, r_big, t_end, H, pulse, r_probe)
    row = {"window_s": t_end, "dofs_big": n_big, "peak_w_ref_m": float(np.abs(ref).max())}
    for label, dashpots in (("dashpots", True), ("no_dashpots", False)):
        w, row["dofs_small"] = _probe_history(params, r_small, t_end, H, pulse, r_probe, dashpots)
        row[f"peak_reflection_percent_{label}"] = float(100 * np.abs(w - ref).max()
                                                        / np.abs(ref).max())
        row[f"rms_reflection_percent_{label}"] = float(100 * np.linalg.norm(w - ref)
                                                       / np.linalg.norm(ref))
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study", choices=["timing", "absorbing", "one"])
    parser.add_argument("--sizes", nargs="+", default=[k for k in SIZES if k != "400k"])
    args = parser.parse_args()
    if args.study == "one":
        print(json.dumps(time_one(args.sizes[0])))
    elif args.study == "timing":
        for size in args.sizes:
            out = subprocess.run([sys.executable, __file__, "one", "--sizes", size],
                                 capture_output=True, text=True, check=False)
            print(out.stdout.strip() or out.stderr.strip().splitlines()[-1], flush=True)
    else:
        print(json.dumps(absorbing_study()))


if __name__ == "__main__":
    main()
