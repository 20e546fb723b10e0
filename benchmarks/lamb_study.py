"""Lamb's problem: the 3D finite element soil against Pekeris' closed form (nu = 1/4).

    python benchmarks/lamb_study.py [--cases P1-0.30 P2-0.40 ...] [--png benchmarks/lamb_study.png]
                                    [--json results.json]

A vertical point load P ramped linearly to its final value over the rise time ``rise`` acts at
a mesh vertex at the centre of the free surface of a hemispherical kernel (medium soil,
E = 155 MPa, nu = 0.25, rho = 1540 kg/m3, no Rayleigh damping, dashpots and weak springs on the
hemisphere, symmetry plane y = 0 carrying half of the load).  HHT-alpha integrates from rest;
the downward surface displacement at r = 2, 4, 6 m (on the x axis) is compared with Pekeris'
step response convolved with the same ramp, w_ramp(t) = (1/rise) int_{t-rise}^{t} w(s) ds,
over the window t < (2R - r)/c_p before a P wave reflected at the boundary can reach the probe.

Reported per case and distance: the peak error max|FE - ref| / max|ref| and the rms error
||FE - ref|| / ||ref|| over the window, the late-time level (mean over the last 10 ms of the
window) against Boussinesq, and the times of the Rayleigh trough (minimum of w) and of the
Rayleigh front (w reaching half the static level) against those of the
reference.  Plots the cases of ``PLOTTED``; ``--json`` stores all histories.
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass

import numpy as np
from scipy.integrate import quad

from railcosim.integrate.hht import HHTAlpha
from railcosim.model.soil import SOIL_PRESETS, SoilModel, build_model, hemisphere_mesh
from railcosim.verification.analytic import boussinesq_surface, pekeris_vertical_step, wave_speeds

SOIL = SOIL_PRESETS["medium"].with_(rayleigh_beta=0.0)
LOAD = 100e3          # P [N], downward, on the whole half-space
DISTANCES = (2.0, 4.0, 6.0)


@dataclass(frozen=True)
class Case:
    """Discretisation: element order, size at the surface patch |x|, |y| <= ``patch`` [m],
    its growth with the distance from the patch, far-field size [m], kernel radius [m],
    rise time [s], time step [s], HHT alpha."""

    order: int
    h_near: float
    growth: float = 0.15
    h_far: float = 1.5
    radius: float = 15.0
    patch: float = 6.5
    rise: float = 5e-3
    dt: float = 2.5e-4
    alpha: float = -0.05


CASES = {
    "P1-0.30": Case(1, 0.30),
    "P1-0.20": Case(1, 0.20),
    "P1-0.14": Case(1, 0.14),
    "P2-0.40": Case(2, 0.40, growth=0.2, h_far=2.0),
    "P2-0.28": Case(2, 0.28, growth=0.2, h_far=2.0),
    "P2-0.28-a0": Case(2, 0.28, growth=0.2, h_far=2.0, alpha=0.0),
    "P2-0.40-dt/2": Case(2, 0.40, growth=0.2, h_far=2.0, dt=1.25e-4),
    "P1-0.20-rise10": Case(1, 0.20, rise=10e-3),
    "P2-0.40-rise10": Case(2, 0.40, growth=0.2, h_far=2.0, rise=10e-3),
}
PLOTTED = ("P1-0.30", "P1-0.14", "P2-0.28")


def lamb_model(case: Case) -> tuple[SoilModel, int]:
    """Soil model with a vertex at the origin; returns it and the reduced index of u_z there."""
    params = SOIL.with_(radius=case.radius, element_order=case.order)
    mesh = hemisphere_mesh(case.radius, case.h_far, case.h_near, case.growth,
                           (-case.patch, case.patch, case.patch), [], params.symmetry,
                           [(0.0, 0.0)])
    model = build_model(params, [], mesh)
    origin = int(np.argmin(np.linalg.norm(mesh.p, axis=0)))
    full_dof = model.basis.nodal_dofs[2, origin]
    column = model.T[full_dof].indices
    assert column.size == 1 and np.linalg.norm(mesh.p[:, origin]) < 1e-9
    return model, int(column[0])


def simulate(model: SoilModel, load_dof: int, case: Case, t_end: float,
             distances=DISTANCES) -> tuple[np.ndarray, np.ndarray]:
    """HHT-alpha from rest under the ramped point load; times (n,) [s] and the downward
    displacement (n, len(distances)) [m] at (r, 0, 0)."""
    half = LOAD / (2.0 if model.params.symmetry else 1.0)
    probe = model.probe_matrix(np.column_stack([distances, np.zeros(len(distances))]))
    hht = HHTAlpha(model.M, model.C, model.K, case.dt, alpha=case.alpha)
    n = int(round(t_end / case.dt))
    t = case.dt * np.arange(n + 1)
    w = np.zeros((n + 1, len(distances)))
    f = np.zeros(model.n_dofs)
    for k in range(1, n + 1):
        f[load_dof] = -half * min(t[k] / case.rise, 1.0)
        hht.step(f)
        w[k] = -(probe @ hht.x)
    return t, w


def pekeris_ramp(t: np.ndarray, r: float, rise: float) -> np.ndarray:
    """Pekeris' step response at r [m] convolved with the ramp of ``rise`` [s] (downward, m):
    (W(t) - W(t - rise)) / rise with W(t) = int_0^t w(s) ds."""
    cp, cs, cr = wave_speeds(SOIL.young_modulus, SOIL.poisson_ratio, SOIL.density)
    tp, ts, tr = r / cp, r / cs, r / cr

    def step(s):
        return float(pekeris_vertical_step(s, r, LOAD, SOIL.young_modulus, SOIL.density))

    def regular(s):  # w sqrt(t_R - s): bounded across the Rayleigh singularity at t_R
        s = min(s, tr * (1.0 - 1e-12))
        return step(s) * np.sqrt(tr - s)

    def before_rayleigh(a):  # int_a^{t_R} w ds, t_S <= a <= t_R
        return quad(regular, a, tr, weight="alg", wvar=(0.0, -0.5))[0]

    w_s = quad(step, tp, ts)[0]
    w_r = w_s + before_rayleigh(ts)

    def integral(b):
        if b <= tp:
            return 0.0
        if b <= ts:
            return quad(step, tp, b)[0]
        if b < tr:
            return w_r - before_rayleigh(b)
        return w_r + quad(step, tr, b)[0]

    return np.array([(integral(b) - integral(b - rise)) / rise for b in t])


def half_level_time(t: np.ndarray, w: np.ndarray, static: float) -> float:
    """First time [s] at which w reaches half the static level (the Rayleigh-wave front);
    NaN if never."""
    above = w >= 0.5 * static
    if not above[1:].any():
        return float("nan")
    k = 1 + int(np.argmax(above[1:]))
    return float(np.interp(0.5 * static, w[k - 1:k + 1], t[k - 1:k + 1]))


def window_end(r: float, radius: float) -> float:
    """First possible arrival at (r, 0, 0) of a P wave from the origin reflected by the
    hemisphere of ``radius`` [s]."""
    return (2.0 * radius - r) / wave_speeds(SOIL.young_modulus, SOIL.poisson_ratio,
                                            SOIL.density)[0]


def compare(t: np.ndarray, w: np.ndarray, r: float, case: Case) -> dict:
    """Errors of the FE history ``w`` at r against the ramped Pekeris response."""
    inside = t < window_end(r, case.radius)
    t, w = t[inside], w[inside]
    ref = pekeris_ramp(t, r, case.rise)
    late = t > t[-1] - 0.01
    static = float(boussinesq_surface(r, LOAD, SOIL.young_modulus, SOIL.poisson_ratio))
    return {"r": r, "window_s": float(t[-1]),
            "peak_error": float(np.max(np.abs(w - ref)) / np.max(np.abs(ref))),
            "rms_error": float(np.linalg.norm(w - ref) / np.linalg.norm(ref)),
            "late_level_error": float(np.mean(w[late]) / static - 1.0),
            "ref_late_level_error": float(np.mean(ref[late]) / static - 1.0),
            "trough_time_s": float(t[np.argmin(w)]), "ref_trough_time_s": float(t[np.argmin(ref)]),
            "front_time_s": half_level_time(t, w, static),
            "ref_front_time_s": half_level_time(t, ref, static),
            "t": t.tolist(), "w": w.tolist(), "ref": ref.tolist()}


def run_case(name: str) -> dict:
    case = CASES[name]
    t0 = time.perf_counter()
    model, load_dof = lamb_model(case)
    t1 = time.perf_counter()
    t_end = max(window_end(r, case.radius) for r in DISTANCES)
    t, w = simulate(model, load_dof, case, t_end)
    t2 = time.perf_counter()
    rows = [compare(t, w[:, j], r, case) for j, r in enumerate(DISTANCES)]
    print(f"{name}: {model.n_dofs} DOFs, build {t1 - t0:.1f} s, {len(t) - 1} steps "
          f"{t2 - t1:.1f} s", flush=True)
    for row in rows:
        print(f"  r = {row['r']:.0f} m: peak error {100 * row['peak_error']:.1f} %, rms error "
              f"{100 * row['rms_error']:.1f} %, late level "
              f"{100 * row['late_level_error']:+.1f} % "
              f"(ref {100 * row['ref_late_level_error']:+.1f}"
              f" %), trough {1e3 * row['trough_time_s']:.2f} ms (ref "
              f"{1e3 * row['ref_trough_time_s']:.2f} ms), half-level front "
              f"{1e3 * row['front_time_s']:.2f} ms (ref {1e3 * row['ref_front_time_s']:.2f} ms)",
              flush=True)
    return {"case": name, **case.__dict__, "dofs": model.n_dofs,
            "elements": int(model.basis.mesh.nelements), "build_s": t1 - t0,
            "steps": len(t) - 1, "stepping_s": t2 - t1, "probes": rows}


def plot(results: list[dict], path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(DISTANCES), 1, figsize=(8, 9), sharex=True)
    for j, ax in enumerate(axes):
        first = results[0]["probes"][j]
        ax.plot(1e3 * np.array(first["t"]), 1e6 * np.array(first["ref"]), "k-", lw=2,
                label="Pekeris * ramp")
        for res in results:
            p = res["probes"][j]
            ax.plot(1e3 * np.array(p["t"]), 1e6 * np.array(p["w"]), lw=1,
                    label=f"{res['case']} ({res['dofs']} DOFs)")
        ax.axhline(1e6 * boussinesq_surface(DISTANCES[j], LOAD, SOIL.young_modulus,
                                            SOIL.poisson_ratio), color="0.6", ls=":")
        ax.set_ylabel(f"w(r = {DISTANCES[j]:.0f} m) [µm]")
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("t [ms]")
    fig.suptitle(f"Lamb's problem, P = {LOAD / 1e3:.0f} kN ramped over "
                 f"{1e3 * results[0]['rise']:.0f} ms, downward positive")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--png", default="benchmarks/lamb_study.png")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    results = [run_case(name) for name in args.cases]
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh)
    plotted = [res for res in results if res["case"] in PLOTTED]
    if plotted:
        plot(plotted, args.png)


if __name__ == "__main__":
    main()
