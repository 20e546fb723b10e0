"""Issue 11, result files: compression, quantisation, [output] choices, integer counters,
times on the step grid, wheel position, CF attributes, auxiliary coordinates."""
import netCDF4
import numpy as np
import pytest

from railcosim.io.case import load_case
from railcosim.io.results import ResultWriter, open_result
from railcosim.runs import simulate

SHORT = ["solver.t_end=0.01", "solver.dt=1e-5", "output.dt=1e-4", "output.snapshot_times=[0.005]"]


def run(tmp_path, name, *sets, case=None):
    c = load_case(case, [*SHORT, *sets])
    return open_result(simulate(c, tmp_path / f"{name}.nc"))


@pytest.fixture(scope="module")
def mono(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mono")
    return (run(tmp, "all", "output.sleepers='all'"),
            run(tmp, "some", "output.sleepers=[3, 40]", "output.velocities=true",
                "output.accelerations=true", "output.element_forces=true",
                "output.significant_digits=15"))


def test_default_sleepers_every_tenth_exactly(mono, tmp_path):
    """The default records sleepers 0, 20, ..., 80: the same values, bit for bit, as 'all'."""
    full, _ = mono
    default = run(tmp_path, "default")
    assert default.recorded_sleeper.values.tolist() == [0, 20, 40, 60, 80]
    np.testing.assert_array_equal(default.sleeper_displacement.values, full.sleeper_displacement
                                  .sel(recorded_sleeper=default.recorded_sleeper).values)
    for name in ("contact_force", "wheel_displacement", "rail_deflection", "sleeper_deflection"):
        np.testing.assert_array_equal(default[name].values, full[name].values)
    every = load_case(None, ["output.sleepers='every 25'", "track.n_sleepers=100",
                             "output.snapshot_times=[]"]).recording_options()["sleepers"]
    assert every == [24, 49, 74, 99]  # from the middle sleeper, 49


def test_sleeper_choice_and_rates(mono):
    full, some = mono
    assert some.recorded_sleeper.values.tolist() == [3, 40]
    assert some.sleeper.size == full.sleeper.size == 81  # snapshots keep every sleeper
    np.testing.assert_allclose(some.sleeper_displacement.values,
                               full.sleeper_displacement.sel(recorded_sleeper=[3, 40]).values,
                               rtol=1e-13, atol=0)
    assert "wheel_velocity" not in full and "sleeper_acceleration" not in full
    # the recorded velocity and acceleration are the derivatives of the recorded displacement
    t, w = some.time.values, some.wheel_displacement.values[:, 0]
    v, a = some.wheel_velocity.values[:, 0], some.wheel_acceleration.values[:, 0]
    mid = slice(5, -5)
    dw = np.gradient(w, t)
    assert np.max(np.abs(dw - v)[mid]) < 0.02 * np.max(np.abs(v[mid]))
    assert np.max(np.abs(np.gradient(v, t) - a)[mid]) < 0.1 * np.max(np.abs(a[mid]))
    assert some.sleeper_velocity.attrs["units"] == "m/s"


def test_wheel_position_times_and_attributes(mono):
    full, _ = mono
    c = load_case(None, SHORT)
    x_expected = c.x_front_at_zero + c.motion.speed * full.time.values
    np.testing.assert_allclose(full.wheel_position.values[:, 0], x_expected, rtol=0, atol=1e-9)
    assert full.attrs["completed_until"] == 0.01  # exactly, not 0.009999999999999998
    k = np.arange(full.time.size)
    np.testing.assert_array_equal(full.time.values, np.round(k * 1e-4, 14))
    assert full.attrs["Conventions"].startswith("CF-")
    assert full.rail_deflection.attrs["positive"] == "down"
    assert full.sleeper_deflection.attrs["positive"] == "down"


def test_cosim_counters_are_integers(tmp_path):
    ds = run(tmp_path, "gs", "output.snapshot_times=[]",
             case="paper/wheel_rigid_cosim_WR_XT_GS")
    assert ds.micro_steps_upper.dtype == np.int32
    assert ds.newton_iterations_lower.dtype == np.int32
    c = load_case("paper/wheel_rigid_cosim_WR_XT_GS", SHORT)
    dt = c.integrator_options(c.cosim.upper)["dt_max"]
    assert int(ds.micro_steps_upper[-1]) == round(c.cosim.macro_step / dt)  # fixed micro-steps
    assert ds.attrs["completed_until"] == 0.01


def _writer_file(path, digits, values):
    with ResultWriter(path, {}, flush_rows=64, significant_digits=digits) as w:
        w.add_coordinate("k", np.arange(values.shape[1]), "1", "index")
        w.add_series("y", ("k",), "m", "y")
        w.add_series("n", (), "1", "count", "i4")
        for i, row in enumerate(values):
            w.append(i * 0.1, {"y": row, "n": i})
    return path


def test_compressed_and_quantised(tmp_path):
    rng = np.random.default_rng(0)
    values = np.cumsum(rng.normal(size=(500, 20)), axis=0) * 1e-4
    exact = _writer_file(tmp_path / "exact.nc", None, values)
    rounded = _writer_file(tmp_path / "rounded.nc", 6, values)
    with netCDF4.Dataset(exact) as nc:
        assert nc["y"].filters()["zlib"] and nc["y"].filters()["shuffle"]
    np.testing.assert_array_equal(open_result(exact).y.values, values)  # lossless
    y = open_result(rounded).y.values
    np.testing.assert_allclose(y, values, rtol=1e-5, atol=0)  # 10**(1 - 6)
    assert not np.array_equal(y, values)
    assert rounded.stat().st_size < 0.7 * exact.stat().st_size
    n = open_result(rounded).n
    assert n.dtype == np.int32 and n.values.tolist() == list(range(500))


def test_auxiliary_coordinates(tmp_path):
    """probe_x / probe_y along probe come back as coordinates of soil_displacement."""
    with ResultWriter(tmp_path / "p.nc", {}) as w:
        w.add_coordinate("probe", np.array(["a", "b"]), "1", "probe")
        w.add_coordinate("probe_x", np.array([0.0, 5.0]), "m", "x", "probe")
        with pytest.raises(ValueError, match="3 values along 'probe'"):
            w.add_coordinate("probe_y", np.zeros(3), "m", "y", "probe")
        w.add_series("soil_displacement", ("probe",), "m", "w", coordinates="probe_x")
        w.append(0.0, {"soil_displacement": np.ones(2)})
    ds = open_result(tmp_path / "p.nc")
    assert "probe_x" in ds.soil_displacement.coords
    assert ds.soil_displacement.sel(probe="b").probe_x == 5.0


def test_element_forces_balance_the_weights_at_rest(mono):
    """Static start: the railpads carry the wheel and the rail, the ballast also the sleepers."""
    full, some = mono
    assert "railpad_force" not in full
    c = load_case(None, SHORT)
    t, r = c.track, c.track.rail
    rail = r.area * r.density * (t.n_sleepers - 1) * t.sleeper_spacing * 9.81
    wheel, sleepers = c.static_wheel_load, t.n_sleepers * t.sleeper_mass * 9.81
    pads, ballast = some.railpad_force.values[0], some.ballast_force.values[0]
    assert pads.sum() == pytest.approx(wheel + rail, rel=1e-9)
    assert ballast.sum() == pytest.approx(wheel + rail + sleepers, rel=1e-9)
    np.testing.assert_allclose(ballast - pads, t.sleeper_mass * 9.81, rtol=1e-9)
    assert some.railpad_force.attrs["positive"] == "compression"
