"""The Lysmer-Kuhlemeyer dashpots take the energy of a pulse out of the kernel.

Half-sine ballast force (100 kN, 10 ms) on a centred 0.5 m x 1 m footing, R = 8 m, E = 155 MPa,
no Rayleigh damping.  The pulse leaves the kernel within about 3 R / c_s = 0.12 s.  Measured
(HHT, H = 0.5 ms): E(0.1 s) / E_max = 0.4 % with dashpots, 77 % without; explicit central
differences (lumped mass, no numerical damping) 15 % at 0.1 s and 5 % at 0.2 s.
"""
import dataclasses

import numpy as np
import pytest

from railcosim.cosim.soil import SoilSubsystem
from railcosim.model.soil import SOIL_PRESETS, soil_model

pytestmark = pytest.mark.usefixtures("mkl_one_thread")  # conftest.py

PARAMS = SOIL_PRESETS["medium"].with_(radius=8.0, target_frequency=50.0, rayleigh_beta=0.0,
                                      footing_width=0.5, footing_length=1.0, size_growth=0.3)
H = 5e-4


@pytest.fixture(scope="module")
def model():
    return soil_model(PARAMS, [0.0])


def energy_history(model, method, steps):
    soil = SoilSubsystem(PARAMS, [0.0], probes=[("centre", 0.0, 0.0)], model=model,
                         method=method)
    soil.initialize(0.0, {"ballast_force": np.zeros(1)})
    energy = np.empty(steps)
    for k in range(steps):
        t = k * H
        force = 1e5 * np.sin(np.pi * t / 0.01) if t < 0.01 else 0.0
        soil.set_inputs({"ballast_force": np.array([force])})
        soil.do_step(t, H)
        energy[k] = soil.energy()
    return energy / energy.max()


def test_dashpots_absorb(model):
    assert energy_history(model, "hht", 200)[-1] < 0.01


def test_without_dashpots_energy_stays(model):
    closed = dataclasses.replace(model, C=0 * model.C)
    assert energy_history(closed, "hht", 200)[-1] > 0.5


def test_dashpots_absorb_explicit(model):
    assert energy_history(model, "explicit", 400)[-1] < 0.1
