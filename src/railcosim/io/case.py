"""Case files: TOML, validated (pydantic) before any computation.

A case has the sections ``[vehicle]``, ``[motion]``, ``[track]`` (with ``[track.rail]``),
``[contact]``, ``[foundation]``, ``[solver]``, ``[output]`` and, for co-simulation,
``[cosim]`` (with ``[cosim.upper]`` / ``[cosim.lower]``).  Every field has SI units (see the
README's case-file reference).  Unknown keys, wrong types and values
out of range are errors; :func:`load_case` reports each as ``field: message``.

``--set KEY=VALUE`` overrides use dotted keys (``solver.dt=1e-5``, ``cosim.macro_step=1e-4``);
the value is read as a TOML value (number, boolean, string, array), else as a plain string.
"""
from __future__ import annotations

import difflib
import math
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

from pydantic import BaseModel, Field, ValidationError, field_validator, model_validator

from ..cosim.split import THREE
from ..errors import CaseError
from ..model.parameters import (
    ContactParams,
    HalfCarParams,
    Params,
    TrackParams,
    WheelParams,
)
from ..transport.security import check_address

PROBE_REACH = 0.95  # soil probes lie within this fraction of the kernel's radius
GB_PER_DOF = 25e-6  # peak memory of a soil run per DOF (benchmarks/soil_results.md: 22-29 kB)
MAX_STEPS = 10**9  # time steps of one integrator over the run (solver.t_end / step)
MAX_MACRO_STEPS = 10**7  # co-simulation macro steps (the driver lists them)
BUFFER_GB = 2.0  # memory of the rows buffered before writing (output.flush_rows)
ROW_EXTRA = 10  # values per buffered row besides the sleepers (vehicle, contacts, time)
MAX_REPR = 60  # characters of a rejected value shown in a message
EVERY = re.compile(r"every ([0-9]+)")  # output.sleepers = "every N"

Vehicle = Annotated[WheelParams | HalfCarParams, Field(discriminator="type")]
VEHICLES = {"wheel": WheelParams, "halfcar": HalfCarParams}
NUMBER_ERRORS = ("greater_than", "greater_than_equal", "less_than", "less_than_equal",
                 "finite_number", "int_type", "float_type", "int_from_float")


class Motion(Params):
    """Constant forward speed; the front wheel is at ``reference_position`` at
    ``reference_time``."""

    speed: float = Field(300 / 3.6, gt=0, le=400, description="forward speed [m/s]")
    reference_time: float = Field(0.2, ge=0, le=3600, description="time of the reference "
                                  "position [s]")
    reference_position: Annotated[float, Field(ge=0, le=1e6)] | Literal["middle"] = Field(
        "middle", description="front-wheel position at reference_time [m] or 'middle' of the rail")


class SoilProbe(Params):
    """A named point of the soil surface whose vertical displacement is recorded."""

    name: str = Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$", description="probe name")
    x: float = Field(ge=-1e6, le=1e6, description="along the track, from the start of the rail [m]")
    y: float = Field(0.0, ge=-1e6, le=1e6, description="lateral distance from the track axis [m]")


class Foundation(Params):
    """Rigid foundation (ballast to a fixed ground) or a 3D finite-element soil (paper §2.1).

    With ``type = "soil"`` the ballast of each sleeper rests on a rigid footing on a homogeneous
    elastic hemisphere with an absorbing boundary; ``soil`` picks a preset Young's modulus
    (soft 10 MPa, medium 155 MPa, stiff 750 MPa) that ``young_modulus`` overrides.
    """

    type: Literal["rigid", "soil"] = "rigid"
    soil: Literal["soft", "medium", "stiff"] = Field("medium", description="preset soil")
    young_modulus: float | None = Field(None, ge=1e5, le=1e12,
                                        description="E [Pa]; none: the preset's")
    poisson_ratio: float = Field(0.25, ge=0, lt=0.5, description="nu [-]")
    density: float = Field(1540.0, ge=10, le=1e5, description="rho [kg/m^3]")
    rayleigh_beta: float = Field(4e-4, ge=0, lt=1, description="C = beta K [s]")
    radius: float = Field(30.0, ge=1, le=1e4, description="radius of the hemispherical kernel [m]")
    target_frequency: float = Field(40.0, ge=0.1, le=1e4,
                                    description="highest frequency meshed [Hz]")
    elements_per_wavelength: float = Field(6.0, ge=1, le=100,
                                           description="per shear wavelength [-]")
    element_order: int = Field(1, ge=1, le=2, description="linear (1) or quadratic (2) tetrahedra")
    symmetry: bool = Field(True, description="half model, symmetry plane on the track axis")
    footing_length: float = Field(2.6, ge=0.01, le=10,
                                  description="sleeper length across the track [m]")
    footing_width: float = Field(0.25, ge=0.01, le=10,
                                 description="sleeper width along the track [m]")
    method: Literal["hht", "explicit"] = Field("hht", description="soil time integration")
    hht_alpha: float = Field(-0.05, ge=-1 / 3, le=0, description="HHT alpha (0: Newmark) [-]")
    dt: float | None = Field(None, gt=0, le=1, description="soil step [s]; none: the macro step")
    snapshot_times: list[float] = Field([], description="surface VTU snapshots (ParaView) [s]")
    max_dofs: int = Field(800_000, ge=1, le=10**8,
                          description="largest soil mesh accepted (estimated "
                          "before meshing; about 25 kB of memory per DOF) [-]")
    probes: list[SoilProbe] | None = Field(
        None, description="recorded surface points; none: under sleeper 20 and 5, 10, 20 m "
        "beside it")

    def soil_params(self):
        """The :class:`~railcosim.model.soil.SoilParams` of this foundation."""
        from ..model.soil import SOIL_PRESETS
        base = SOIL_PRESETS[self.soil]
        return base.with_(
            young_modulus=self.young_modulus or base.young_modulus,
            poisson_ratio=self.poisson_ratio,
            density=self.density, rayleigh_beta=self.rayleigh_beta, radius=self.radius,
            target_frequency=self.target_frequency,
            elements_per_wavelength=self.elements_per_wavelength, element_order=self.element_order,
            symmetry=self.symmetry, footing_length=self.footing_length,
            footing_width=self.footing_width)


class Solver(Params):
    """Time integration (Newmark beta = 1/4, gamma = 1/2 for the vehicle/track)."""

    method: Literal["monolithic", "cosim", "two_step"] = "monolithic"
    t_end: float = Field(0.25, gt=0, le=3600, description="end time [s]")
    dt: float = Field(1e-6, gt=0, le=1, description="(maximal) time step [s]")
    adaptive: bool = Field(False, description="adaptive step (halve/grow, see README)")
    levels: int = Field(10, ge=1, le=30, description="adaptive: step sizes dt/2^k, k < levels")
    atol: float = Field(1e-9, gt=0, le=1, description="adaptive: absolute local error [m]")
    rtol: float = Field(1e-5, ge=0, le=1, description="adaptive: relative local error [-]")
    force_limit_factor: float = Field(
        50.0, gt=1, le=1e6,
        description="a contact force above factor x static load is divergence [-]")
    two_step_foundation: Literal["rigid", "equivalent"] = Field(
        "rigid", description="two-step model: step 1 on the rigid ground, or on footings with "
        "spring-dashpots identified from the FE soil (its static settlement)")


class Output(Params):
    """What is recorded: time series every ``dt``, rail deflection at ``snapshot_times``."""

    sleepers: Literal["all"] | str | list[int] = Field(
        "every 20", description="sleepers whose motion is recorded: 'all', 'every N' (the "
        "middle sleeper and every N-th from it; the snapshots hold every sleeper) or a list of "
        "indices")
    velocities: bool = Field(False, description="also record wheel, vehicle and sleeper "
                             "velocities")
    accelerations: bool = Field(False, description="also record their accelerations")
    element_forces: bool = Field(False, description="also record the railpad and ballast "
                                 "forces (railpad_force, ballast_force)")
    coupling: bool = Field(True, description="co-simulation: record the coupling variables "
                           "(coupling_*) at every row")
    significant_digits: int | None = Field(
        None, ge=3, le=15, description="float results rounded to this many significant digits "
        "before compression, for smaller files (8: the default case's 1.3 MB become 0.59 MB); "
        "none: lossless")

    dt: float = Field(1e-5, gt=0, le=3600, description="recording interval [s] (at least one step)")
    snapshot_times: list[float] = Field([0.2], description="times of the rail snapshots [s]")
    flush_rows: int = Field(2000, ge=1, le=10**6,
                            description="rows buffered before writing to disk")
    checkpoint_interval: float = Field(
        60.0, ge=0, le=86400, description="co-simulation: wall-clock seconds between "
        "checkpoints for --resume (0: none)")

    def sleeper_indices(self, n_sleepers: int) -> list[int] | None:
        """The recorded sleepers of a track of ``n_sleepers`` (None: all; [] if ``sleepers``
        is not a valid choice); "every N": the middle one, ``(n_sleepers - 1) // 2``, and every
        N-th from it."""
        if self.sleepers == "all":
            return None
        if isinstance(self.sleepers, list):
            return self.sleepers
        every = EVERY.fullmatch(self.sleepers)
        if not every or not int(every[1]):
            return []
        step = int(every[1])
        return list(range((n_sleepers - 1) // 2 % step, n_sleepers, step))


class SubsystemSolver(Params):
    """Micro-integration of one co-simulated subsystem."""

    dt_max: float | None = Field(None, gt=0, le=1,
                                 description="maximal micro-step [s]; none: solver.dt")
    adaptive: bool | None = Field(None, description="adaptive micro-step; none: solver.adaptive")
    address: str | None = Field(None, description="served by `railcosim serve` at tcp://HOST:PORT "
                                "or ipc://PATH; none: in this process")
    fmu: str | None = Field(None, description="an FMI 2.0 co-simulation FMU as this side (path; "
                            "relative to the case file); none: railcosim's own subsystem")
    fmu_map: dict[str, str] = Field(default_factory=dict, description="FMU variable -> coupling "
                                    "variable (`F = \"contact.force[1]\"`, `contact_force = "
                                    "\"contact.force\"`); empty: railcosim's names "
                                    "(`contact_force[1]`)")

    @field_validator("address")
    @classmethod
    def _address(cls, v):
        return None if v is None else check_address(v)


class Iterations(Params):
    """Coupling iterations per macro step (restored and repeated to the fixed point)."""

    max: int = Field(1, ge=1, le=1000, description="passes per macro step (1: explicit)")
    tolerance: float = Field(1e-8, gt=0, lt=1, description="relative residual of the coupling "
                             "variables, per named array [-]")
    acceleration: Literal["constant", "aitken", "iqn-ils"] = "iqn-ils"
    relaxation: float = Field(0.5, gt=0, le=1, description="(initial) relaxation factor [-]")
    reuse: int = Field(8, ge=0, le=100, description="iqn-ils: past macro steps reused")


class Cosim(Params):
    """Applied-force co-simulation (paper §3)."""

    split: Literal["wheel_rail", "rail_sleeper", "sleeper_soil", "wheel_rail+sleeper_soil"] = Field(
        "wheel_rail", description="the cut element group(s); 'wheel_rail+sleeper_soil': vehicle "
        "| track | soil, the contact (cosim.coupling) and the ballast (X-T) cut together")
    coupling: Literal["X-X", "X-T", "T-X"] = Field(
        "X-T", description="what the upper / lower subsystem receives: X kinematics, T force")
    scheme: Literal["jacobi", "gauss_seidel"] = "jacobi"
    first: Literal["upper", "lower"] = Field("upper", description="Gauss-Seidel: which goes first")
    macro_step: float = Field(1e-4, gt=0, le=1, description="macro (exchange) step H [s]")
    feedthrough: Literal["held", "exchange"] = Field(
        "exchange", description="X-T: force evaluated with the kinematics held over the last "
        "macro step ('held') or with the partner's kinematics at the exchange time ('exchange')")
    extrapolation: Literal[0, 1, 2] = Field(0, description="order of the inputs' prediction "
                                            "over the macro step (Jacobi, GS's first)")
    interpolation: Literal[0, 1, 2] = Field(
        0, description="Gauss-Seidel: the second's inputs held at t + H (0), linear over "
        "[t, t + H] (1) or quadratic through the previous exchange too (2)")
    iterations: Iterations = Field(default_factory=Iterations)
    adaptive: bool = Field(False, description="adaptive macro step from macro_step on, in "
                           "ticks of H_min")
    rtol: float = Field(1e-3, gt=0, lt=1, description="adaptive: relative local error of the "
                        "coupling values [-]")
    atol: float = Field(1e-9, ge=0, le=1e6, description="adaptive: absolute error floor, in each "
                        "coupling array's units (m, m/s, N)")
    H_min: float = Field(1e-6, gt=0, le=1,
                         description="adaptive: smallest macro step, the tick [s]")
    H_max: float = Field(1e-3, gt=0, le=1, description="adaptive: largest macro step [s]")
    upper: SubsystemSolver = Field(default_factory=SubsystemSolver)
    lower: SubsystemSolver = Field(default_factory=SubsystemSolver)
    check_stability: bool = Field(True, description="warn before a run that the stability "
                                  "map calls unstable at macro_step (rigid foundation, fixed H)")
    processes: bool = Field(False, description="both sides in local worker processes (ipc)")
    timeout: float = Field(60.0, gt=0, le=86400, description="a silent side is dead after this [s]")
    server_key: str | None = Field(None, description="CURVE: the servers' public .key file")
    client_key: str | None = Field(None, description="CURVE: this master's .key_secret file")

    @model_validator(mode="after")
    def _transport(self) -> "Cosim":
        if self.processes and (self.upper.address or self.lower.address):
            raise ValueError("cosim.processes: local worker processes and a side's address "
                             "exclude each other")
        if (self.server_key is None) != (self.client_key is None):
            raise ValueError("cosim.server_key, cosim.client_key: CURVE needs both")
        for name in ("server_key", "client_key"):
            if getattr(self, name) is not None and not Path(getattr(self, name)).is_file():
                raise ValueError(f"cosim.{name}: no file {getattr(self, name)}")
        return self

    @property
    def in_process(self) -> bool:
        """Railcosim's own subsystems in this process (no worker, server or FMU side)."""
        return not (self.processes or any(getattr(self, k).address or getattr(self, k).fmu
                                          for k in ("upper", "lower")))

    @model_validator(mode="after")
    def _interpolated_by_gauss_seidel(self) -> "Cosim":
        if self.interpolation and self.scheme == "jacobi":
            raise ValueError("cosim.interpolation: Gauss-Seidel only (its later subsystems' "
                             "inputs); 0 under cosim.scheme = 'jacobi', where "
                             "cosim.extrapolation predicts every input")
        return self

    @model_validator(mode="after")
    def _second_order_inputs(self) -> "Cosim":
        if self.interpolation == 2 and self.scheme == "gauss_seidel" and not self.in_process:
            raise ValueError("cosim.interpolation: 2 passes second derivatives, which only "
                             "railcosim's in-process subsystems take (allowed: 0 or 1 with "
                             "cosim.processes, a side's address or fmu)")
        return self

    @model_validator(mode="after")
    def _adaptive_range(self) -> "Cosim":
        if self.H_min > self.H_max:
            raise ValueError(f"cosim.H_min, cosim.H_max: H_min = {self.H_min:g} s is larger than "
                             f"H_max = {self.H_max:g} s (allowed: 0 < cosim.H_min <= cosim.H_max)")
        if self.adaptive and not self.H_min <= self.macro_step <= self.H_max:
            raise ValueError(f"cosim.macro_step: {self.macro_step:g} s outside [cosim.H_min, "
                             f"cosim.H_max] = [{self.H_min:g}, {self.H_max:g}] s (adaptive)")
        return self


class Case(Params):
    title: str = ""
    vehicle: Vehicle = Field(default_factory=WheelParams)
    motion: Motion = Field(default_factory=Motion)
    track: TrackParams = Field(default_factory=TrackParams)
    contact: ContactParams = Field(default_factory=ContactParams)
    foundation: Foundation = Field(default_factory=Foundation)
    solver: Solver = Field(default_factory=Solver)
    output: Output = Field(default_factory=Output)
    cosim: Cosim = Field(default_factory=Cosim)

    @property
    def x_front_at_zero(self) -> float:
        """Front-wheel position at t = 0 (m)."""
        ref = self.motion.reference_position
        x_ref = self.track.length / 2 if ref == "middle" else float(ref)
        return x_ref - self.motion.speed * self.motion.reference_time

    @property
    def static_wheel_load(self) -> float:
        """Static load of one wheel on the rail (N)."""
        return self.vehicle.static_wheel_load

    def integrator_options(self, sub: "SubsystemSolver | None" = None) -> dict:
        """Keyword arguments of :class:`~railcosim.integrate.newmark.Newmark` for the whole
        system (``sub=None``) or a co-simulated subsystem (its ``dt_max``/``adaptive``)."""
        s = self.solver
        dt = (sub.dt_max if sub and sub.dt_max else None) or s.dt
        adaptive = s.adaptive if sub is None or sub.adaptive is None else sub.adaptive
        return dict(dt_max=dt, adaptive=adaptive, levels=s.levels, atol=s.atol, rtol=s.rtol,
                    force_limit=s.force_limit_factor * self.static_wheel_load)

    def recording_options(self) -> dict:
        """Keyword arguments of :class:`~railcosim.cosim.structural.StructureRecording`."""
        o = self.output
        return {"sleepers": o.sleeper_indices(self.track.n_sleepers),
                "velocities": o.velocities, "accelerations": o.accelerations,
                "element_forces": o.element_forces}

    @property
    def wheelbase(self) -> float:
        return self.vehicle.axle_spacing if isinstance(self.vehicle, HalfCarParams) else 0.0

    def adaptive_note(self) -> str | None:
        """The warning of an adaptive macro step that ``output.dt`` caps below ``H_max``."""
        c, dt = self.cosim, self.output.dt
        if self.solver.method != "cosim" or not c.adaptive or c.H_max <= dt * (1 + 1e-9):
            return None
        return (f"adaptive macro steps end on output times: H <= output.dt = {dt:g} s; raise "
                f"output.dt to let H reach cosim.H_max = {c.H_max:g} s")

    def unused_note(self) -> str | None:
        """The warning of fields set in the case or by ``--set`` that the run does not use:
        ``[cosim]`` of a monolithic run, the iterations' settings of an explicit coupling
        (``cosim.iterations.max = 1``)."""
        c = self.cosim
        if self.solver.method == "monolithic" and c.model_fields_set:
            names = ", ".join(f"cosim.{k}" for k in sorted(c.model_fields_set))
            return f"{names} set, not used: solver.method = {self.solver.method!r}"
        extra = c.iterations.model_fields_set - {"max"}
        if self.solver.method == "cosim" and c.iterations.max == 1 and extra:
            names = ", ".join(f"cosim.iterations.{k}" for k in sorted(extra))
            return (f"{names} set, not used: cosim.iterations.max = 1 (explicit coupling; "
                    "raise it to iterate)")
        return None

    def soil_size(self) -> tuple[int, float]:
        """Estimated soil DOFs and memory [GB] (:func:`~railcosim.model.soil.estimated_dofs`)."""
        from ..model.soil import estimated_dofs
        n = estimated_dofs(self.foundation.soil_params(), self.track.centred_sleeper_x)
        return n, n * GB_PER_DOF

    def _size_errors(self) -> list[str]:
        f = self.foundation
        try:
            n, gb = self.soil_size()
        except ValueError:  # invalid soil parameters: reported by soil_params()
            return []
        if n <= f.max_dofs:
            return []
        return [f"foundation: the soil mesh would have about {n:,} DOFs (estimate) and need about "
                f"{gb:.0f} GB, more than foundation.max_dofs = {f.max_dofs:,}; lower "
                f"foundation.target_frequency ({f.target_frequency:g} Hz) or "
                f"foundation.elements_per_wavelength ({f.elements_per_wavelength:g}), or raise "
                "foundation.max_dofs"]

    def soil_probes(self) -> list[tuple[str, float, float]]:
        """Recorded soil points ``(name, x, y)`` [m] in the soil's frame (centred on the track):
        ``foundation.probes`` (x along the rail), by default those of
        :func:`~railcosim.model.soil.default_probes` within ``PROBE_REACH`` of the radius."""
        f, half = self.foundation, self.track.length / 2
        if f.probes is not None:
            return [(p.name, p.x - half, p.y) for p in f.probes]
        from ..model.soil import default_probes
        return [p for p in default_probes(self.track.centred_sleeper_x)
                if math.hypot(p[1], p[2]) < PROBE_REACH * f.radius]

    def _probe_errors(self) -> list[str]:
        """Probe names unique, points within ``PROBE_REACH`` of the soil kernel's radius."""
        probes, errors = self.foundation.probes or [], []
        names = [p.name for p in probes]
        if len(set(names)) < len(names):
            errors.append(f"foundation.probes: names must be unique, got {names}")
        reach = PROBE_REACH * self.foundation.radius
        for k, (p, (_, x, y)) in enumerate(zip(probes, self.soil_probes(), strict=False)):
            r = math.hypot(x, y)
            if not r < reach:
                errors.append(f"foundation.probes.{k}: '{p.name}' at (x, y) = ({p.x:g}, {p.y:g}) m "
                              f"is {r:.3g} m from the kernel's centre (x = {p.x - x:g} m); "
                              f"allowed: < {PROBE_REACH} foundation.radius = {reach:.3g} m")
        return errors

    def _step_errors(self) -> list[str]:
        """At most ``MAX_STEPS`` steps of each integrator and ``MAX_MACRO_STEPS`` macro steps."""
        s, c, f = self.solver, self.cosim, self.foundation
        steps = {"solver.dt": (s.dt, MAX_STEPS)}
        if s.method != "monolithic":
            steps["cosim.macro_step"] = (c.macro_step, MAX_MACRO_STEPS)
            steps.update({f"cosim.{k}.dt_max": (sub.dt_max, MAX_STEPS)
                          for k, sub in (("upper", c.upper), ("lower", c.lower)) if sub.dt_max})
            if f.type == "soil" and f.dt:
                steps["foundation.dt"] = (f.dt, MAX_STEPS)
        return [f"{k}: {h:g} s is too small: solver.t_end = {s.t_end:g} s would take more than "
                f"{most:.0e} steps (allowed: {k} >= {s.t_end / most:.3g} s)"
                for k, (h, most) in steps.items() if s.t_end / h > most]

    def _buffer_errors(self) -> list[str]:
        """Rows buffered before writing within ``BUFFER_GB`` of memory."""
        n, row = self.output.flush_rows, self.track.n_sleepers + ROW_EXTRA
        most = int(BUFFER_GB * 1e9 / (8 * row))
        if n <= most:
            return []
        return [f"output.flush_rows: {n:,} rows of about {row:,} values would buffer "
                f"{n * row * 8e-9:.3g} GB (allowed: <= {most:,} rows, {BUFFER_GB:g} GB, with "
                f"track.n_sleepers = {self.track.n_sleepers:,})"]

    def _time_errors(self) -> list[str]:
        """Time steps no longer than the run, snapshot times within it."""
        s, errors = self.solver, []
        for name, dt in (("solver.dt", s.dt), ("output.dt", self.output.dt)):
            if dt > s.t_end:
                errors.append(f"{name}: {dt:g} s is larger than solver.t_end = {s.t_end:g} s "
                              f"(allowed: 0 < {name} <= t_end)")
        if s.method == "cosim" and self.cosim.macro_step > s.t_end:
            errors.append(f"cosim.macro_step: {self.cosim.macro_step:g} s is larger than "
                          f"solver.t_end = {s.t_end:g} s (allowed: 0 < cosim.macro_step <= "
                          "t_end)")
        for name in ("output.snapshot_times", "foundation.snapshot_times"):
            section, key = name.split(".")
            errors += [f"{name}: {t:g} s outside [0, solver.t_end = {s.t_end:g}] s"
                       for t in getattr(getattr(self, section), key) if not 0 <= t <= s.t_end]
        return errors + self._step_errors() + self._tick_errors()

    def _tick_errors(self) -> list[str]:
        """Adaptive macro step: the tick ``cosim.H_min`` a multiple of every micro-step (each
        subsystem's ``dt_max`` or ``solver.dt``, the soil's ``foundation.dt``, which must be
        set: with none the soil's step is H, set up anew for each H); ``output.dt``,
        ``solver.t_end`` and the snapshot times multiples of the tick."""
        c, s = self.cosim, self.solver
        if s.method != "cosim" or not c.adaptive:
            return []
        micro = {f"cosim.{k}.dt_max" if sub.dt_max else "solver.dt": sub.dt_max or s.dt
                 for k, sub in (("upper", c.upper), ("lower", c.lower))}
        errors = []
        if self.foundation.type == "soil" and self.foundation.dt:
            micro["foundation.dt"] = self.foundation.dt
        elif self.foundation.type == "soil":  # the soil's step would be each new H
            errors.append("foundation.dt: none (the macro step) with cosim.adaptive would set "
                          "the soil integrator up again for every new H (allowed: a soil step "
                          "[s] that cosim.H_min is a multiple of)")
        errors += [f"cosim.H_min: the tick {c.H_min:g} s is not a multiple of {k} = {dt:g} s "
                  f"(allowed: an integer multiple of every micro-step: {', '.join(micro)})"
                  for k, dt in micro.items() if not is_multiple(c.H_min, dt)]
        times = {"output.dt": (self.output.dt, 1), "solver.t_end": (s.t_end, 1)}
        times.update({f"output.snapshot_times.{i}": (t, 0)
                      for i, t in enumerate(self.output.snapshot_times)})
        return errors + [f"{k}: {t:g} s is not a multiple of the tick cosim.H_min = {c.H_min:g} s "
                         f"(allowed: {k} = n cosim.H_min, n = {n}, {n + 1}, ...; or another "
                         "cosim.H_min)" for k, (t, n) in times.items()
                         if not is_multiple(t, c.H_min, zero=not n)]

    def _soil_errors(self) -> list[str]:
        """The soil run's own checks: its parameters, the footings inside the kernel, the
        probes and the mesh size."""
        errors = []
        if self.solver.method == "monolithic":
            errors.append("solver.method: 'monolithic' is available on the rigid foundation "
                          "(foundation.type = 'rigid'); use 'cosim' or 'two_step'")
        try:
            self.foundation.soil_params().check_sleepers(self.track.centred_sleeper_x)
        except ValueError as exc:  # messages name a SoilParams field, a foundation key here
            errors.append(f"foundation.{str(exc).removeprefix('SoilParams.')}")
        return errors + self._probe_errors() + self._size_errors()

    @model_validator(mode="after")
    def _consistent(self) -> "Case":
        errors = self._time_errors() + self._buffer_errors()
        s = self.solver
        n_sl = self.track.n_sleepers
        chosen = self.output.sleeper_indices(n_sl)
        if chosen is not None and (not chosen or len(set(chosen)) < len(chosen)
                                   or not all(0 <= i < n_sl for i in chosen)):
            errors.append(f"output.sleepers: {self.output.sleepers!r} (allowed: 'all', 'every N' "
                          f"with N >= 1: the middle sleeper {(n_sl - 1) // 2} and every N-th "
                          f"from it, or distinct indices 0 .. {n_sl - 1} = "
                          "track.n_sleepers - 1)")
        x0 = self.x_front_at_zero
        x_end = x0 + self.motion.speed * s.t_end
        L = self.track.length
        if x0 - self.wheelbase < 0 or x_end > L:
            errors.append(
                f"motion: the vehicle runs from x = {x0 - self.wheelbase:.3f} m to "
                f"{x_end:.3f} m but the rail spans [0, {L:.3f}] m (allowed: the whole run on "
                f"the rail; lengthen track.n_sleepers, or change motion.reference_* or "
                f"solver.t_end)")
        if s.method == "cosim":
            c = self.cosim
            if c.split == "sleeper_soil" and c.coupling != "X-T":
                errors.append("cosim.coupling: the soil receives the ballast forces: 'X-T' "
                              "(allowed with split 'sleeper_soil')")
            soil_split = c.split in ("sleeper_soil", THREE)
            if soil_split and self.foundation.type != "soil":
                errors.append(f"cosim.split: '{c.split}' needs foundation.type = 'soil'")
            if not soil_split and self.foundation.type == "soil":
                errors.append("cosim.split: with a soil foundation the split is 'sleeper_soil' "
                              f"or '{THREE}'")
            if c.split == THREE and c.coupling == "T-X":
                errors.append(f"cosim.coupling: with split '{THREE}' the vehicle receives the "
                              "rail's motion, its static start needs it (allowed: 'X-T', 'X-X')")
            if c.split == THREE and not c.in_process:
                errors.append(f"cosim.split: '{THREE}' runs its three subsystems in this "
                              "process (allowed: no cosim.processes, side address or fmu)")
        if self.foundation.type == "soil":
            errors += self._soil_errors()
        elif s.method == "two_step":
            errors.append("solver.method: 'two_step' needs foundation.type = 'soil'")
        if errors:
            raise ValueError("\n".join(errors))
        return self


def printable(text: str) -> str:
    """``text`` with control characters (escape sequences, line breaks) shown escaped,
    repr-style (``\\x1b``), so that a message cannot act on the terminal."""
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in text)


def _short_repr(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= MAX_REPR else text[:MAX_REPR - 5] + "[...]"


def _set_path(data: dict, dotted: str, value: Any) -> None:
    keys = dotted.split(".")
    node = data
    for k in keys[:-1]:
        node = node.setdefault(k, {})
        if not isinstance(node, dict):
            raise CaseError([printable(f"{dotted}: '{k}' is not a section")])
    node[keys[-1]] = value


def parse_value(text: str) -> Any:
    """A ``--set`` value: TOML syntax (``1e-5``, ``true``, ``[0.1, 0.2]``, ``"x"``) or a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    except RecursionError:  # arrays or tables nested thousands deep
        raise CaseError([f"--set value {printable(text[:MAX_REPR])}[...]: nested too deeply"]) \
            from None


def _model_in(annotation):
    """The pydantic model an annotation holds (``X``, ``X | None``, ``list[X]``), or None."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    return next((m for m in map(_model_in, get_args(annotation)) if m is not None), None)


def _did_you_mean(loc: tuple) -> str:
    """``"; did you mean 'x'?"`` for the unknown key at ``loc`` (a close known key), or ``""``."""
    model = Case
    for part in loc[:-1]:
        tags = {"wheel": WheelParams, "halfcar": HalfCarParams}
        if part in tags or isinstance(part, int):
            model = tags.get(part, model)
            continue
        field = model.model_fields.get(str(part)) if model is not None else None
        model = _model_in(field.annotation) if field is not None else None
    if model is None:
        return ""
    close = difflib.get_close_matches(str(loc[-1]), list(model.model_fields), n=1, cutoff=0.6)
    return f"; did you mean '{close[0]}'?" if close else ""


def _field(loc: tuple) -> tuple[str, Any] | None:
    """Name and pydantic ``FieldInfo`` of the case field at an error's ``loc``."""
    model, found = Case, None
    for part in loc:
        if part in VEHICLES:
            model = VEHICLES[part]
        elif isinstance(part, str) and model is not None and part in model.model_fields:
            found = part, model.model_fields[part]
            models = [t for t in _types(found[1].annotation) if isinstance(t, type)
                      and issubclass(t, BaseModel)]
            model = models[0] if len(models) == 1 else None
        elif model is not None and not isinstance(part, int):
            return None
    return found


def _types(annotation) -> list:
    """The types in an annotation (``X | None``, ``list[X]``, ``Annotated[X, ...]``)."""
    args = get_args(annotation)
    return [t for a in args for t in _types(a)] if args else [annotation]


def _union_bounds(annotation) -> list:
    """The bounds of the ``Annotated[float, Field(...)]`` in a union."""
    return [b for a in get_args(annotation) for m in getattr(a, "__metadata__", ())
            for b in getattr(m, "metadata", ())]


def _allowed(loc: tuple) -> str:
    """``lo <= name <= hi unit`` of a numeric case field, from its bounds and description."""
    field = _field(loc)
    if field is None:
        return ""
    name, info = field
    lo = hi = ""
    for m in info.metadata or _union_bounds(info.annotation):
        for attr, sym in (("gt", "<"), ("ge", "<=")):
            if getattr(m, attr, None) is not None:
                lo = f"{getattr(m, attr):g} {sym} "
        for attr, sym in (("lt", "<"), ("le", "<=")):
            if getattr(m, attr, None) is not None:
                hi = f" {sym} {getattr(m, attr):g}"
    units = re.findall(r"\[([^\]]+)\]", info.description or "")
    unit = f" {units[-1]}" if units and units[-1] != "-" else ""
    return f"{lo}{name}{hi}{unit}" if lo or hi else ""


def _format(err: dict) -> list[str]:
    """The lines of one pydantic error: ``field: message (allowed: ...); got value``; the
    case's own checks (``value_error``) give one line per problem."""
    tags = ("float", "literal[", "function-", "constrained-")  # union members, not fields
    loc = printable(".".join(str(p) for p in err["loc"]
                             if p not in VEHICLES and not str(p).startswith(tags)))
    if err["type"] == "value_error":
        lines = err["msg"].removeprefix("Value error, ").split("\n")
        return [printable(f"{loc}: {line}" if loc and not line.startswith(f"{loc}.") else line)
                for line in lines]
    if err["type"] == "extra_forbidden":
        msg = "unknown key" + _did_you_mean(tuple(err["loc"]))
    elif err["type"] == "model_type":  # a value where a table belongs: not pydantic's class name
        msg = f"a table of keys ([{loc}] in the file, --set {loc}.KEY=VALUE), not a value"
    else:
        msg = printable(err["msg"])
    if err["type"] in NUMBER_ERRORS:
        allowed = _allowed(err["loc"])
        msg += f" (allowed: {allowed})" if allowed else ""
    if "input" in err and err["type"] != "extra_forbidden" and not isinstance(err["input"], dict):
        msg += f"; got {printable(_short_repr(err['input']))}"
    return [f"{loc}: {msg}" if loc else msg]


def case_from_dict(data: dict) -> Case:
    try:
        return Case.model_validate(data, strict=True)  # "1e-5" or 81.0 for an int: errors
    except ValidationError as exc:
        errors = exc.errors()
        number = {e["loc"][:-1] for e in errors
                  if e["loc"] and str(e["loc"][-1]).startswith("constrained-")}
        raise CaseError([line for e in errors  # a number for 'number | word': its error only
                         if not (e["type"] == "literal_error" and e["loc"][:-1] in number
                                 and isinstance(e.get("input"), (int, float)))
                         for line in _format(e)]) from None


DEFAULT_CASE = "paper/wheel_rigid_monolithic.toml"


def shipped_case(name: str) -> Path:
    """Path of a case shipped with railcosim (``cases/<name>``, e.g. ``paper/wheel_soft_GS``)."""
    return Path(str(resources.files("railcosim") / "cases" / name))


def shipped_cases() -> list[tuple[str, str]]:
    """``(name, title)`` of every shipped case, sorted by name (``paper/wheel_soft_GS``)."""
    root = shipped_case("")
    out = []
    for path in sorted(root.rglob("*.toml")):
        title = tomllib.loads(path.read_text()).get("title", "")
        out.append((path.relative_to(root).with_suffix("").as_posix(), title))
    return out


def resolve_case(name_or_path: str | Path | None) -> Path:
    """A case file path: ``None`` is the default case; a path that does not exist but names a
    shipped case (with or without ``.toml``) is that shipped case."""
    if name_or_path is None:
        return shipped_case(DEFAULT_CASE)
    p = Path(name_or_path)
    if p.exists():
        return p
    for name in (str(name_or_path), f"{name_or_path}.toml"):
        if shipped_case(name).is_file():
            return shipped_case(name)
    return p


def _read_toml(path: Path) -> dict:
    """The TOML table of a UTF-8 case file (a UTF-8 byte-order mark is allowed)."""
    name = printable(str(path))
    try:
        raw = path.read_bytes()
    except OSError as exc:
        reason = printable(exc.strerror or str(exc))
        raise CaseError([f"{name}: cannot read the case file ({reason})"]) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        utf16 = " (it looks like UTF-16)" if raw[:2] in (b"\xff\xfe", b"\xfe\xff") else ""
        raise CaseError([f"{name}: not UTF-8 text{utf16}: byte {raw[exc.start]:#04x} at "
                         f"offset {exc.start} (allowed: a UTF-8 text file; re-save it as "
                         "UTF-8)"]) from None
    try:
        return tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        raise CaseError([f"{name}: not valid TOML ({printable(str(exc))})"]) from None


def load_case(path: str | Path | None = None, overrides: list[str] | None = None) -> Case:
    """Read, override and validate a case: a file or a shipped case name (``paper/...``);
    ``None``: every field at its default (the paper's single wheel)."""
    data: dict = {}
    if path is not None:
        p = resolve_case(path)
        if not p.is_file():
            raise CaseError([f"{printable(str(p))}: no such case file"])
        data = _read_toml(p)
        for side in ("upper", "lower"):  # FMU paths relative to the case file
            sub = data.get("cosim", {}).get(side, {})
            if isinstance(sub, dict) and isinstance(sub.get("fmu"), str):
                sub["fmu"] = str(p.parent / Path(sub["fmu"]).expanduser())
    changed = []
    for item in overrides or []:
        if any(ch in item for ch in "\n\r"):
            raise CaseError([f"--set {printable(item)}: contains a line break (allowed: one "
                             "KEY=VALUE on one line per --set)"])
        if "=" not in item:
            raise CaseError([f"--set {printable(item)}: expected KEY=VALUE"])
        key, value = (part.strip() for part in item.split("=", 1))
        if not all(k.strip() for k in key.split(".")):
            raise CaseError([f"--set {printable(item)}: empty key name in {key!r}"])
        _set_path(data, key, parse_value(value))
        if key != "title":
            changed.append(f"{key}={value}")
    if changed and isinstance(data.get("title", ""), str):  # the title says what was changed
        data["title"] = (data.get("title", "") + " [set: " + ", ".join(changed) + "]").lstrip()
    return case_from_dict(data)


def n_steps(duration: float, dt: float) -> int:
    """Whole number of steps of at most ``dt`` in ``duration``."""
    return max(int(math.ceil(duration / dt - 1e-9)), 1)


def is_multiple(t: float, step: float, zero: bool = False, rtol: float = 1e-9) -> bool:
    """``t = n step`` with an integer ``n >= 1`` (``n >= 0`` with ``zero``), to ``rtol``."""
    n = round(t / step)
    return (n >= 1 or zero and n == 0) and abs(t - n * step) <= rtol * max(abs(t), step)
