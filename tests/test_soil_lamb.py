"""Lamb's problem on a coarse mesh: the 3D FE soil against Pekeris' closed form (nu = 1/4).

Set-up of ``benchmarks/lamb_study.py``, case P1-0.30 (P1, h = 0.3 m on the surface patch,
R = 15 m, 15.5k DOFs, 100 kN ramped over 5 ms, HHT alpha = -0.05, dt = 0.25 ms), probes at
r = 2, 4, 6 m, window t < (2R - r)/c_p.  Measured there (see benchmarks/lamb_results.md):
late level vs Boussinesq +0.9 / -1.5 / +0.4 %, apparent speed of the Rayleigh front between
2 and 6 m 182.2 m/s vs 178.3 m/s for the reference (+2.2 %), peak error at r = 2 m 28 %.
Tolerances: 5 %, 5 % and 35 %.  A wrong sign gives a peak error near 200 %, a wrong load scale
(e.g. the symmetry half of the load forgotten) a level error of 100 %, and E off by 20 % in
the model a level error of -19 % and a front speed off by 10 % (all checked).
"""
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from railcosim.verification.analytic import boussinesq_surface

pytestmark = pytest.mark.usefixtures("mkl_one_thread")  # conftest.py

_spec = importlib.util.spec_from_file_location(
    "lamb_study", Path(__file__).parents[1] / "benchmarks" / "lamb_study.py")
lamb = sys.modules["lamb_study"] = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(lamb)

CASE = lamb.CASES["P1-0.30"]


@pytest.fixture(scope="module")
def probes():
    model, load_dof = lamb.lamb_model(CASE)
    t_end = max(lamb.window_end(r, CASE.radius) for r in lamb.DISTANCES)
    t, w = lamb.simulate(model, load_dof, CASE, t_end)
    return {r: lamb.compare(t, w[:, j], r, CASE) for j, r in enumerate(lamb.DISTANCES)}


def test_reference_is_pekeris_at_late_time(probes):
    for r, row in probes.items():
        static = boussinesq_surface(r, lamb.LOAD, lamb.SOIL.young_modulus, 0.25)
        assert row["ref"][-1] == pytest.approx(static, rel=1e-9)


@pytest.mark.parametrize("r", lamb.DISTANCES)
def test_late_level_matches_boussinesq(probes, r):
    assert abs(probes[r]["late_level_error"]) < 0.05


def test_rayleigh_front_speed(probes):
    near, far = probes[lamb.DISTANCES[0]], probes[lamb.DISTANCES[-1]]
    span = lamb.DISTANCES[-1] - lamb.DISTANCES[0]
    speed = span / (far["front_time_s"] - near["front_time_s"])
    ref_speed = span / (far["ref_front_time_s"] - near["ref_front_time_s"])
    assert speed == pytest.approx(ref_speed, rel=0.05)


def test_history_near_the_load(probes):
    row = probes[lamb.DISTANCES[0]]
    assert row["peak_error"] < 0.35
    assert np.min(row["w"]) < 0.0  # the upward Rayleigh trough before the static settlement
