"""The two-step model's "equivalent" foundation: the wheel rides with the soil's settlement."""
from __future__ import annotations

import numpy as np
import pytest

from helpers import case
from railcosim.cosim.master import Master
from railcosim.runs.sides import (
    equivalent_foundation,
    equivalent_track_subsystem,
    soil_subsystem,
    start_guess,
    track_subsystem,
)

pytestmark = pytest.mark.usefixtures("mkl_one_thread")  # conftest.py

SOFT = ("solver.method='two_step'", "foundation.type='soil'", "foundation.soil='soft'",
        "foundation.target_frequency=8.0", "foundation.radius=13.0",
        "track.n_sleepers=41", "solver.t_end=0.01", "motion.reference_time=0.0",
        "output.snapshot_times=[]")


def wheel(sub) -> float:
    return float(sub.record()["wheel_displacement"][0])


@pytest.mark.slow
def test_equivalent_foundation_settles_like_the_soil():
    c = case(*SOFT)
    n = c.track.n_sleepers
    upper, lower = track_subsystem(c), soil_subsystem(c)
    Master([upper, lower], "gauss_seidel").initialize(0.0, start_guess(c))
    coupled = wheel(upper)  # the co-simulation's static start: track on the FE soil
    rigid = track_subsystem(c)
    rigid.initialize(0.0, {"ballast.b.x": np.zeros(n), "ballast.b.v": np.zeros(n)})
    eq = equivalent_track_subsystem(c)
    eq.initialize(0.0, {"foundation.b.x": np.zeros(n), "foundation.b.v": np.zeros(n)})
    assert abs(wheel(rigid) - coupled) > 0.5 * coupled  # the rigid step 1 misses the settlement
    assert abs(wheel(eq) - coupled) < 0.15 * coupled
    k, d = equivalent_foundation(c)
    shear_speed = c.foundation.soil_params().shear_wave_speed
    r = np.sqrt(c.foundation.footing_length * c.foundation.footing_width / np.pi)
    np.testing.assert_allclose(d / k, 0.85 * r / shear_speed)  # Lysmer's analog ratio
