"""Jacobi on the soft soil (issue 11, requirement 10): which choice gives the paper's Fig. 12a
oscillations?  One choice varied at a time from a cheap base (``paper/wheel_soft_*``, far field
2.5 m, about 38k DOFs, 0.2 s, H = 1e-3 s, micro-step 1e-6 s).

    python benchmarks/soft_soil_jacobi.py run NAME [NAME ...]   # variants, into --dir
    python benchmarks/soft_soil_jacobi.py table [--png docs/figures/soft_soil_jacobi.png]

Variants (``VARIANTS``): case overrides (feed-through, soil step, HHT alpha, explicit soil,
P2 elements), and three choices the case file does not offer, made here on the subsystems:

* ``start``: the soil is not settled at t = 0 (zero displacement; the track on its rigid-
  foundation statics), so the static ballast forces load it suddenly;
* ``fixed``: a reflecting boundary (no dashpots, the boundary springs 1e4 times stiffer);
* ``soil_X`` / ``XX``: the soil holds the ballast and receives the sleepers' motion (T-X: it
  returns the ballast force; X-X: it returns the footing motion, the track holds the ballast too).

Each run stores per macro step the soil displacement under sleeper 20, the wheel displacement
and the ballast force of sleeper 20 (``.npz``).  ``table`` compares each Jacobi run with the
Gauss-Seidel run of the same choice and the two-step run: max |difference| / reference peak, and
the oscillation: the part of (J - GS) above ``F_CUT`` (FFT), its amplitude and main frequency.
"""
from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from railcosim.cosim.master import OneWay
from railcosim.cosim.soil import SoilSubsystem
from railcosim.cosim.structural import StructuralSubsystem
from railcosim.errors import CoSimulationDiverged
from railcosim.integrate.hht import factorize
from railcosim.io.case import load_case, shipped_case
from railcosim.model.build import build_system
from railcosim.model.soil import soil_model
from railcosim.runs.cosim import make_master
from railcosim.runs.sides import build_sides, soil_subsystem, start_guess

BASE = ("foundation.target_frequency=3.4", "solver.t_end=0.2", "output.snapshot_times=[]",
        "foundation.snapshot_times=[]")
SLEEPER = 19  # sleeper 20: its ballast force (as held by the soil) and footing displacement
F_CUT = 80.0  # Hz: oscillation = content above this (the wheel passage is below)
LATE = 0.1  # s: the wheel has passed sleeper 20 (over it at about 0.06 s)

# name -> (case, overrides, modification); J and GS variants share the modification
CHOICES = {
    "base": ((), None),
    "held": (("cosim.feedthrough='held'",), None),
    "soil_dt": (("foundation.dt=1e-4",), None),
    "newmark": (("foundation.hht_alpha=0.0",), None),
    "alpha_max": (("foundation.hht_alpha=-0.3333",), None),
    "explicit": (("foundation.method='explicit'",), None),
    "p2": (("foundation.element_order=2", "foundation.target_frequency=1.7"), None),
    "half_footing": (("foundation.footing_length=1.3",), None),
    "held_half_footing": (("cosim.feedthrough='held'", "foundation.footing_length=1.3"), None),
    "start": ((), "start"),
    "held_start": (("cosim.feedthrough='held'",), "start"),
    "fixed": ((), "fixed"),
    "soil_X": ((), "T-X"),
    "XX": ((), "X-X"),
}
OWN_SOIL = {"p2", "fixed", "half_footing", "held_half_footing"}  # not the two-step run's soil
VARIANTS = {f"{c}_{s}": (f"paper/wheel_soft_{s}.toml", o, m)
            for c, (o, m) in CHOICES.items() for s in ("J", "GS")}
VARIANTS["two_step"] = ("paper/wheel_soft_two_step.toml", (), None)


class BallastSoil(SoilSubsystem):
    """The soil holding the ballast springs (role X at the ballast cut): it receives the
    sleepers' displacement and velocity ``x_a, v_a`` (down) and loads each footing by
    ``F = k (x_a - x_b) + d (v_a - v_b)``, ``x_b = -q_k``: ``k`` and ``d`` join ``K`` and ``C``
    at the footing DOFs (``C`` less the Rayleigh part ``beta k`` the integrator adds),
    ``-lf (k x_a + d v_a)`` is the load.  Returns ``F`` (``partner="T"``) or the footing motion
    (``"X"``)."""

    def __init__(self, case, partner: str):
        base = soil_subsystem(case).sub
        m, n, lf = base.model, case.track.n_sleepers, base.load_factor
        k, d = case.track.ballast_stiffness, case.track.ballast_damping
        diag = sp.csr_matrix((np.ones(n), (m.footing, m.footing)), shape=m.K.shape)
        beta = m.params.rayleigh_beta  # the integrators damp with C + beta K: not the ballast
        model = dataclasses.replace(m, K=(m.K + lf * k * diag).tocsr(),
                                    C=(m.C + lf * (d - beta * k) * diag).tocsr())
        probes = [(p, *xy) for p, xy in zip(base.probe_names, base._probe_xy, strict=True)]
        super().__init__(m.params, base.sleeper_x, probes, method=base.method, dt=base.dt,
                         model=model, alpha=base.alpha)
        self.k, self.d, self.n, self.partner = k, d, n, partner
        self.inputs = {"ballast.a.x": n, "ballast.a.v": n}
        self.outputs = ({"ballast.force": n} if partner == "T"
                        else {"ballast.b.x": n, "ballast.b.v": n})
        self.feedthrough = ("ballast.force",) if partner == "T" else ()

    def _load(self, xv: np.ndarray) -> np.ndarray:
        f = np.zeros(self.model.n_dofs)
        f[self.model.footing] = -self.load_factor * (self.k * xv[:self.n] + self.d * xv[self.n:])
        return f

    def initialize(self, t0, inputs) -> None:
        self.set_inputs(inputs)
        if self._static_solve is None:
            self._static_solve = factorize(self.model.K)  # K + K_b + lf k at the footings
        q = self._static_solve(self._load(self._values))
        zero = np.zeros_like(q)
        self._state = np.concatenate([[t0], q, zero, zero, self._load(self._values)])

    def set_inputs(self, values, rates=None) -> None:
        self._values = np.concatenate([values["ballast.a.x"], values["ballast.a.v"]])
        self._rates = (np.zeros(2 * self.n) if not rates
                       else np.concatenate([rates["ballast.a.x"], rates["ballast.a.v"]]))

    def get_outputs(self):
        i = self.model.footing
        xb, vb = -self._part(0)[i], -self._part(1)[i]
        if self.partner == "X":
            return {"ballast.b.x": xb, "ballast.b.v": vb}
        xa, va = self._values[:self.n], self._values[self.n:]
        return {"ballast.force": self.k * (xa - xb) + self.d * (va - vb)}


def _ballast_sides(case, role: str, base):
    """Track (ballast role ``role``) and :class:`BallastSoil`, started from the static state of
    the X-T co-simulation ``base`` (the track floats on force inputs: no statics of its own)."""
    track = StructuralSubsystem("upper", build_system(case, foundation="soil"),
                                ("vehicle", "rail", "sleepers"), "ballast", role, "X",
                                **case.integrator_options(case.cosim.upper))
    soil = BallastSoil(case, role)
    master = make_master(case, [track, soil])
    up, low = base.subs
    x_b = base.coupling_values()["ballast.b.x"]
    f = base.coupling_values()["ballast.force"]
    x_a = x_b + f / case.track.ballast_stiffness  # the sleepers at rest: F = k (x_a - x_b)
    values = {"ballast.force": f, "ballast.a.x": x_a, "ballast.a.v": np.zeros_like(f),
              "ballast.b.x": x_b, "ballast.b.v": np.zeros_like(f)}
    for e in master.layout.entries:
        master.u[e.slice] = values[e.name]
    master.predictor.reset(0.0, master.u)
    track.start_from(0.0, master.u_views[0], up.integ.x.copy())
    soil.set_inputs(master.u_views[1])
    soil._state = low.sub._state.copy()
    return master


def _master(case, mod):
    """The started master of ``case`` with the modification ``mod``."""
    upper, lower = build_sides(case)
    if mod == "fixed":
        s = lower.sub
        p = dataclasses.replace(s.model.params, boundary_spring_normal=2e4,
                                boundary_spring_tangential=1e4)
        m = soil_model(p, s.sleeper_x)  # the same mesh, the boundary springs reassembled
        s.model = dataclasses.replace(m, C=sp.csr_matrix(m.C.shape))
        s._integrators.clear()
    guess = start_guess(case)
    master = OneWay([upper, lower]) if case.solver.method == "two_step" else \
        make_master(case, [upper, lower])
    master.initialize(0.0, guess)
    if mod in ("T-X", "X-X"):
        return _ballast_sides(case, "T" if mod == "T-X" else "X", master)
    if mod == "start":  # the soil unsettled: at rest, undeformed; the track on rigid ground
        for e in master.layout.entries:
            master.u[e.slice] = guess[e.dst][e.name]
        master.predictor.reset(0.0, master.u)
        upper.initialize(0.0, master.u_views[0])
        lower.set_inputs(master.u_views[1])
        lower.sub._state[1:] = 0.0
    return master


def run(name: str, out: Path, extra: tuple[str, ...] = ()) -> Path:
    case_name, overrides, mod = VARIANTS[name]
    case = load_case(shipped_case(case_name), list(BASE + overrides + extra))
    t0 = time.perf_counter()
    master = _master(case, mod)
    track, soil = master.subs
    soil_sub = getattr(soil, "sub", soil)
    H, steps = case.cosim.macro_step, round(case.solver.t_end / case.cosim.macro_step)
    rows, diverged = [], ""
    for _ in range(steps):
        try:
            master.step(H)
        except CoSimulationDiverged as exc:
            diverged = str(exc)
            break
        rec = track.record()
        u = master.coupling_values()
        i = SLEEPER
        rows.append((master.t, float(soil_sub.record()["soil_displacement"][0]),
                     float(rec["wheel_displacement"][0]),
                     float(u["ballast.force"][i]) if "ballast.force" in u else np.nan,
                     float(-soil_sub._part(0)[soil_sub.model.footing[i]])))
    t, soil_x, wheel, force, footing = np.array(rows).T
    path = out / f"{name}.npz"
    np.savez(path, t=t, soil=soil_x, wheel=wheel, force=force, footing=footing,
             seconds=time.perf_counter() - t0, dofs=soil_sub.model.n_dofs, diverged=diverged)
    print(f"{name}: {time.perf_counter() - t0:.1f} s, {soil_sub.model.n_dofs} soil DOFs, "
          f"peak soil {np.max(soil_x) * 1e6:.1f} um {diverged}")
    return path


def oscillation(t: np.ndarray, y: np.ndarray, after: float = 0.0) -> tuple[float, float]:
    """Largest amplitude [unit of y] and main frequency [Hz] of ``y`` above ``F_CUT`` from
    ``after`` [s] on: the residual of a zero-phase 4th-order Butterworth low-pass
    (``filtfilt``)."""
    from scipy.signal import butter, filtfilt
    fs = 1.0 / (t[1] - t[0])
    part = (y - filtfilt(*butter(4, F_CUT / (fs / 2)), y, padtype="odd"))[t > after]
    if part.size < 8:
        return float("nan"), float("nan")
    spec = np.abs(np.fft.rfft(part * np.hanning(len(part))))
    f = np.fft.rfftfreq(len(part), 1.0 / fs)
    return float(np.max(np.abs(part))), float(f[np.argmax(spec)])


def _gs(choice: str, data: dict) -> str:
    """The Gauss-Seidel run of ``choice`` (feed-through does not matter for Gauss-Seidel),
    else of the base."""
    for name in (choice, choice.removeprefix("held_").removeprefix("held") or "base"):
        if f"{name}_GS" in data:
            return f"{name}_GS"
    return "base_GS"


def _clip(a, ref: np.ndarray) -> None:
    """y-limits: the reference's range with a margin (a diverging curve leaves the panel)."""
    lo, hi = float(np.min(ref)), float(np.max(ref))
    pad = 0.6 * (hi - lo)
    a.set_ylim(lo - pad, hi + pad)


def table(out: Path, png: Path | None) -> None:
    data = {p.stem: dict(np.load(p)) for p in sorted(out.glob("*.npz"))}
    ts = data.get("two_step")
    print("| choice | J − GS max / GS peak | J − TS / TS peak | GS − TS / TS peak | soil above "
          f"{F_CUT:g} Hz, J / GS (µm) | ballast force 20 above {F_CUT:g} Hz after t = {LATE:g} s: "
          "J (kN, main frequency) / GS (kN) | run J / GS (s) |")
    print("|---|---|---|---|---|---|---|")
    for c in CHOICES:
        j, g = data.get(f"{c}_J"), data.get(_gs(c, data))
        if j is None or g is None:
            continue
        n = min(len(j["soil"]), len(g["soil"]))
        rel = np.max(np.abs(j["soil"][:n] - g["soil"][:n])) / np.max(np.abs(g["soil"]))
        soil = [f"{oscillation(r['t'], r['soil'])[0] * 1e6:.1f}" for r in (j, g)]
        late = [oscillation(r["t"], r["force"], LATE) if np.all(np.isfinite(r.get("force", [])))
                and "force" in r else None for r in (j, g)]
        force = (f"{late[0][0] / 1e3:.3g} ({late[0][1]:.0f} Hz)" if late[0] else "–") + \
            " / " + (f"{late[1][0] / 1e3:.2g}" if late[1] else "–")
        tsj = tsg = "–"
        if ts is not None and c not in OWN_SOIL:
            peak = np.max(np.abs(ts["soil"]))
            tsj = f"{np.max(np.abs(j['soil'][:n] - ts['soil'][:n])) / peak:.3f}"
            tsg = f"{np.max(np.abs(g['soil'][:n] - ts['soil'][:n])) / peak:.3f}"
        label = f"{c} (GS: {_gs(c, data)})"
        if str(j.get("diverged", "")):
            label += f", J diverged at {j['t'][-1] + 1e-3:.3f} s"
        print(f"| {label} | {rel:.3f} | {tsj} | {tsg} | {' / '.join(soil)} | {force} | "
              f"{j['seconds']:.0f} / {g['seconds']:.0f} |")
    if png:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        shown = [c for c in CHOICES if f"{c}_J" in data]
        cols = 3
        rows = -(-(len(shown) + 1) // cols)
        fig, ax = plt.subplots(rows, cols, figsize=(13, 2.8 * rows), sharex=True, squeeze=False)
        for a, c in zip(ax.ravel(), shown, strict=False):
            g = data[_gs(c, data)]
            a.plot(data[f"{c}_J"]["t"], data[f"{c}_J"]["soil"] * 1e6, label="J")
            a.plot(g["t"], g["soil"] * 1e6, "--", label="GS")
            if ts is not None and c not in OWN_SOIL:
                a.plot(ts["t"], ts["soil"] * 1e6, ":", color="k", label="TS")
            _clip(a, g["soil"] * 1e6)
            a.set_title(c + (" (J diverged)" if str(data[f"{c}_J"].get("diverged", "")) else ""))
            a.invert_yaxis()
        a = ax.ravel()[len(shown)]  # the ballast force on the half footing
        for name, style in (("half_footing_J", "-"), ("held_half_footing_J", "-"),
                            ("half_footing_GS", "--")):
            if name in data and "force" in data[name]:
                a.plot(data[name]["t"], data[name]["force"] / 1e3, style, label=name)
        if "half_footing_GS" in data:
            _clip(a, data["half_footing_GS"]["force"] / 1e3)
        a.set_title("ballast force of sleeper 20 (kN), half footing")
        a.legend(fontsize=7)
        for a in ax.ravel()[len(shown) + 1:]:
            a.axis("off")
        ax[0, 0].legend()
        for a in ax[-1]:
            a.set_xlabel("time (s)")
        for a in ax[:, 0]:
            a.set_ylabel("soil under sl. 20 (µm, + down)")
        fig.suptitle("Soft soil, H = 1e-3 s: Jacobi (J) and Gauss-Seidel (GS) per choice, "
                     "two-step (TS)")
        fig.tight_layout()
        fig.savefig(png, dpi=110)
        print(f"wrote {png}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("run", "table"))
    ap.add_argument("names", nargs="*")
    ap.add_argument("--dir", type=Path, default=Path("out/soft_soil_jacobi"))
    ap.add_argument("--png", type=Path)
    ap.add_argument("--set", action="append", default=[], help="extra case overrides")
    a = ap.parse_args()
    a.dir.mkdir(parents=True, exist_ok=True)
    if a.what == "run":
        for name in a.names:
            run(name, a.dir, tuple(a.set))
    else:
        table(a.dir, a.png)


if __name__ == "__main__":
    main()
