"""FMI: railcosim's sides exported as FMUs (validated, run by FMPy alone) and coupled back by
railcosim's master in place of the in-process sides (the round trip)."""
from __future__ import annotations

import numpy as np
import pytest

from helpers import case
from railcosim.io.results import open_result
from railcosim.runs import simulate
from railcosim.runs.sides import build_side, static_inputs
from railcosim.transport.fmu_export import export_fmu

pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")

SHORT = ("solver.method='cosim'", "solver.dt=1e-5", "solver.t_end=0.002", "output.dt=1e-4",
         "output.snapshot_times=[0.001]", "cosim.macro_step=1e-4",
         "output.checkpoint_interval=0")
SPLITS = {"WR": ("cosim.split='wheel_rail'", "cosim.coupling='X-T'"),
          "RS": ("cosim.split='rail_sleeper'", "cosim.coupling='X-X'")}
ROUND_TRIP_RTOL = 1e-10  # issue 12, requirement 2


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    """``fmus(split, side)``: the FMU of that side of the short case (built once)."""
    folder, built = tmp_path_factory.mktemp("fmus"), {}

    def get(split: str, side: str):
        if (split, side) not in built:
            c = case(*SHORT, *SPLITS[split])
            built[split, side] = export_fmu(c.model_dump(mode="json"), side, build_side(c, side),
                                            folder / f"{split}_{side}.fmu",
                                            start=static_inputs(c))
        return built[split, side]
    return get


def results(path):
    with open_result(path) as ds:
        return {k: v.values for k, v in ds.data_vars.items()}, dict(ds.attrs)


def assert_same_run(ref, other, rtol):
    """Every recorded variable of ``other`` equals ``ref``'s within ``rtol`` of its range."""
    a, _ = results(ref)
    b, attrs = results(other)
    assert attrs["status"] == "completed"
    assert set(a) == set(b)
    for k in sorted(a):
        scale = max(np.nanmax(np.abs(a[k])), 1e-300)
        err = np.nanmax(np.abs(b[k] - a[k])) / scale
        assert err <= rtol, f"{k}: relative error {err:.3g}"


def test_exported_fmu_validates_and_runs_alone_in_fmpy(fmus):
    """FMPy's validation finds no problem; FMPy's own simulation of the lower side (rail and
    sleepers under a zero contact force) is the in-process side stepped the same way."""
    from fmpy import read_model_description, simulate_fmu
    from fmpy.validation import validate_fmu

    for side in ("upper", "lower"):
        assert validate_fmu(str(fmus("WR", side))) == []
    md = read_model_description(str(fmus("WR", "lower")))
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert md.coSimulation.canHandleVariableCommunicationStepSize
    deps = {u.variable.name: u.dependencies for u in md.outputs}
    assert deps["contact_b_x[1]"] == []  # kinematics: no feed-through
    md_up = read_model_description(str(fmus("WR", "upper")))
    assert [v.name for v in {u.variable.name: u for u in md_up.outputs}[
        "contact_force[1]"].dependencies] == ["contact_b_x[1]"]  # the force: feed-through
    c = case(*SHORT, *SPLITS["WR"])
    start = static_inputs(c)
    assert start["contact.force"][0] == pytest.approx(c.static_wheel_load, rel=1e-9)
    up = simulate_fmu(str(fmus("WR", "upper")), stop_time=1e-3, step_size=1e-4,
                      output_interval=1e-4)
    # the wheel alone on its static rail position: at rest under its weight (no transient)
    np.testing.assert_allclose(up["contact_force[1]"], c.static_wheel_load, rtol=1e-6)
    r = simulate_fmu(str(fmus("WR", "lower")), stop_time=1e-3, step_size=1e-4,
                     output_interval=1e-4, start_values={"contact_force[1]": 0.0})
    sub = build_side(c, "lower")
    sub.initialize(0.0, {"contact.force": np.zeros(1)})
    expected = [sub.get_outputs()["contact.b.x"][0]]
    for k in range(10):
        sub.do_step(k * 1e-4, 1e-4)
        expected.append(sub.get_outputs()["contact.b.x"][0])
    assert np.ptp(expected) > 1e-6  # the released rail moves
    np.testing.assert_allclose(r["contact_b_x[1]"], expected, rtol=1e-12, atol=0)


@pytest.mark.parametrize("split,scheme,fmu_sides,feedthrough", [
    ("WR", "jacobi", ("lower",), "exchange"), ("WR", "gauss_seidel", ("upper",), "exchange"),
    ("RS", "jacobi", ("upper",), "exchange"), ("RS", "gauss_seidel", ("lower",), "exchange"),
    ("WR", "jacobi", ("upper", "lower"), "exchange"), ("WR", "jacobi", ("upper",), "held"),
])
def test_round_trip_own_fmu_reproduces_in_process_run(fmus, tmp_path, split, scheme, fmu_sides,
                                                      feedthrough):
    """A case whose side is railcosim's own exported FMU reproduces the in-process run."""
    sets = (*SHORT, *SPLITS[split], f"cosim.scheme='{scheme}'",
            f"cosim.feedthrough='{feedthrough}'")
    ref = simulate(case(*sets), tmp_path / "ref.nc")
    c = case(*sets, *(f"cosim.{s}.fmu='{fmus(split, s)}'" for s in fmu_sides))
    out = simulate(c, tmp_path / "fmu.nc")
    assert_same_run(ref, out, ROUND_TRIP_RTOL)  # micro-step counts too (the FMU's report)


def test_fmu_side_save_restore_round_trip(fmus):
    """An FMU side's saved state restores: the step after it is repeated exactly."""
    c = case(*SHORT, *SPLITS["RS"], f"cosim.lower.fmu='{fmus('RS', 'lower')}'")
    sub = build_side(c, "lower")
    try:
        sub.initialize(0.0, {k: np.full(n, 1e-4) for k, n in sub.inputs.items()})
        sub.do_step(0.0, 1e-4)
        saved = sub.save_state()
        sub.do_step(1e-4, 1e-4)
        first = sub.get_outputs()
        sub.restore_state(saved)
        assert sub.t == pytest.approx(1e-4)
        sub.do_step(1e-4, 1e-4)
        for k, v in sub.get_outputs().items():
            np.testing.assert_array_equal(v, first[k])
    finally:
        sub.terminate()


def test_fmi3_export_validates_runs_and_restores_its_state(tmp_path):
    """FMI 3.0 (pythonfmu3): valid, FMPy's run of the lower side is the in-process side's, and
    a state got, serialized and set again repeats a step exactly."""
    pytest.importorskip("pythonfmu3")
    from fmpy import extract, read_model_description, simulate_fmu
    from fmpy.fmi3 import FMU3Slave
    from fmpy.validation import validate_fmu

    c = case(*SHORT, *SPLITS["RS"])
    start = static_inputs(c)
    sub = build_side(c, "lower")
    path = export_fmu(c.model_dump(mode="json"), "lower", sub, tmp_path / "lower3.fmu",
                      start=start, fmi=3)
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.fmiVersion == "3.0" and md.coSimulation.canGetAndSetFMUstate
    r = simulate_fmu(str(path), stop_time=1e-3, step_size=1e-4, output_interval=1e-4)
    sub.initialize(0.0, {k: start[k] for k in sub.inputs})
    expected = [sub.get_outputs()["railpad.b.x"][40]]
    for k in range(10):
        sub.do_step(k * 1e-4, 1e-4)
        expected.append(sub.get_outputs()["railpad.b.x"][40])
    np.testing.assert_allclose(r["railpad_b_x[41]"], expected, rtol=1e-12, atol=0)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="x")
    fmu.instantiate()
    fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    fmu.doStep(0.0, 1e-4)
    state = fmu.deserializeFMUState(fmu.serializeFMUState(fmu.getFMUState()))
    fmu.doStep(1e-4, 1e-4)
    first = fmu.getFloat64([vr["railpad_b_x[41]"]])
    fmu.setFMUState(state)
    fmu.doStep(1e-4, 1e-4)
    assert fmu.getFloat64([vr["railpad_b_x[41]"]]) == first
    fmu.terminate()
    fmu.freeInstance()
