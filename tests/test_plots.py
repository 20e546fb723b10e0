"""Issue 11, plots: what the overview figure shows (panels, units, legends, titles)."""
import numpy as np

from railcosim.io.case import load_case
from railcosim.io.plots import _TITLE_WIDTH, plot_soil_probes, result_figure
from railcosim.io.results import ResultWriter, open_result
from railcosim.runs import simulate

SHORT = ["solver.t_end=0.05", "solver.dt=1e-5", "output.dt=1e-4", "output.snapshot_times=[0.04]"]


def _figure(tmp_path, case):
    c = load_case(case, SHORT)
    ds = open_result(simulate(c, tmp_path / "r.nc"))
    return c, ds, result_figure(ds)


def _labels(fig):
    return [ax.get_ylabel() for ax in fig.axes]


def _legends(fig):
    return [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().texts]


def test_single_wheel(tmp_path):
    c, ds, fig = _figure(tmp_path, None)
    labels = _labels(fig)
    assert not any("vehicle" in lab for lab in labels)
    assert sum("wheel displacement" in lab for lab in labels) == 1  # no duplicate panel
    along = fig.axes[1]
    assert "wheel position" in along.get_xlabel()
    x = ds.wheel_position.values[:, 0]
    sleepers = np.arange(c.track.n_sleepers) * c.track.sleeper_spacing
    marks = [ln for ln in along.lines if ln.get_linestyle() == ":"]
    assert len(marks) == np.count_nonzero((sleepers >= x.min()) & (sleepers <= x.max())) > 0
    np.testing.assert_allclose(along.lines[0].get_ydata(), ds.contact_force.values[:, 0] / 1e3)
    assert all("contact" not in t and "vehicle_dof" not in t for t in _legends(fig))
    title = fig.get_suptitle()
    assert all(len(line) <= _TITLE_WIDTH for line in title.splitlines())
    assert c.title.split()[0] in title


def test_half_car_has_one_panel_per_dof(tmp_path):
    _, ds, fig = _figure(tmp_path, "paper/halfcar_rigid_monolithic")
    labels = _labels(fig)
    assert any(lab.startswith("bogie pitch\n(mrad") for lab in labels)
    assert any(lab.startswith("car displacement\n(mm") for lab in labels)
    assert any(lab.startswith("bogie displacement\n(mm") for lab in labels)
    pitch = fig.axes[[lab.startswith("bogie pitch") for lab in labels].index(True)]
    k = list(ds.vehicle_dof.values).index("bogie_pitch")
    np.testing.assert_allclose(pitch.lines[0].get_ydata(),
                               1e3 * ds.vehicle_displacement.values[:, k])
    legends = _legends(fig)
    assert {"front wheel", "rear wheel"} <= set(legends)
    assert "sleeper 0" in legends
    assert all("contact" not in t and "vehicle_dof" not in t and "recorded" not in t
               for t in legends)


def test_soil_in_millimetres(tmp_path):
    path = tmp_path / "s.nc"
    with ResultWriter(path, {"title": "soil"}) as w:
        w.add_coordinate("probe", np.array(["sleeper20", "lateral5m"]), "1", "probe")
        w.add_series("soil_displacement", ("probe",), "m", "soil displacement")
        for t in np.linspace(0, 0.1, 11):
            w.append(t, {"soil_displacement": np.array([7e-3, 1e-3]) * t})
    plot_soil_probes(path, tmp_path / "s.png")
    from railcosim.io.plots import _HISTORY_PANELS
    assert dict((p[0], p[1]) for p in _HISTORY_PANELS)["soil_displacement"] == "mm"
    fig = result_figure(open_result(path))
    (ax,) = fig.axes
    assert "(mm" in ax.get_ylabel()
    np.testing.assert_allclose(ax.lines[0].get_ydata(), 7.0 * np.linspace(0, 0.1, 11))
    assert _legends(fig) == ["sleeper20", "lateral5m"]
