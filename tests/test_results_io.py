"""ResultWriter round-trip, crash safety, bounded memory, status handling and plots."""

import os
import signal
import subprocess
import sys
import textwrap
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import railcosim
from railcosim.io.plots import plot_result, plot_soil_probes
from railcosim.io.results import SIGN_CONVENTION, ResultWriter, open_result


def _declare(w: ResultWriter, n_sleepers=4, n_x=7):
    w.add_coordinate("contact", ["front", "rear"], "1", "wheel/rail contact")
    w.add_coordinate("sleeper", np.arange(n_sleepers), "1", "sleeper index")
    w.add_coordinate("x", np.linspace(0.0, 3.0, n_x), "m", "position along the track")
    w.add_coordinate("probe", np.array([5.0, 10.0]), "m", "probe distance from track")
    w.add_series("contact_force", ("contact",), "N", "wheel/rail contact force")
    w.add_series("wheel_displacement", ("contact",), "m", "wheel vertical displacement")
    w.add_series("sleeper_displacement", ("sleeper",), "m", "sleeper vertical displacement")
    w.add_series("soil_displacement", ("probe",), "m", "soil vertical displacement")
    w.add_series("energy", (), "J", "total energy", note={"kind": "diagnostic"})
    w.add_snapshot("rail_deflection", ("x",), "m", "rail vertical deflection")


def _row(t, n_sleepers=4):
    return {"contact_force": np.array([1e5, 9e4]) * (1 + t),
            "wheel_displacement": np.array([1e-3, 2e-3]) * t,
            "sleeper_displacement": np.full(n_sleepers, 1e-4 * t),
            "soil_displacement": np.array([1e-6, 5e-7]) * np.sin(t)}


def test_round_trip(tmp_path):
    path = tmp_path / "r.nc"
    attrs = {"title": "unit", "case": {"speed": 30.0, "soil": "soft"}, "scheme": ["jacobi", 1],
             "macro_step": 1e-4, "monolithic": False}
    times = np.arange(23) * 1e-3
    with ResultWriter(path, attrs, flush_rows=5) as w:
        _declare(w)
        for k, t in enumerate(times):
            w.append(t, _row(t) | ({"energy": 2.0 * t} if k != 3 else {}))
        w.write_snapshot(0.01, {"rail_deflection": np.linspace(0, 1e-3, 7)})
        w.write_snapshot(0.02, {})
    ds = open_result(path)
    assert ds.attrs["case"] == attrs["case"] and ds.attrs["scheme"] == ["jacobi", 1]
    assert ds.attrs["monolithic"] is False and ds.attrs["macro_step"] == 1e-4
    assert ds.attrs["status"] == "completed" and ds.attrs["status_message"] == ""
    assert ds.attrs["completed_until"] == times[-1]
    assert ds.attrs["sign_convention"] == SIGN_CONVENTION
    assert ds.attrs["railcosim_version"] == railcosim.__version__ and "date_created" in ds.attrs
    np.testing.assert_array_equal(ds.time, times)
    np.testing.assert_array_equal(ds.contact.values, ["front", "rear"])
    np.testing.assert_allclose(ds.contact_force.sel(contact="rear"), 9e4 * (1 + times))
    np.testing.assert_allclose(ds.sleeper_displacement[:, 2], 1e-4 * times)
    assert np.isnan(ds.energy[3]) and ds.energy[4] == 2.0 * times[4]
    assert ds.energy.attrs["note"] == {"kind": "diagnostic"}
    np.testing.assert_array_equal(ds.snapshot_time, [0.01, 0.02])
    np.testing.assert_allclose(ds.rail_deflection[0], np.linspace(0, 1e-3, 7))
    assert np.isnan(ds.rail_deflection[1]).all()
    for name in ds.variables:
        assert ds[name].attrs["units"] and ds[name].attrs["long_name"], name
    assert ds.contact_force.dims == ("time", "contact") and ds.contact_force.dtype == np.float64
    ds.close()


def test_misuse_raises(tmp_path):
    with ResultWriter(tmp_path / "m.nc", {}) as w:
        w.add_coordinate("contact", ["c0"], "1", "contact")
        w.add_series("contact_force", ("contact",), "N", "contact force")
        with pytest.raises(KeyError):
            w.add_series("bad", ("nodim",), "m", "bad")
        with pytest.raises(ValueError):
            w.add_series("bad", ("time",), "m", "bad")
        with pytest.raises(ValueError, match="reserved"):
            ResultWriter(tmp_path / "r.nc", {"status": "x"})
        w.append(0.0, {"contact_force": np.array([1.0])})
        with pytest.raises(ValueError, match="shape"):
            w.append(1.0, {"contact_force": np.array([1.0, 2.0])})
        with pytest.raises(KeyError):
            w.append(1.0, {"unknown": 1.0})
        with pytest.raises(ValueError, match="before"):
            w.append(-1.0, {})
        with pytest.raises(RuntimeError):
            w.add_series("late", (), "m", "late")
        with pytest.raises(ValueError):
            w.set_status("weird")


def test_flush_updates_file_and_completed_until(tmp_path):
    path = tmp_path / "f.nc"
    w = ResultWriter(path, {}, flush_rows=4, flush_seconds=3600)
    w.add_series("energy", (), "J", "energy")
    for k in range(6):
        w.append(0.1 * k, {"energy": float(k)})
    assert not path.exists()  # the rows go to the partial file until close
    with xr.open_dataset(w.partial) as ds:  # read while the writer is open
        assert ds.sizes["time"] == 4 and ds.attrs["completed_until"] == pytest.approx(0.3)
        assert ds.attrs["status"] == "running"
    w.close()
    assert w.final_path == path and not w.partial.exists()
    with xr.open_dataset(path) as ds:
        assert ds.sizes["time"] == 6 and ds.attrs["completed_until"] == pytest.approx(0.5)
    # time-based flush
    w = ResultWriter(tmp_path / "g.nc", {}, flush_rows=1000, flush_seconds=0.0)
    w.add_series("energy", (), "J", "energy")
    w.append(0.0, {"energy": 1.0})
    with xr.open_dataset(w.partial) as ds:
        assert ds.sizes["time"] == 1
    w.close()


def test_memory_does_not_grow(tmp_path):
    w = ResultWriter(tmp_path / "mem.nc", {}, flush_rows=100)
    _declare(w, n_sleepers=50)
    buffers = {name: (id(buf), buf.nbytes) for name, buf in w._buffers.items()}
    row = _row(0.5, n_sleepers=50)
    for k in range(300):  # warm-up: first flushes allocate HDF5 chunks
        w.append(k * 1e-4, row)
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    for k in range(300, 3300):
        w.append(k * 1e-4, row)
    grown = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    assert {name: (id(buf), buf.nbytes) for name, buf in w._buffers.items()} == buffers
    assert w._time_buf.shape == (100,)
    assert grown < 64 * 1024, grown  # 3000 rows of 57 floats would be 1.4 MB
    w.close()
    with xr.open_dataset(tmp_path / "mem.nc") as ds:
        assert ds.sizes["time"] == 3300


@pytest.mark.parametrize("exc, status", [(RuntimeError("solver blew up"), "failed"),
                                         (KeyboardInterrupt(), "interrupted")])
def test_status_on_exception(tmp_path, exc, status):
    path = tmp_path / "e.nc"
    with pytest.raises(type(exc)):
        with ResultWriter(path, {}, flush_rows=1000) as w:
            w.add_series("energy", (), "J", "energy")
            for k in range(5):
                w.append(0.1 * k, {"energy": float(k)})
            raise exc
    assert w.closed
    ds = open_result(path)
    assert ds.attrs["status"] == status
    assert ds.attrs["status_message"] == (
        "RuntimeError: solver blew up" if status == "failed" else "KeyboardInterrupt")
    assert ds.sizes["time"] == 5 and ds.attrs["completed_until"] == pytest.approx(0.4)
    ds.close()


def test_status_set_by_solver_is_kept(tmp_path):
    with ResultWriter(tmp_path / "d.nc", {}) as w:
        w.add_series("energy", (), "J", "energy")
        w.append(0.0, {"energy": 1.0})
        w.set_status("diverged", "contact force exceeded 1e8 N at t = 0 s")
    with open_result(tmp_path / "d.nc") as ds:
        assert ds.attrs["status"] == "diverged" and "1e8" in ds.attrs["status_message"]


_KILLED_WRITER = """
import sys, time
import numpy as np
from railcosim.io.results import ResultWriter
w = ResultWriter(sys.argv[1], {"title": "killed"}, flush_rows=10, flush_seconds=3600)
w.add_coordinate("contact", ["c0", "c1"], "1", "contact")
w.add_coordinate("x", np.linspace(0, 1, 3), "m", "x")
w.add_series("contact_force", ("contact",), "N", "contact force")
w.add_snapshot("rail_deflection", ("x",), "m", "rail deflection")
for k in range(25):  # 2 flushes (20 rows on disk), 5 rows still buffered
    w.append(1e-3 * k, {"contact_force": np.array([k, -k], dtype=float)})
w.write_snapshot(0.01, {"rail_deflection": np.ones(3)})
print("ready", flush=True)
time.sleep(60)
"""


def test_sigkill_keeps_flushed_rows(tmp_path):
    path = tmp_path / "killed.nc"
    src = str(Path(railcosim.__file__).parents[1])
    env = os.environ | {"PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(_KILLED_WRITER), str(path)],
                            stdout=subprocess.PIPE, text=True, env=env)
    partial = tmp_path / f"killed.partial-{proc.pid}.nc"
    try:
        assert proc.stdout.readline().strip() == "ready"
        with open_result(partial) as ds:  # readable while the run is alive
            assert ds.sizes["time"] == 20
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    assert not path.exists()  # never a half-written file under the target name
    ds = xr.open_dataset(partial)
    assert ds.attrs["status"] == "running" and ds.attrs["title"] == "killed"
    assert ds.attrs["completed_until"] == pytest.approx(0.019)
    np.testing.assert_allclose(ds.time, 1e-3 * np.arange(20))
    np.testing.assert_allclose(ds.contact_force[:, 1], -np.arange(20.0))
    np.testing.assert_allclose(ds.rail_deflection, np.ones((1, 3)))
    ds.close()


def _png_ok(path):
    """A PNG image that is not blank: several distinct colours drawn on it."""
    import matplotlib.image
    path = Path(path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = matplotlib.image.imread(path)
    assert img.shape[0] > 300 and img.shape[1] > 300
    assert len(np.unique(img.reshape(-1, img.shape[-1]).round(2), axis=0)) > 10


def test_plots(tmp_path):
    path = tmp_path / "p.nc"
    with ResultWriter(path, {"title": "plot test"}, flush_rows=50) as w:
        _declare(w)
        for t in np.linspace(0, 0.2, 101):
            w.append(t, _row(t))
        w.write_snapshot(0.1, {"rail_deflection": 1e-3 * np.sin(np.linspace(0, np.pi, 7))})
    _png_ok(plot_result(path, tmp_path / "overview.png"))
    _png_ok(plot_soil_probes(path, tmp_path / "soil.png"))
    with open_result(path) as ds:  # missing variables / no snapshot yet
        partial = ds[["contact_force", "rail_deflection"]].isel(snapshot_time=slice(0))
        _png_ok(plot_result(partial, tmp_path / "partial.png"))
        assert plot_soil_probes(partial, tmp_path / "none.png") is None
    empty = tmp_path / "empty.nc"
    ResultWriter(empty, {}).close("failed", "crashed before the first row")
    _png_ok(plot_result(empty, tmp_path / "empty.png"))
