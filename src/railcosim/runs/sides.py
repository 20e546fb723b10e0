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
  (:func:`fmu_side`; checked before a run, :func:`fmu_errors`).
* Split in three (``wheel_rail+sleeper_soil``): :func:`three_subsystems` — vehicle, track and
  soil in this process, started by the master's static fixed point (:func:`three_guess`).
"""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from ..cosim.rename import Renamed
from ..cosim.soil import SoilSubsystem, static_response
from ..cosim.split import THREE, make_split
from ..cosim.structural import StructuralSubsystem
from ..cosim.subsystem import Subsystem
from ..io.soil_cache import cached_soil_model
from ..io.vtu import SurfaceSeries
from ..model.build import build_system
from ..model.foundation import add_equivalent_foundation
from ..model.soil import soil_model
from .monolithic import monolithic_static

SIDES = ("upper", "lower")
THREE_SIDES = (f"cosim.split: '{THREE}' has three subsystems, run in one process; a side to "
               "serve or export needs a split in two")
SOIL_NAMES = {"ballast_force": "ballast.force", "footing_displacement": "ballast.b.x",
              "footing_velocity": "ballast.b.v"}
EQUIVALENT_NAMES = {k: v.replace("ballast", "foundation") for k, v in SOIL_NAMES.items()}


def _built_soil(params, sleeper_x: np.ndarray):
    """The meshed and assembled soil with its static response (stored with it in the cache)."""
    model = soil_model(params, sleeper_x)
    static_response(model)
    return model


@functools.lru_cache(maxsize=1)
def _soil_model(params, sleeper_x: tuple[float, ...]):
    """The meshed and assembled soil: the last one of this process when the soil is the same
    (the runs of a ``reproduce`` soil figure share three meshes), else from the on-disk cache
    (:mod:`railcosim.io.soil_cache`), else built (and cached)."""
    return cached_soil_model(params, np.array(sleeper_x), _built_soil)[0]


def snapshot_dir(case, out: str | Path) -> str | None:
    """The folder of the soil surface VTU snapshots of a run writing ``out`` (None: none)."""
    return str(Path(out).with_suffix("")) + "_soil" if case.foundation.snapshot_times else None


def soil_subsystem(case, out: str | Path | None = None, names=None,
                   stepped: bool = True) -> Renamed:
    """The soil side of ``case`` (probes :meth:`Case.soil_probes`; VTU snapshots next to
    ``out``), its coupling variables named ``names`` (default :data:`SOIL_NAMES`); ``stepped``:
    it will be stepped at ``cosim.macro_step`` (its HHT matrix factorised in the background
    from its first initialisation on)."""
    f = case.foundation
    x = case.track.centred_sleeper_x
    snap_dir = snapshot_dir(case, out) if out is not None else None
    params = f.soil_params()
    soil = SoilSubsystem(params, x, case.soil_probes(), method=f.method, dt=f.dt,
                         snapshot_times=f.snapshot_times,
                         snapshots=SurfaceSeries(snap_dir) if snap_dir else None,
                         model=_soil_model(params, tuple(x)), alpha=f.hht_alpha,
                         macro_step=case.cosim.macro_step if stepped else None)
    return Renamed(soil, names or SOIL_NAMES)


def track_subsystem(case, system=None) -> StructuralSubsystem:
    """The vehicle/track side over the soil: every part, the ballast held (role X)."""
    system = system or build_system(case, foundation="soil")
    return StructuralSubsystem("upper", system, ("vehicle", "rail", "sleepers"), "ballast", "X",
                               "T", record=case.recording_options(),
                               **case.integrator_options(case.cosim.upper))


def three_subsystems(case, out: str | Path | None = None) -> list[Subsystem]:
    """``[vehicle, track, soil]`` of the split in three (``cosim.split =
    "wheel_rail+sleeper_soil"``, in process): the contact cut with ``cosim.coupling``
    (vehicle: ``cosim.upper``'s integrator options, track: ``cosim.lower``'s), the ballast held
    by the track (X) towards the soil (T)."""
    c = case.cosim
    system = build_system(case, foundation="soil")
    split, record = make_split(c.split, c.coupling), case.recording_options()
    vehicle = StructuralSubsystem("vehicle", system, split.upper_parts, "contact",
                                  split.upper_role, split.lower_role, record=record,
                                  **case.integrator_options(c.upper))
    track = StructuralSubsystem("track", system, split.lower_parts, "contact", split.lower_role,
                                split.upper_role, record=record, cuts=(("ballast", "X", "T"),),
                                **case.integrator_options(c.lower))
    return [vehicle, track, soil_subsystem(case, out)]


def equivalent_foundation(case, tol: float = 1e-4,
                          maxit: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Stiffness k [N/m] and dashpot c [N s/m] of every footing of the two-step model's
    ``"equivalent"`` foundation, identified from the FE soil of ``case``.

    ``k`` makes the footing under the wheel settle as the FE soil does: with the static ballast
    forces ``F(k)`` of the track on footings of stiffness ``k``, ``k = F_i / u_i(F)`` where
    ``u(F)`` is the FE soil's static settlement under ``F`` and ``i`` the most loaded sleeper
    (a fixed point, from the rigid-foundation forces; the same ``k`` for every sleeper: the wheel
    meets each in turn).  ``c = 0.85 k r / c_s`` keeps the ratio of Lysmer's analog for a rigid
    disc of the footing's area ``pi r^2`` (k = 4 G r / (1 - nu), c = 3.4 r^2 sqrt(G rho) /
    (1 - nu); Lysmer & Richart 1966), ``c_s`` the shear-wave speed.
    """
    f = case.foundation
    soil = soil_subsystem(case, stepped=False)  # named as in the soil co-simulation
    (forces,) = start_guess(case)[1].values()
    n = len(forces)
    zero = {"foundation.b.x": np.zeros(n), "foundation.b.v": np.zeros(n)}
    k = None
    for _ in range(maxit):
        soil.initialize(0.0, {"ballast.force": forces})
        i = int(np.argmax(forces))
        k_new = forces[i] / soil.get_outputs()["ballast.b.x"][i]
        if k is not None and abs(k_new - k) <= tol * k:
            break
        k = k_new
        track = _equivalent_track(case, np.full(n, k), np.zeros(n))
        track.initialize(0.0, zero)
        forces = track.get_outputs()["foundation.force"]
    k = np.full(n, k_new)
    r = np.sqrt(f.footing_length * f.footing_width / np.pi)
    return k, 0.85 * k * r / f.soil_params().shear_wave_speed


def _equivalent_track(case, k: np.ndarray, c: np.ndarray) -> StructuralSubsystem:
    system = build_system(case, foundation="footings")
    add_equivalent_foundation(system, k, c, np.zeros_like(k),
                              np.arange(case.track.n_sleepers) * case.track.sleeper_spacing)
    return StructuralSubsystem("upper", system, ("vehicle", "rail", "sleepers", "footings"),
                               "foundation", "X", "T", record=case.recording_options(),
                               **case.integrator_options(case.cosim.upper))


def equivalent_track_subsystem(case) -> StructuralSubsystem:
    """The vehicle/track of the two-step model on the :func:`equivalent_foundation`: massless
    footings on spring–dashpots, the ``foundation`` group cut (role X) towards the soil."""
    return _equivalent_track(case, *equivalent_foundation(case))


def structural_side(case, side: str, system=None, statics=None) -> StructuralSubsystem:
    """One side of a rigid-foundation split, starting from its part of the monolithic statics
    (``statics``: ``(structure, x)`` of :func:`monolithic_static`, if already solved)."""
    c = case.cosim
    system = system or build_system(case)
    split = make_split(c.split, c.coupling)
    upper = side == "upper"
    sub = StructuralSubsystem(side, system, split.upper_parts if upper else split.lower_parts,
                              split.group, split.upper_role if upper else split.lower_role,
                              split.lower_role if upper else split.upper_role,
                              record=case.recording_options(),
                              **case.integrator_options(c.upper if upper else c.lower))
    s, x = statics or monolithic_static(system)[:2]
    index = {lab: i for i, lab in enumerate(s.labels)}
    sub.start = x[[index[lab] for lab in sub.labels()]]
    return sub


def build_side(case, side: str, out: str | Path | None = None, system=None) -> Subsystem:
    """The subsystem of ``side`` ("upper" | "lower") of ``case``'s split: the FMU that
    ``cosim.<side>.fmu`` names (:func:`fmu_side`), else railcosim's own (``system``: the
    case's rigid-foundation system, if already built)."""
    if side not in SIDES:
        raise ValueError(f"side: unknown {side!r}; one of {SIDES}")
    if case.cosim.split == THREE:
        raise ValueError(THREE_SIDES)
    if getattr(case.cosim, side).fmu:
        return fmu_side(case, side)
    if case.foundation.type != "soil":
        return structural_side(case, side, system)
    if _equivalent(case):
        return (equivalent_track_subsystem(case) if side == "upper"
                else soil_subsystem(case, out, EQUIVALENT_NAMES))
    return track_subsystem(case) if side == "upper" else soil_subsystem(case, out)


def _equivalent(case) -> bool:
    """A two-step run on the equivalent foundation (``solver.two_step_foundation``)."""
    return case.solver.method == "two_step" and case.solver.two_step_foundation == "equivalent"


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
    own.terminate()  # only its interface is used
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
    check before the run: :func:`fmu_errors`)."""
    from ..transport.fmu_subsystem import FmuSubsystem

    var_map = _fmu_interface(case, side)
    return FmuSubsystem(getattr(case.cosim, side).fmu, side, var_map, case.cosim.macro_step)


def three_guess(case, subs: list[Subsystem]) -> list[dict[str, np.ndarray]]:
    """Start inputs of ``subs`` (the split in three, any order) for the master's static fixed
    point: the ballast forces of the rigid-foundation statics, zeros for the rest."""
    (forces,) = start_guess(case)[1].values()
    return [{k: forces if k == "ballast.force" else np.zeros(n) for k, n in sub.inputs.items()}
            for sub in subs]


def start_guess(case) -> list[dict[str, np.ndarray]] | None:
    """Start inputs ``[upper's, lower's]`` of the master's static fixed point (None: zeros).

    Over the soil: the footings at rest and the ballast forces of the rigid-foundation statics.
    """
    if case.foundation.type != "soil":
        return None
    s, x, _ = monolithic_static(build_system(case))
    n = case.track.n_sleepers
    forces = case.track.ballast_stiffness * x[s.dofs("sleepers")]
    group = "foundation" if _equivalent(case) else "ballast"  # the group cut towards the soil
    return [{f"{group}.b.x": np.zeros(n), f"{group}.b.v": np.zeros(n)},
            {f"{group}.force": forces}]


def static_inputs(case) -> dict[str, np.ndarray]:
    """The coupling variables the sides hold at the start of ``case``'s in-process
    co-simulation (the master's static fixed point), by name: an exported side's input start
    values, so that it starts in equilibrium in any master."""
    from ..cosim.master import Master

    own = in_process(case)
    upper, lower = build_sides(own)
    order, guess = ordered_start(own, [upper, lower])
    master = Master(order, own.cosim.scheme, own.cosim.feedthrough)
    master.initialize(0.0, guess)
    for sub in (upper, lower):
        sub.terminate()
    return master.coupling_values()


def integration_order(case, *subs) -> list:
    """The subsystems (uppermost first: upper, lower; or vehicle, track, soil) in the master's
    order: Gauss–Seidel may integrate them from the lowest (``cosim.first = "lower"``)."""
    c = case.cosim
    return list(subs[::-1] if c.scheme == "gauss_seidel" and c.first == "lower" else subs)


def ordered_start(case, subs: list) -> tuple[list, list | None]:
    """``subs`` (uppermost first: ``[upper, lower]`` or the split in three's) in the master's
    order (:func:`integration_order`) and their start inputs in that order for the master's
    static fixed point (:func:`start_guess`, :func:`three_guess`; None: zeros)."""
    order = integration_order(case, *subs)
    if case.cosim.split == THREE:
        return order, three_guess(case, order)
    guess = start_guess(case)
    return order, guess if guess is None or order[0] is subs[0] else guess[::-1]
