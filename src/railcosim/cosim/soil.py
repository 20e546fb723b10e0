"""The 3D finite element soil as a co-simulation subsystem (paper §2.2, §4.2).

Receives the ballast forces at the footings and returns the footings' motion (outputs -q_k and
-q_k', downward positive; see :mod:`railcosim.model.soil.model` for the reduced equations).
"""
from __future__ import annotations

import numpy as np

from ..integrate.explicit import CentralDifference
from ..integrate.hht import HHTAlpha, factorize, sparse_backend
from ..model.soil.model import SoilModel, default_probes, soil_model
from ..model.soil.params import SoilParams
from .subsystem import Coordinate, Recording, StepReport, Subsystem, Variable


def static_response(model: SoilModel) -> np.ndarray:
    """S = (K_r + K_b,r)^-1 E [m/N] of ``model`` (column k: the static q under a unit force at
    footing k): one factorisation (freed after) and one solve with a column per footing; kept
    on the model with the factorisation's fill-reducing ordering, and stored with them in the
    on-disk cache."""
    if model.static is None:
        n, k = model.n_dofs, len(model.footing)
        E = np.zeros((n, k), order="F")
        E[model.footing, np.arange(k)] = 1.0
        solve = factorize(model.K, model.ordering)
        model.static = solve(E)
        model.ordering = getattr(solve, "ordering", None)
    return model.static


class SoilSubsystem(Subsystem):
    """Soil kernel loaded by the ballast forces of ``len(sleeper_x)`` sleepers.

    Parameters
    ----------
    params : SoilParams
    sleeper_x : array (n,)
        Sleeper positions along the track [m] (the hemisphere is centred at x = 0).
    probes : list of (name, x, y) or None
        Surface points [m] whose downward displacement :meth:`record` returns;
        None: :func:`default_probes`.
    method : "hht" or "explicit"
        HHT-alpha (alpha = -0.05, consistent mass) or central differences (lumped mass).
    dt : float or None
        Own step [s]; None: the macro step H (hht) or the stable step (explicit).  A step that
        does not divide H is reduced to H / ceil(H / dt).
    alpha : float
        HHT-alpha parameter (the paper's -0.05; 0 gives Newmark's average acceleration).
    snapshot_times, snapshots :
        At the first step reaching each time [s], ``snapshots.write(t, model, q)`` (e.g. a
        :class:`railcosim.io.vtu.SurfaceSeries`: VTU files and ``surface.pvd``).
    macro_step : float or None
        The run's (first) macro step H when known: the HHT matrix of its step is then
        factorised in a background thread from the first :meth:`initialize` on, overlapping
        the rest of the set-up (the static start, the other subsystems).
    """

    input_order = 2  # the ballast forces at every micro-step end: any polynomial

    def __init__(self, params: SoilParams, sleeper_x, probes=None, method: str = "hht",
                 dt: float | None = None, snapshot_times=(), snapshots=None,
                 name: str = "soil", model: SoilModel | None = None, alpha: float = -0.05,
                 macro_step: float | None = None):
        if method not in ("hht", "explicit"):
            raise ValueError(f"method must be 'hht' or 'explicit', got {method!r}")
        self.name, self.method, self.dt, self.alpha = name, method, dt, float(alpha)
        self.sleeper_x = np.asarray(sleeper_x, float)
        n = len(self.sleeper_x)
        self.inputs = {"ballast_force": n}
        self.outputs = {"footing_displacement": n, "footing_velocity": n}
        self.model = soil_model(params, self.sleeper_x) if model is None else model
        self.load_factor = params.load_factor
        probes = default_probes(self.sleeper_x) if probes is None else probes
        self.probe_names = [p[0] for p in probes]
        self._probe_xy = [p[1:] for p in probes]
        self._P = self.model.probe_matrix(np.array(self._probe_xy, float))
        self._integrators: dict[float, object] = {}
        self._state = np.zeros(1 + 4 * self.model.n_dofs)  # [t, q, q', q'', f]
        self._values, self._rates, self._second = np.zeros(n), np.zeros(n), np.zeros(n)
        self.snapshot_times = sorted(snapshot_times)
        self.snapshots = snapshots
        self._macro_step = macro_step if method == "hht" else None

    # -- integrators ---------------------------------------------------------------------
    def _integrator(self, dt: float | None, background: bool = False):
        key = None if dt is None else round(dt, 15)
        if key not in self._integrators:
            m = self.model
            beta = m.params.rayleigh_beta
            if self.method == "hht":
                integ = HHTAlpha(m.M, m.C, m.K, dt, alpha=self.alpha, rayleigh_beta=beta,
                                 name=self.name, limit=m.params.radius, ordering=m.ordering,
                                 background=background)
            else:
                integ = CentralDifference(m.m_lumped, m.C, m.K, dt, rayleigh_beta=beta,
                                          name=self.name, limit=m.params.radius)
            self._integrators[key] = integ
        return self._integrators[key]

    def _part(self, k: int) -> np.ndarray:
        """View of q (k = 0), q' (1), q'' (2) or f (3) in the state."""
        n = self.model.n_dofs
        return self._state[1 + k * n:1 + (k + 1) * n]

    def _load(self, forces: np.ndarray) -> np.ndarray:
        f = np.zeros(self.model.n_dofs)
        f[self.model.footing] = -self.load_factor * np.asarray(forces, float)
        return f

    # -- Subsystem interface ---------------------------------------------------------------
    def initialize(self, t0: float, inputs: dict[str, np.ndarray]) -> None:
        """Static equilibrium (K + K_b) q = f under the given ballast forces, zero velocity:
        q = S f_footing with the model's :func:`static_response` S (computed once, so the
        iterations of the co-simulation start cost a product each)."""
        self._values = np.asarray(inputs["ballast_force"], float).copy()
        self._rates, self._second = np.zeros_like(self._values), np.zeros_like(self._values)
        f = self._load(self._values)
        q = static_response(self.model) @ f[self.model.footing]
        zero = np.zeros_like(q)
        self._state = np.concatenate([[t0], q, zero, zero, f])
        if self._macro_step is not None:  # once: factorise while the set-up goes on
            H, self._macro_step = self._macro_step, None
            self._integrator(H / self._micro_steps(H), background=True)

    def set_inputs(self, values, rates=None, second=None) -> None:
        self._values = np.asarray(values["ballast_force"], float).copy()
        self._rates, self._second = (
            np.zeros_like(self._values) if not d else np.asarray(d["ballast_force"], float).copy()
            for d in (rates, second))

    def _micro_steps(self, H: float) -> int:
        """Number of own steps in a macro step H."""
        own = self.dt if self.dt is not None else (H if self.method == "hht"
                                                   else self._integrator(None).dt)
        return max(1, int(np.ceil(H / own - 1e-9)))

    def do_step(self, t: float, H: float) -> StepReport:
        n = self._micro_steps(H)
        integ = self._integrator(H / n)
        integ.restore(self._state)
        integ.t = t
        integ.set_load(self._load(self._values))
        for k in range(1, n + 1):
            s = k * H / n
            integ.step(self._load(self._values + s * (self._rates + s / 2 * self._second)))
            self._snapshot(integ)
        integ.t = t + H
        self._state = integ.state()
        return StepReport(micro_steps=n)

    def get_outputs(self) -> dict[str, np.ndarray]:
        i = self.model.footing
        return {"footing_displacement": -self._part(0)[i], "footing_velocity": -self._part(1)[i]}

    def recording(self) -> Recording:
        """``soil_displacement(probe)`` (m, down) at the surface probes, their coordinates
        ``probe_x``, ``probe_y`` (m, soil frame); the DOF count."""
        xy = np.array(self._probe_xy, float).reshape(-1, 2)
        return Recording(
            (Coordinate("probe", np.array(self.probe_names), "1", "soil surface point"),
             Coordinate("probe_x", xy[:, 0], "m", "probe position along the track, from the "
                        "middle of the rail", "probe"),
             Coordinate("probe_y", xy[:, 1], "m", "probe distance from the track axis",
                        "probe")),
            (Variable("soil_displacement", ("probe",), "m",
                      "vertical soil displacement at the probe points",
                      {"positive": "down", "coordinates": "probe_x probe_y"}),),
            attrs={"soil_dofs": self.model.n_dofs, "soil_linear_solver": sparse_backend()})

    def record(self) -> dict[str, np.ndarray]:
        return {"soil_displacement": -(self._P @ self._part(0))}

    def save_state(self) -> np.ndarray:
        """``[t, q, q', q'', f]`` and the held ballast forces, their rates and second
        derivatives."""
        return np.concatenate([self._state, self._values, self._rates, self._second])

    def dynamic_slice(self) -> slice:
        return slice(1, 1 + 3 * self.model.n_dofs)  # q, q', q'' after t

    def restore_state(self, state: np.ndarray) -> None:
        n, k = len(self._values), len(self._state)
        if np.shape(state) != (k + 3 * n,):
            raise ValueError(f"state of shape {np.shape(state)}, expected {(k + 3 * n,)}")
        state = np.array(state, dtype=float)
        self._state = state[:k]
        self._values, self._rates, self._second = np.split(state[k:], 3)
        # snapshots before the restored time are not written again (a resumed run)
        self.snapshot_times = [t for t in self.snapshot_times if t > state[0] + 1e-12]

    def energy(self) -> float:
        """Kinetic + strain energy 1/2 v^T M v + 1/2 x^T (K + K_b) x [J]."""
        x, v, m = self._part(0), self._part(1), self.model
        return 0.5 * (v @ (m.M @ v) + x @ (m.K @ x))

    # -- output ---------------------------------------------------------------------------
    def _snapshot(self, integ) -> None:
        t = integ.t
        while self.snapshots and self.snapshot_times and t >= self.snapshot_times[0] - 1e-12:
            self.snapshot_times.pop(0)
            self.snapshots.write(t, self.model, integ.x)
