"""The two sides of a case's split as subsystems: what a master couples and a server serves.

A side is built from the whole case alone (``build_side(case, "upper")``), so a server started
with the same case builds exactly the subsystem the master would have built in-process.

* Rigid foundation: the split (``cosim.split``, ``cosim.coupling``) cuts one element group; each
  side starts from its part of the monolithic static equilibrium (consistent coupling inputs
  follow from the master's static fixed point in one or two passes).
* Soil: the upper side is the whole vehicle/track holding the ballast (role X), the lower the FE
  soil receiving the ballast forces; the start is the static fixed point from the
  rigid-foundation ballast forces (:func:`start_guess`).
* FMU: ``cosim.<side>.fmu`` puts an FMI 2.0 co-simulation FMU in place of that side
  (:func:`fmu_side`; checked by the case's validation, :func:`fmu_errors`).
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from ..cosim.rename import Renamed
from ..cosim.soil import SoilSubsystem
from ..cosim.split import make_split
from ..cosim.structural import StructuralSubsystem
from ..cosim.subsystem import Subsystem
from ..model.build import build_system
from ..model.soil import soil_model
from .monolithic import monolithic_static

SIDES = ("upper", "lower")
SOIL_NAMES = {"ballast_force": "ballast.force", "footing_displacement": "ballast.b.x",
              "footing_velocity": "ballast.b.v"}


@functools.lru_cache(maxsize=1)
def _soil_model(params, sleeper_x: tuple[float, ...]):
    """The meshed and assembled soil of the last run, reused by a next run on the same soil in
    this process (the runs of a ``reproduce`` soil figure share three meshes; 8-10 s each)."""
    return soil_model(params, np.array(sleeper_x))


def soil_subsystem(case, out: str | Path | None = None) -> Renamed:
    """The soil side of ``case`` (probes :meth:`Case.soil_probes`; VTU snapshots next to
    ``out``)."""
    f = case.foundation
    x = case.track.centred_sleeper_x
    snap_dir = (str(Path(out).with_suffix("")) + "_soil"
                if f.snapshot_times and out is not None else None)
    params = f.soil_params()
    soil = SoilSubsystem(params, x, case.soil_probes(), method=f.method, dt=f.dt,
                         snapshot_times=f.snapshot_times, snapshot_dir=snap_dir,
                         model=_soil_model(params, tuple(x)), alpha=f.hht_alpha)
    return Renamed(soil, SOIL_NAMES)


def track_subsystem(case, system=None) -> StructuralSubsystem:
    """The vehicle/track side over the soil: every part, the ballast held (role X)."""
    system = system or build_system(case, foundation="soil")
    return StructuralSubsystem("upper", system, ("vehicle", "rail", "sleepers"), "ballast", "X",
                               "T", **case.integrator_options(case.cosim.upper))


def structural_side(case, side: str, system=None) -> StructuralSubsystem:
    """One side of a rigid-foundation split, starting from its part of the monolithic statics."""
    c = case.cosim
    system = system or build_system(case)
    split = make_split(c.split, c.coupling)
    upper = side == "upper"
    sub = StructuralSubsystem(side, system, split.upper_parts if upper else split.lower_parts,
                              split.group, split.upper_role if upper else split.lower_role,
                              split.lower_role if upper else split.upper_role,
                              **case.integrator_options(c.upper if upper else c.lower))
    s, x, _ = monolithic_static(system)
    index = {lab: i for i, lab in enumerate(s.labels)}
    sub.start = x[[index[lab] for lab in sub.labels()]]
    return sub


def build_side(case, side: str, out: str | Path | None = None, system=None) -> Subsystem:
    """The subsystem of ``side`` ("upper" | "lower") of ``case``'s split: the FMU that
    ``cosim.<side>.fmu`` names (:func:`fmu_side`), else railcosim's own (``system``: the
    case's rigid-foundation system, if already built)."""
    if side not in SIDES:
        raise ValueError(f"side: unknown {side!r}; one of {SIDES}")
    if getattr(case.cosim, side).fmu:
        return fmu_side(case, side)
    if case.foundation.type == "soil":
        return track_subsystem(case) if side == "upper" else soil_subsystem(case, out)
    return structural_side(case, side, system)


def build_sides(case, out: str | Path | None = None, system=None) -> list[Subsystem]:
    """``[upper, lower]`` of ``case`` (:func:`build_side`)."""
    return [build_side(case, side, out, system) for side in SIDES]


def in_process(case):
    """``case`` with railcosim's own subsystems on both sides (no FMU)."""
    none = {"fmu": None, "fmu_map": {}}
    c = case.cosim
    return case.model_copy(update={"cosim": c.model_copy(update={
        "upper": c.upper.model_copy(update=none), "lower": c.lower.model_copy(update=none)})})


def _fmu_interface(case, side: str) -> dict[str, str]:
    """The variable map of the FMU of ``side``, checked against the coupling variables the
    other side expects; raises ``FmuInvalid``."""
    from ..transport.fmu_export import fmi_names
    from ..transport.fmu_subsystem import FmuInvalid, coupling_map, open_fmu

    cfg = getattr(case.cosim, side)
    md = open_fmu(cfg.fmu)
    own = build_side(in_process(case), side)  # what the partner expects of this side
    var_map = dict(cfg.fmu_map) or {
        name: f"{k}[{i + 1}]" for arrays in (own.inputs, own.outputs)
        for k, n in arrays.items() for i, name in enumerate(fmi_names(k, n))}
    inputs, outputs = coupling_map(md, cfg.fmu, var_map)
    for what, got, want, exact in (("input", inputs, own.inputs, True),
                                   ("output", outputs, own.outputs, False)):
        for k, n in want.items():
            if len(got.get(k, ())) != n:
                raise FmuInvalid(f"{cfg.fmu}: the {side} side needs the {what} '{k}' "
                                 f"({n} entries); the map gives {len(got.get(k, ()))}")
        extra = set(got) - set(want) if exact else set()
        if extra:
            raise FmuInvalid(f"{cfg.fmu}: input '{sorted(extra)[0]}' is no output of the "
                             f"other side ({', '.join(sorted(own.inputs))})")
    return var_map


def fmu_errors(case) -> list[str]:
    """``cosim.<side>.fmu: ...`` lines for every unusable FMU side of ``case``: the FMU opened,
    its map checked against the coupling variables, one instance made and freed."""
    from ..transport.fmu_subsystem import FmuCallFailed, FmuInvalid

    errors = []
    for side in SIDES:
        cfg = getattr(case.cosim, side)
        if not cfg.fmu:
            continue
        field = f"cosim.{side}.fmu"
        if case.solver.method != "cosim":
            errors.append(f"{field}: an FMU side needs solver.method = 'cosim'")
            continue
        try:
            sub = fmu_side(case, side)
        except FmuInvalid as exc:
            errors.append(f"{field}: {exc}")
            continue
        except FmuCallFailed as exc:
            errors.append(f"{field}: {exc.quantity}")
            continue
        sub.terminate()
        if case.output.checkpoint_interval > 0 and not sub.can_state:
            errors.append(f"{field}: {cfg.fmu} cannot get, set and serialize its state, which "
                          "checkpoints need; set output.checkpoint_interval = 0")
    return errors


def fmu_side(case, side: str) -> Subsystem:
    """The FMU ``cosim.<side>.fmu`` as the subsystem of ``side`` (checked by the case's
    validation: :func:`fmu_errors`)."""
    from ..transport.fmu_subsystem import FmuSubsystem

    var_map = _fmu_interface(case, side)
    return FmuSubsystem(getattr(case.cosim, side).fmu, side, var_map, case.cosim.macro_step)


def start_guess(case) -> list[dict[str, np.ndarray]] | None:
    """Start inputs ``[upper's, lower's]`` of the master's static fixed point (None: zeros).

    Over the soil: the footings at rest and the ballast forces of the rigid-foundation statics.
    """
    if case.foundation.type != "soil":
        return None
    s, x, _ = monolithic_static(build_system(case))
    n = case.track.n_sleepers
    forces = case.track.ballast_stiffness * x[s.dofs("sleepers")]
    return [{"ballast.b.x": np.zeros(n), "ballast.b.v": np.zeros(n)}, {"ballast.force": forces}]


def static_inputs(case) -> dict[str, np.ndarray]:
    """The coupling variables the sides hold at the start of ``case``'s in-process
    co-simulation (the master's static fixed point), by name: an exported side's input start
    values, so that it starts in equilibrium in any master."""
    from ..cosim.master import Master

    own = in_process(case)
    upper, lower = build_sides(own)
    order = integration_order(own, upper, lower)
    guess = start_guess(own)
    master = Master(order, own.cosim.scheme, own.cosim.feedthrough)
    master.initialize(0.0, guess if guess is None or order[0] is upper else guess[::-1])
    for sub in (upper, lower):
        sub.terminate()
    return master.coupling_values()


def integration_order(case, upper, lower) -> list:
    """The two subsystems in the master's order: Gauss–Seidel may integrate the lower first."""
    c = case.cosim
    return [lower, upper] if c.scheme == "gauss_seidel" and c.first == "lower" else [upper, lower]
