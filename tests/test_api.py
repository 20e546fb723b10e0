"""The Python API of the README: load a shipped case by name, simulate in memory or to a file."""
from __future__ import annotations

import doctest

import numpy as np
import pytest

import railcosim
from railcosim.errors import CaseError
from railcosim.io.results import OutputError


def test_api_doctest_runs():
    """The example of railcosim.api's docstring (the README's Python example)."""
    import railcosim.api
    result = doctest.testmod(railcosim.api, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 3 and result.failed == 0


def test_load_case_by_name_with_overrides():
    c = railcosim.load_case("paper/wheel_rigid_cosim_RS_XX_J.toml",
                            set={"solver.t_end": 0.02, "cosim.scheme": "gauss_seidel",
                                 "output.snapshot_times": [0.01],
                                 "foundation.probes": [{"name": "a", "x": 1.0}]})
    assert c.solver.t_end == 0.02 and c.cosim.scheme == "gauss_seidel"
    assert c.cosim.split == "rail_sleeper"  # from the shipped file
    with pytest.raises(CaseError, match="solver.t_end"):
        railcosim.load_case(None, set={"solver.t_end": -1.0})
    with pytest.raises(CaseError, match="no such case"):
        railcosim.load_case("paper/no_such_case")


def test_simulate_to_file_equals_in_memory(tmp_path):
    c = railcosim.load_case(set={"solver.t_end": 2e-3, "solver.dt": 1e-5,
                                 "output.snapshot_times": [1e-3]})
    mem = railcosim.simulate(c)
    out = tmp_path / "r.nc"
    disk = railcosim.simulate(c, out)
    assert out.exists() and mem.attrs["status"] == "completed"
    np.testing.assert_array_equal(mem.contact_force.values, disk.contact_force.values)
    np.testing.assert_array_equal(railcosim.open_result(out).time.values, mem.time.values)
    with pytest.raises(OutputError, match="exists"):
        railcosim.simulate(c, out)
    assert railcosim.simulate(c, out, overwrite=True).attrs["status"] == "completed"


def test_readme_python_example_runs(capsys):
    """The README's Python example, as written there."""
    import re
    from pathlib import Path
    readme = (Path(__file__).parents[1] / "README.md").read_text()
    (code,) = re.findall(r"### Python\n\n```python\n(.*?)```", readme, flags=re.S)
    exec(compile(code, "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert "completed" in out and "rail deflection error" in out


def test_simulate_refuses_bad_outputs_before_running(tmp_path, monkeypatch):
    """The API checks its output as the CLI does, before any computation: the extension, a
    missing folder, an existing file, a soil run's snapshot folder holding files."""
    import railcosim.runs as runs

    def never(*args, **kwargs):
        raise AssertionError("the run started")
    monkeypatch.setattr(runs, "simulate", never)
    case_file = tmp_path / "c.toml"
    case_file.write_text('title = "x"\n')
    c = railcosim.load_case(case_file)
    for out, match in ((case_file, "must end in .nc"),
                       (tmp_path / "no" / "r.nc", "no such folder"),
                       (tmp_path, "is a folder")):
        with pytest.raises(OutputError, match=match):
            railcosim.simulate(c, out)
    assert case_file.read_text() == 'title = "x"\n'
    soil = railcosim.load_case("paper/wheel_soft_GS", set={"foundation.snapshot_times": [0.1]})
    (tmp_path / "s_soil").mkdir()
    (tmp_path / "s_soil" / "keep.vtu").write_text("keep")
    with pytest.raises(OutputError, match="soil snapshots"):
        railcosim.simulate(soil, tmp_path / "s.nc")
    assert (tmp_path / "s_soil" / "keep.vtu").read_text() == "keep"
