"""Case validation (issue 8): every number finite and in a range a run can use, ``check`` runs
every check ``run`` does, unreadable files and hostile strings give one escaped line, exit 2.

The numeric fields are discovered from the pydantic schema, so that a new field is covered."""
from __future__ import annotations

import math
import random
import re
from typing import get_args

import numpy as np
import pytest
from pydantic import BaseModel
from typer.testing import CliRunner

from railcosim.cli import app
from railcosim.errors import CaseError, SubsystemDiverged
from railcosim.io.case import Case, load_case, shipped_case
from railcosim.model.build import build_system
from railcosim.model.parameters import HalfCarParams

runner = CliRunner()
RIGID = "paper/wheel_rigid_monolithic.toml"
HALFCAR = "paper/halfcar_rigid_monolithic.toml"
COSIM = "paper/wheel_rigid_cosim_WR_XT_J.toml"
SOIL = "paper/wheel_soft_two_step.toml"
SHORT = ["solver.t_end=2e-4", "motion.reference_time=0", "output.snapshot_times=[]"]
EXTREMES = ["inf", "-inf", "nan", "1e308", "-1e308"]


def _types(annotation) -> list:
    args = get_args(annotation)
    return [t for a in args for t in _types(a)] if args else [annotation]


def numeric_fields(model=Case, prefix=""):
    """``(dotted path, FieldInfo, owning model)`` of every int/float field (lists included)."""
    for name, info in model.model_fields.items():
        types = _types(info.annotation)
        for sub in types:
            if isinstance(sub, type) and issubclass(sub, BaseModel):
                yield from numeric_fields(sub, f"{prefix}{name}.")
        if any(t in (int, float) for t in types):
            yield f"{prefix}{name}", info, model


def bounds(info) -> tuple[float | None, bool, float | None, bool]:
    """Lower bound, exclusive?, upper bound, exclusive?; from the field or its union member."""
    meta = list(info.metadata) + [b for a in get_args(info.annotation)
                                  for m in getattr(a, "__metadata__", ())
                                  for b in getattr(m, "metadata", ())]
    lo = hi = None
    lo_open = hi_open = False
    for m in meta:
        for attr in ("gt", "ge"):
            if getattr(m, attr, None) is not None:
                lo, lo_open = getattr(m, attr), attr == "gt"
        for attr in ("lt", "le"):
            if getattr(m, attr, None) is not None:
                hi, hi_open = getattr(m, attr), attr == "lt"
    return lo, lo_open, hi, hi_open


# output.sleepers: indices, range-checked against track.n_sleepers by the case's own validator
FIELDS = [f for f in numeric_fields() if f[0] != "output.sleepers"]
SCALARS = [(p, i, m) for p, i, m in FIELDS if not p.endswith("snapshot_times")]


def base_case(path: str, model) -> str:
    if path.startswith("foundation"):
        return SOIL
    if model is HalfCarParams:
        return HALFCAR
    return COSIM if path.startswith("cosim") else RIGID


def assignment(path: str, value: str) -> str:
    """A ``--set`` giving ``value`` to the field ``path`` (a probe or a list as needed)."""
    if path.endswith("snapshot_times"):
        return f"{path}=[{value}]"
    if path.startswith("foundation.probes."):
        coord = path.rsplit(".", 1)[1]
        other = "y=0.0" if coord == "x" else "x=24.0"
        return f"foundation.probes=[{{name='p', {coord}={value}, {other}}}]"
    return f"{path}={value}"


def test_fields_are_discovered():
    paths = {p for p, _, _ in FIELDS}
    assert {"vehicle.mass", "vehicle.wheel_mass", "track.rail.area", "foundation.probes.x",
            "cosim.upper.dt_max", "output.flush_rows", "motion.reference_position"} <= paths
    assert len(paths) > 50


@pytest.mark.parametrize("path, info, model", SCALARS, ids=[p for p, _, _ in SCALARS])
def test_every_number_has_a_finite_range(path, info, model):
    lo, _, hi, _ = bounds(info)
    assert lo is not None and hi is not None and math.isfinite(lo) and math.isfinite(hi), path


@pytest.mark.parametrize("path, info, model", FIELDS, ids=[p for p, _, _ in FIELDS])
def test_non_finite_and_huge_values_are_rejected_naming_the_field(path, info, model):
    for value in EXTREMES:
        with pytest.raises(CaseError) as exc:
            load_case(base_case(path, model), [assignment(path, value)])
        line = exc.value.errors[0]
        assert re.sub(r"\.\d+", "", line.split(":")[0]) == path, line
        if not path.endswith("snapshot_times"):
            assert "allowed:" in line and path.rsplit(".", 1)[1] in line, line


def _edge_values(info) -> list[str]:
    """The ends of a field's range (just inside an open end)."""
    lo, lo_open, hi, hi_open = bounds(info)
    low = (5e-324 if lo == 0 else lo + abs(lo) * 1e-12) if lo_open else lo
    return [repr(low), repr(hi * (1 - 1e-12) if hi_open else hi)]


def _build(case) -> None:
    """Everything a run does before its first step (no soil mesh): model, split, subsystems,
    static state, integrator; raises what the run would raise."""
    from railcosim.cosim.master import Master
    from railcosim.integrate.newmark import Newmark
    from railcosim.runs.monolithic import monolithic_static
    from railcosim.runs.sides import build_sides, start_guess, track_subsystem
    if case.foundation.type == "soil":
        track_subsystem(case)
        start_guess(case)
        params = case.foundation.soil_params()
        params.check_sleepers(case.track.centred_sleeper_x)
        case.soil_size()
    elif case.solver.method == "cosim":
        Master(build_sides(case), case.cosim.scheme, case.cosim.feedthrough).initialize(0.0)
    else:
        s, _, _ = monolithic_static(build_system(case))
        Newmark(s, **case.integrator_options())


RIGID_SCALARS = [(p, i, m) for p, i, m in FIELDS if not p.startswith("foundation")
                 and p != "track.n_sleepers"]  # 100 000 sleepers: assembly (issue 8, item 14)


@pytest.mark.slow
@pytest.mark.parametrize("path, info, model", RIGID_SCALARS, ids=[p for p, _, _ in RIGID_SCALARS])
def test_values_at_the_range_ends_run(tmp_path, path, info, model):
    """At each end of its range, a field is rejected by the case's own checks or the run goes
    (exit 0, or a divergence): never another exception."""
    from railcosim.runs import simulate
    values = ["0.0", "1e-300"] if path.endswith("snapshot_times") else _edge_values(info)
    for k, value in enumerate(values):
        try:
            case = load_case(base_case(path, model), SHORT + [assignment(path, value)])
        except CaseError as exc:
            assert "allowed" in str(exc) or "outside" in str(exc), exc.errors
            continue
        try:
            simulate(case, tmp_path / f"r{k}.nc")
        except SubsystemDiverged:
            pass


@pytest.mark.parametrize("path, info, model", [f for f in FIELDS if f[0].startswith("foundation")],
                         ids=[p for p, _, _ in FIELDS if p.startswith("foundation")])
def test_soil_values_at_the_range_ends_check_and_build(path, info, model):
    """Item 11: ``check`` (with its soil-size estimate) never crashes on a soil field."""
    values = ["0.0", "1e-300"] if path.endswith("snapshot_times") else _edge_values(info)
    for value in values + ["1e300", "5e-324"]:
        try:
            case = load_case(SOIL, [assignment(path, value)])
        except CaseError:
            continue
        _build(case)


@pytest.mark.parametrize("field", ["target_frequency", "density", "elements_per_wavelength",
                                   "radius"])
def test_check_on_soil_cases_with_huge_values(field):
    res = runner.invoke(app, ["check", SOIL, "--set", f"foundation.{field}=1e308"])
    assert res.exit_code == 2, res.output
    assert res.output.startswith(f"error foundation.{field}:"), res.output
    assert "allowed:" in res.output


# -- item 9: check runs every validation run does ------------------------------------------

MUTANTS = [
    (HALFCAR, ["vehicle.wheel_mass=10000"]),  # the tuned car mass would be negative
    (HALFCAR, ["vehicle.wheel_load=30000"]),
    (HALFCAR, ["vehicle.wheel_load=30000", "vehicle.car_mass=100"]),
    (HALFCAR, ["vehicle.car_mass=1e7"]),
    (SOIL, ["foundation.radius=24.05"]),  # beyond half the track, not beyond the footings
    (SOIL, ["foundation.radius=24.3"]),
    (SOIL, ["foundation.radius=26"]),
    (SOIL, ["foundation.footing_length=10", "foundation.radius=10"]),
    (SOIL, ["foundation.footing_width=10"]),
    (SOIL, ["foundation.probes=[{name='a', x=52.4}]"]),
    (SOIL, ["foundation.dt=1e-12"]),
    (SOIL, ["solver.method='cosim'", "cosim.split='sleeper_soil'"]),
    (SOIL, ["solver.method='cosim'", "cosim.split='wheel_rail'"]),
    (RIGID, ["track.elements_per_bay=64"]),
    (RIGID, ["track.ballast_stiffness=1000", "track.railpad_stiffness=1000"]),
    (RIGID, ["track.rail.second_moment=1", "track.rail.young_modulus=1e13"]),
    (RIGID, ["motion.reference_position=0", "motion.speed=400"]),
    (RIGID, ["motion.reference_position=48", "motion.speed=0.001"]),
    (RIGID, ["solver.dt=2.5e-13"]),
] + [(RIGID, ["solver.method='cosim'", f"cosim.split='{s}'", f"cosim.coupling='{c}'",
              f"cosim.scheme='{k}'", f"cosim.first='{f}'"])
     for s in ("wheel_rail", "rail_sleeper", "sleeper_soil") for c in ("X-X", "X-T", "T-X")
     for k, f in (("jacobi", "upper"), ("gauss_seidel", "upper"), ("gauss_seidel", "lower"))]


@pytest.mark.parametrize("path, sets", MUTANTS, ids=[" ".join(s) for _, s in MUTANTS])
def test_what_check_accepts_builds(path, sets):
    try:
        case = load_case(path, sets if path == SOIL else SHORT + sets)
    except CaseError as exc:
        assert exc.errors and all(":" in line for line in exc.errors)
        return
    _build(case)


def test_half_car_with_a_negative_tuned_car_mass_is_rejected_by_check():
    res = runner.invoke(app, ["check", HALFCAR, "--set", "vehicle.wheel_mass=10000"])
    assert res.exit_code == 2
    assert "vehicle.wheel_load: 98100 N is too small" in res.output
    assert "allowed: wheel_load > " in res.output and len(res.output.splitlines()) == 1


def test_soil_radius_must_clear_the_footings():
    """The mesher's check (footing corners inside the kernel), not only half the track."""
    with pytest.raises(CaseError, match=r"foundation.radius: 24.3 m must exceed 24.\d+ m"):
        load_case(SOIL, ["foundation.radius=24.3"])


def test_soil_footings_must_not_overlap():
    with pytest.raises(CaseError, match=r"foundation.footing_width: 0.6 m must be smaller than "
                       r"the sleeper spacing 0.6 m \(allowed: footings that do not overlap\)"):
        load_case(SOIL, ["foundation.footing_width=0.6"])
    with pytest.raises(CaseError, match=r"foundation.footing_length: 10 m and footing_width "
                       r"0.25 m must be smaller than radius = 10 m"):
        load_case(SOIL, ["foundation.footing_length=10", "foundation.radius=10",
                         "track.n_sleepers=2"])


def test_static_load_with_a_given_car_mass():
    """The divergence limit follows the actual static wheel load (was ``wheel_load``)."""
    c = load_case(HALFCAR, ["vehicle.car_mass=1e5"])
    v = c.vehicle
    assert c.static_wheel_load == pytest.approx(9.81 * (1e5 + v.bogie_mass + 2 * v.wheel_mass) / 2)


# -- item 10: numbers of steps, macro steps and buffered rows -------------------------------

@pytest.mark.parametrize("sets, expected", [
    (["solver.dt=1e-300"], "solver.dt: 1e-300 s is too small: solver.t_end = 0.25 s would take "
     "more than 1e+09 steps (allowed: solver.dt >= 2.5e-10 s)"),
    (["solver.method='cosim'", "cosim.macro_step=1e-300"], "cosim.macro_step: 1e-300 s is too "
     "small: solver.t_end = 0.25 s would take more than 1e+07 steps"),
    (["solver.method='cosim'", "cosim.lower.dt_max=1e-12"], "cosim.lower.dt_max: 1e-12 s"),
    (["output.flush_rows=1000000000"], "output.flush_rows: Input should be less than or equal "
     "to 1000000 (allowed: 1 <= flush_rows <= 1e+06)"),
    (["output.flush_rows=100000", "track.n_sleepers=100000"], "output.flush_rows: 100,000 rows "
     "of about 100,010 values would buffer 80 GB (allowed: <= 2,499 rows, 2 GB"),
])
def test_steps_and_buffers_are_bounded(sets, expected):
    res = runner.invoke(app, ["check", RIGID] + [a for s in sets for a in ("--set", s)])
    assert res.exit_code == 2 and expected in res.output, res.output


def test_soil_step_is_bounded():
    with pytest.raises(CaseError, match=r"foundation.dt: 1e-300 s is too small"):
        load_case(SOIL, ["foundation.dt=1e-300"])


# -- item 17 ----------------------------------------------------------------------------------

def test_soil_snapshot_times_within_the_run_and_element_order_not_a_bool():
    with pytest.raises(CaseError) as exc:
        load_case(SOIL, ["foundation.snapshot_times=[-1, 99]"])
    assert exc.value.errors == ["foundation.snapshot_times: -1 s outside [0, solver.t_end = "
                                "0.4] s", "foundation.snapshot_times: 99 s outside [0, "
                                "solver.t_end = 0.4] s"]
    with pytest.raises(CaseError, match=r"foundation.element_order: Input should be a valid "
                       r"integer \(allowed: 1 <= element_order <= 2\); got True"):
        load_case(SOIL, ["foundation.element_order=true"])
    case = load_case(SOIL, ["foundation.element_order=2", "foundation.target_frequency=4"])
    assert case.foundation.element_order == 2


# -- items 7, 18, 19: unreadable files, line breaks, escape sequences ------------------------

def _check_file(tmp_path, data: bytes, *sets: str):
    p = tmp_path / "case.toml"
    p.write_bytes(data)
    args = ["check", str(p)] + [a for s in sets for a in ("--set", s)]
    return runner.invoke(app, args)


def _one_error_line(res) -> str:
    assert res.exit_code == 2, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    lines = res.output.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error "), res.output
    return lines[0]


def test_case_files_that_are_not_utf8(tmp_path):
    text = shipped_case(RIGID).read_text(encoding="utf-8")
    line = _one_error_line(_check_file(tmp_path, text.encode("utf-16")))
    assert "not UTF-8 text (it looks like UTF-16)" in line
    line = _one_error_line(_check_file(tmp_path, b"# caf\xe9\n" + text.encode()))
    assert "not UTF-8 text: byte 0xe9 at offset 5" in line and "re-save it as UTF-8" in line
    rng = random.Random(8)
    for _ in range(20):
        noise = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200)))
        res = _check_file(tmp_path, noise)
        assert res.exit_code in (0, 2) and (res.exception is None
                                            or isinstance(res.exception, SystemExit)), noise
    res = _check_file(tmp_path, b"\xef\xbb\xbf" + text.encode())  # a UTF-8 byte-order mark
    assert res.exit_code == 0, res.output


def test_set_with_a_line_break_is_rejected(tmp_path):
    res = runner.invoke(app, ["check", RIGID, "--set", "solver.dt=1e-5\nsolver.t_end=0.001"])
    line = _one_error_line(res)
    assert line == ("error --set solver.dt=1e-5\\nsolver.t_end=0.001: contains a line break "
                    "(allowed: one KEY=VALUE on one line per --set)")


@pytest.mark.parametrize("data, sets, expected", [
    (b'[solver]\n"\\u001b[31mred" = 1\n', (), "solver.\\x1b[31mred: unknown key"),
    (b'[cosim]\nscheme = "\\u001b[2J"\n', (), "got '\\x1b[2J'"),
    (b'[vehicle]\ntype = "\\u001b[2J"\n', (), "Input tag '\\x1b[2J'"),
    (b"", ("solver.dt\x1b[2J=1",), "solver.dt\\x1b[2J: unknown key"),
    (b"", ("\x07=1",), "\\x07: unknown key"),
    (b"", ("solver.dt=\x1b[2J",), "got '\\x1b[2J'"),
])
def test_escape_sequences_are_shown_escaped(tmp_path, data, sets, expected):
    line = _one_error_line(_check_file(tmp_path, data, *sets))
    assert expected in line and "\x1b" not in line and "\x07" not in line, repr(line)


def test_escape_sequences_in_a_file_name():
    line = _one_error_line(runner.invoke(app, ["check", "no\x1b[2Jsuch.toml"]))
    assert line == "error no\\x1b[2Jsuch.toml: no such case file"


def test_deeply_nested_values():
    for value in ["[" * 3000 + "]" * 3000, "{a=" * 3000 + "1" + "}" * 3000]:
        with pytest.raises(CaseError, match="nested too deeply"):
            load_case(None, ["output.snapshot_times=" + value])


def test_long_values_are_shortened():
    with pytest.raises(CaseError) as exc:
        load_case(RIGID, ["track.n_sleepers=" + "9" * 400])
    assert len(exc.value.errors[0]) < 200 and exc.value.errors[0].endswith("[...]")


def test_defaults_and_shipped_cases_stay_valid():
    """Every shipped case (and the defaults) is inside the ranges."""
    for p in sorted(shipped_case("").rglob("*.toml")):
        load_case(p)
    assert np.isfinite(load_case(None).static_wheel_load)


def test_a_value_where_a_table_belongs_names_the_table():
    """``--set cosim.iterations=3``: one line naming the table, not pydantic's class name."""
    with pytest.raises(CaseError) as exc:
        load_case(None, ["cosim.iterations=3"])
    (line,) = exc.value.errors
    assert line.startswith("cosim.iterations: a table") and "Iterations" not in line
