"""compare_results against hand-computed metrics on small synthetic results."""

from pathlib import Path

import numpy as np
import pytest

from railcosim.io.compare import compare_results, format_comparison, plot_comparison
from railcosim.io.results import ResultWriter, open_result


def _write(path, times, contacts, force, x, snapshots, sleeper_hist=None, sleeper_snap=None):
    """force(t) -> array per contact; snapshots: {t: (rail_deflection, sleeper_deflection)}."""
    with ResultWriter(path, {"title": Path(path).stem}, flush_rows=3) as w:
        w.add_coordinate("contact", contacts, "1", "contact")
        w.add_coordinate("sleeper", np.arange(3), "1", "sleeper index")
        w.add_coordinate("x", x, "m", "position along the track")
        w.add_series("contact_force", ("contact",), "N", "contact force")
        w.add_series("sleeper_displacement", ("sleeper",), "m", "sleeper displacement")
        w.add_snapshot("rail_deflection", ("x",), "m", "rail deflection")
        w.add_snapshot("sleeper_deflection", ("sleeper",), "m", "sleeper deflection")
        for t in times:
            w.append(t, {"contact_force": force(t), "sleeper_displacement": sleeper_hist(t)})
        for t, (rail, sleepers) in snapshots.items():
            w.write_snapshot(t, {"rail_deflection": rail, "sleeper_deflection": sleepers})
    return path


@pytest.fixture()
def pair(tmp_path):
    """Reference A and a shorter, finer-sampled B with known errors."""
    a = _write(tmp_path / "a.nc", np.arange(5.0), ["c0", "c1"],
               lambda t: np.array([10 * t, 5.0]), np.arange(5.0),
               {0.5: (np.array([0, 1, 2, 1, 0]) * 1e-3, np.array([1, 2, 4]) * 1e-3),
                1.5: (np.zeros(5), np.zeros(3))},
               sleeper_hist=lambda t: np.array([1, 2, 3]) * 1e-3 * t)
    # B: run stopped at t = 3 s, finer time and x grids, an extra contact c2
    x_b = np.arange(0, 4.01, 0.5)
    rail_b = np.interp(x_b, np.arange(5.0),
                       (np.array([0, 1, 2, 1, 0]) + [0, 0, 0.1, -0.2, 0]) * 1e-3)
    b = _write(tmp_path / "b.nc", np.arange(0, 3.01, 0.5), ["c0", "c1", "c2"],
               lambda t: np.array([10 * t + 2, 5 + t, 0.0]), x_b,
               {0.5 + 1e-9: (rail_b, np.array([1, 2, 5]) * 1e-3), 2.5: (np.zeros(9), np.zeros(3))},
               sleeper_hist=lambda t: np.array([1, 2, 3]) * 1e-3 * t + 1e-4)
    return a, b


def test_metrics_hand_computed(pair):
    m = compare_results(*pair)
    cf = m["contact_force"]
    # errors on A's grid t = 0..3 (B ends at 3 s): c0 -> 2, 2, 2, 2 ; c1 -> 0, 1, 2, 3
    assert cf["n_times"] == 4 and cf["t_start"] == 0 and cf["t_end"] == 3
    assert cf["max_abs"] == pytest.approx(3.0)
    assert cf["rms_abs"] == pytest.approx(np.sqrt(30 / 8))
    assert cf["ref_max"] == pytest.approx(30.0)
    assert cf["max_rel"] == pytest.approx(0.1)
    assert cf["rms_rel"] == pytest.approx(np.sqrt(30 / 8) / 30)
    assert cf["units"] == "N"

    sd = m["sleeper_displacement"]
    assert sd["max_abs"] == pytest.approx(1e-4) and sd["rms_abs"] == pytest.approx(1e-4)
    assert sd["ref_max"] == pytest.approx(9e-3)

    (rail,) = m["rail_deflection"]["snapshots"]  # only t = 0.5 s is common
    assert rail["time"] == 0.5 and rail["n_points"] == 5
    assert rail["max_abs"] == pytest.approx(2e-4)
    assert rail["rms_abs"] == pytest.approx(1e-4)
    assert rail["max_rel"] == pytest.approx(0.1) and rail["rms_rel"] == pytest.approx(0.05)

    (sl,) = m["sleeper_deflection"]["snapshots"]
    assert sl["max_abs"] == pytest.approx(1e-3)
    assert sl["rms_abs"] == pytest.approx(1e-3 / np.sqrt(3))
    assert sl["max_rel"] == pytest.approx(0.25)
    assert "wheel_displacement" not in m


def test_identical_and_datasets(pair):
    with open_result(pair[0]) as ds:
        m = compare_results(ds, ds)
    assert m["contact_force"]["max_abs"] == 0 and m["contact_force"]["n_times"] == 5
    assert [s["max_abs"] for s in m["rail_deflection"]["snapshots"]] == [0, 0]
    assert np.isnan(m["rail_deflection"]["snapshots"][1]["max_rel"])  # max|A| = 0
    assert compare_results(*pair, time_tol=1e-12)["rail_deflection"]["snapshots"] == []


def test_format_and_plot(pair, tmp_path):
    m = compare_results(*pair)
    table = format_comparison(m)
    lines = table.splitlines()
    assert "b.nc" in lines[0] and "a.nc" in lines[0]
    assert any(line.startswith("contact_force") and "10.000 %" in line for line in lines)
    assert any(line.startswith("rail_deflection") and "0.5" in line for line in lines)
    assert len(lines) == 2 + 4
    out = plot_comparison(*pair, tmp_path / "cmp" / "cmp.png")
    assert out.stat().st_size > 1000 and out.read_bytes()[:4] == b"\x89PNG"
