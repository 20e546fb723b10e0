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

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, ValidationError, model_validator

from ..errors import CaseError
from ..model.parameters import (
    GRAVITY,
    ContactParams,
    HalfCarParams,
    Params,
    TrackParams,
    WheelParams,
)

PROBE_REACH = 0.95  # soil probes lie within this fraction of the kernel's radius
GB_PER_DOF = 25e-6  # peak memory of a soil run per DOF (benchmarks/soil_results.md: 22-29 kB)

Vehicle = Annotated[WheelParams | HalfCarParams, Field(discriminator="type")]


class Motion(Params):
    """Constant forward speed; the front wheel is at ``reference_position`` at ``reference_time``."""

    speed: float = Field(300 / 3.6, gt=0, le=400, description="forward speed [m/s]")
    reference_time: float = Field(0.2, ge=0, description="time of the reference position [s]")
    reference_position: float | Literal["middle"] = Field(
        "middle", description="front-wheel position at reference_time [m] or 'middle' of the rail")


class SoilProbe(Params):
    """A named point of the soil surface whose vertical displacement is recorded."""

    name: str = Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$", description="probe name")
    x: float = Field(description="along the track, from the start of the rail [m]")
    y: float = Field(0.0, description="lateral distance from the track axis [m]")


class Foundation(Params):
    """Rigid foundation (ballast to a fixed ground) or a 3D finite-element soil (paper §2.1).

    With ``type = "soil"`` the ballast of each sleeper rests on a rigid footing on a homogeneous
    elastic hemisphere with an absorbing boundary; ``soil`` picks a preset Young's modulus
    (soft 10 MPa, medium 155 MPa, stiff 750 MPa) that ``young_modulus`` overrides.
    """

    type: Literal["rigid", "soil"] = "rigid"
    soil: Literal["soft", "medium", "stiff"] = Field("medium", description="preset soil")
    young_modulus: float | None = Field(None, gt=0, description="E [Pa]; none: the preset's")
    poisson_ratio: float = Field(0.25, ge=0, lt=0.5, description="nu [-]")
    density: float = Field(1540.0, gt=0, description="rho [kg/m^3]")
    rayleigh_beta: float = Field(4e-4, ge=0, lt=1, description="C = beta K [s]")
    radius: float = Field(30.0, gt=0, description="radius of the hemispherical kernel [m]")
    target_frequency: float = Field(40.0, gt=0, description="highest frequency meshed [Hz]")
    elements_per_wavelength: float = Field(6.0, gt=0, description="per shear wavelength [-]")
    element_order: Literal[1, 2] = Field(1, description="linear (1) or quadratic (2) tetrahedra")
    symmetry: bool = Field(True, description="half model, symmetry plane on the track axis")
    footing_length: float = Field(2.6, gt=0, description="sleeper length across the track [m]")
    footing_width: float = Field(0.25, gt=0, description="sleeper width along the track [m]")
    method: Literal["hht", "explicit"] = Field("hht", description="soil time integration")
    hht_alpha: float = Field(-0.05, ge=-1 / 3, le=0, description="HHT alpha (0: Newmark) [-]")
    dt: float | None = Field(None, gt=0, description="soil step [s]; none: the macro step")
    snapshot_times: list[float] = Field([], description="surface VTU snapshots (ParaView) [s]")
    max_dofs: int = Field(800_000, ge=1, description="largest soil mesh accepted (estimated "
                          "before meshing; about 25 kB of memory per DOF) [-]")
    probes: list[SoilProbe] | None = Field(
        None, description="recorded surface points; none: under sleeper 20 and 5, 10, 20 m "
        "beside it")

    def soil_params(self):
        """The :class:`~railcosim.model.soil.SoilParams` of this foundation."""
        from ..model.soil import SOIL_PRESETS
        base = SOIL_PRESETS[self.soil]
        return base.with_(
            young_modulus=self.young_modulus or base.young_modulus, poisson_ratio=self.poisson_ratio,
            density=self.density, rayleigh_beta=self.rayleigh_beta, radius=self.radius,
            target_frequency=self.target_frequency,
            elements_per_wavelength=self.elements_per_wavelength, element_order=self.element_order,
            symmetry=self.symmetry, footing_length=self.footing_length,
            footing_width=self.footing_width)


class Solver(Params):
    """Time integration (Newmark beta = 1/4, gamma = 1/2 for the vehicle/track)."""

    method: Literal["monolithic", "cosim", "two_step"] = "monolithic"
    t_end: float = Field(0.25, gt=0, description="end time [s]")
    dt: float = Field(1e-6, gt=0, description="(maximal) time step [s]")
    adaptive: bool = Field(False, description="adaptive step (halve/grow, see README)")
    levels: int = Field(10, ge=1, le=30, description="adaptive: step sizes dt/2^k, k < levels")
    atol: float = Field(1e-9, gt=0, description="adaptive: absolute local error [m]")
    rtol: float = Field(1e-5, ge=0, description="adaptive: relative local error [-]")
    force_limit_factor: float = Field(
        50.0, gt=1, description="a contact force above factor x static load is divergence [-]")


class Output(Params):
    """What is recorded: time series every ``dt``, rail deflection at ``snapshot_times``."""

    dt: float = Field(1e-5, gt=0, description="recording interval [s] (at least one step)")
    snapshot_times: list[float] = Field([0.2], description="times of the rail snapshots [s]")
    flush_rows: int = Field(2000, ge=1, description="rows buffered before writing to disk")
    checkpoint_interval: float = Field(
        60.0, ge=0, description="co-simulation: wall-clock seconds between checkpoints for "
        "--resume (0: none)")


class SubsystemSolver(Params):
    """Micro-integration of one co-simulated subsystem."""

    dt_max: float | None = Field(None, gt=0, description="maximal micro-step [s]; none: solver.dt")
    adaptive: bool | None = Field(None, description="adaptive micro-step; none: solver.adaptive")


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

    split: Literal["wheel_rail", "rail_sleeper", "sleeper_soil"] = "wheel_rail"
    coupling: Literal["X-X", "X-T", "T-X"] = Field(
        "X-T", description="what the upper / lower subsystem receives: X kinematics, T force")
    scheme: Literal["jacobi", "gauss_seidel"] = "jacobi"
    first: Literal["upper", "lower"] = Field("upper", description="Gauss-Seidel: which goes first")
    macro_step: float = Field(1e-4, gt=0, description="macro (exchange) step H [s]")
    feedthrough: Literal["held", "exchange"] = Field(
        "exchange", description="X-T: force evaluated with the kinematics held over the last "
        "macro step ('held') or with the partner's kinematics at the exchange time ('exchange')")
    extrapolation: Literal[0, 1, 2] = Field(0, description="order of the inputs' prediction "
                                            "over the macro step (Jacobi, GS's first)")
    interpolation: Literal[0, 1] = Field(0, description="Gauss-Seidel: the second's inputs held "
                                         "at t + H (0) or linear over [t, t + H] (1)")
    iterations: Iterations = Field(default_factory=Iterations)
    adaptive: bool = Field(False, description="adaptive macro step from macro_step on, in "
                           "ticks of H_min")
    rtol: float = Field(1e-3, gt=0, lt=1, description="adaptive: relative local error of the "
                        "coupling values [-]")
    atol: float = Field(1e-9, ge=0, description="adaptive: absolute error floor, in each "
                        "coupling array's units (m, m/s, N)")
    H_min: float = Field(1e-6, gt=0, description="adaptive: smallest macro step, the tick [s]")
    H_max: float = Field(1e-3, gt=0, description="adaptive: largest macro step [s]")
    upper: SubsystemSolver = Field(default_factory=SubsystemSolver)
    lower: SubsystemSolver = Field(default_factory=SubsystemSolver)

    @model_validator(mode="after")
    def _adaptive_range(self) -> "Cosim":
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
        v = self.vehicle
        return v.wheel_load if isinstance(v, HalfCarParams) else v.mass * GRAVITY

    def integrator_options(self, sub: "SubsystemSolver | None" = None) -> dict:
        """Keyword arguments of :class:`~railcosim.integrate.newmark.Newmark` for the whole
        system (``sub=None``) or a co-simulated subsystem (its ``dt_max``/``adaptive``)."""
        s = self.solver
        dt = (sub.dt_max if sub and sub.dt_max else None) or s.dt
        adaptive = s.adaptive if sub is None or sub.adaptive is None else sub.adaptive
        return dict(dt_max=dt, adaptive=adaptive, levels=s.levels, atol=s.atol, rtol=s.rtol,
                    force_limit=s.force_limit_factor * self.static_wheel_load)

    @property
    def wheelbase(self) -> float:
        return self.vehicle.axle_spacing if isinstance(self.vehicle, HalfCarParams) else 0.0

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
        for k, (p, (_, x, y)) in enumerate(zip(probes, self.soil_probes())):
            r = math.hypot(x, y)
            if not r < reach:
                errors.append(f"foundation.probes.{k}: '{p.name}' at (x, y) = ({p.x:g}, {p.y:g}) m "
                              f"is {r:.3g} m from the kernel's centre (x = {p.x - x:g} m); "
                              f"allowed: < {PROBE_REACH} foundation.radius = {reach:.3g} m")
        return errors

    @model_validator(mode="after")
    def _consistent(self) -> "Case":
        errors = []
        s = self.solver
        if s.dt > s.t_end:
            errors.append(f"solver.dt: {s.dt:g} s is larger than solver.t_end = {s.t_end:g} s "
                          f"(allowed: 0 < dt <= t_end)")
        if self.output.dt > s.t_end:
            errors.append(f"output.dt: {self.output.dt:g} s is larger than solver.t_end = "
                          f"{s.t_end:g} s (allowed: 0 < output.dt <= t_end)")
        for t in self.output.snapshot_times:
            if not 0 <= t <= s.t_end:
                errors.append(f"output.snapshot_times: {t:g} s outside [0, solver.t_end = "
                              f"{s.t_end:g}] s")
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
            if c.macro_step > s.t_end:
                errors.append(f"cosim.macro_step: {c.macro_step:g} s is larger than "
                              f"solver.t_end = {s.t_end:g} s")
            if c.split == "sleeper_soil" and c.coupling != "X-T":
                errors.append("cosim.coupling: the soil receives the ballast forces: 'X-T' "
                              "(allowed with split 'sleeper_soil')")
            if c.split == "sleeper_soil" and self.foundation.type != "soil":
                errors.append("cosim.split: 'sleeper_soil' needs foundation.type = 'soil'")
            if c.split != "sleeper_soil" and self.foundation.type == "soil":
                errors.append("cosim.split: with a soil foundation the split is 'sleeper_soil'")
        if self.foundation.type == "soil":
            if s.method == "monolithic":
                errors.append("solver.method: 'monolithic' is available on the rigid foundation "
                              "(foundation.type = 'rigid'); use 'cosim' or 'two_step'")
            half = self.track.length / 2
            if half >= self.foundation.radius:
                errors.append(f"foundation.radius: {self.foundation.radius:g} m must exceed half "
                              f"the track length ({half:g} m)")
            if s.method == "two_step" or s.method == "cosim":
                try:
                    self.foundation.soil_params()
                except ValueError as exc:
                    errors.append(f"foundation: {exc}")
            errors += self._probe_errors()
            errors += self._size_errors()
        elif s.method == "two_step":
            errors.append("solver.method: 'two_step' needs foundation.type = 'soil'")
        if errors:
            raise ValueError("\n".join(errors))
        return self


def _set_path(data: dict, dotted: str, value: Any) -> None:
    keys = dotted.split(".")
    node = data
    for k in keys[:-1]:
        node = node.setdefault(k, {})
        if not isinstance(node, dict):
            raise CaseError([f"{dotted}: '{k}' is not a section"])
    node[keys[-1]] = value


def parse_value(text: str) -> Any:
    """A ``--set`` value: TOML syntax (``1e-5``, ``true``, ``[0.1, 0.2]``, ``"x"``) or a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _format(err: dict) -> str:
    loc = ".".join(str(p) for p in err["loc"] if p not in ("wheel", "halfcar")
                   and not str(p).startswith(("float", "literal[", "function-")))
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    ctx = err.get("ctx") or {}
    bounds = {k: ctx[k] for k in ("gt", "ge", "lt", "le") if k in ctx}
    if bounds:
        sym = {"gt": ">", "ge": ">=", "lt": "<", "le": "<="}
        msg += " (allowed: " + ", ".join(f"{sym[k]} {v}" for k, v in bounds.items()) + ")"
    if "input" in err and err["type"] != "extra_forbidden" and not isinstance(err["input"], dict):
        msg += f"; got {err['input']!r}"
    return f"{loc}: {msg}" if loc else msg


def case_from_dict(data: dict) -> Case:
    try:
        return Case.model_validate(data, strict=True)  # "1e-5" or 81.0 for an int: errors
    except ValidationError as exc:
        lines = []
        for e in exc.errors():
            lines.extend(_format(e).split("\n"))
        raise CaseError(lines) from None


DEFAULT_CASE = "paper/wheel_rigid_monolithic.toml"


def shipped_case(name: str) -> Path:
    """Path of a case shipped with railcosim (``cases/<name>``, e.g. ``paper/wheel_soft_GS``)."""
    return Path(str(resources.files("railcosim") / "cases" / name))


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


def load_case(path: str | Path | None = None, overrides: list[str] | None = None) -> Case:
    """Read, override and validate a case: a file or a shipped case name (``paper/...``);
    ``None``: every field at its default (the paper's single wheel)."""
    data: dict = {}
    if path is not None:
        p = resolve_case(path)
        if not p.is_file():
            raise CaseError([f"{p}: no such case file"])
        try:
            data = tomllib.loads(p.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise CaseError([f"{p}: not valid TOML ({exc})"]) from None
    changed = []
    for item in overrides or []:
        if "=" not in item:
            raise CaseError([f"--set {item}: expected KEY=VALUE"])
        key, value = (part.strip() for part in item.split("=", 1))
        if not all(k.strip() for k in key.split(".")):
            raise CaseError([f"--set {item}: empty key name in {key!r}"])
        _set_path(data, key, parse_value(value))
        if key != "title":
            changed.append(f"{key}={value}")
    if changed and isinstance(data.get("title", ""), str):  # the title says what was changed
        data["title"] = (data.get("title", "") + " [set: " + ", ".join(changed) + "]").lstrip()
    return case_from_dict(data)


def n_steps(duration: float, dt: float) -> int:
    """Whole number of steps of at most ``dt`` in ``duration``."""
    return max(int(math.ceil(duration / dt - 1e-9)), 1)
