"""Small builders shared by the tests (public API only)."""
from __future__ import annotations

from railcosim.io.case import load_case
from railcosim.model.assembly import assemble
from railcosim.model.build import build_system


def case(*overrides: str):
    return load_case(None, list(overrides))


def shared_soil(c):
    """The meshed and assembled soil of case ``c``, as the runs get it: built once per test
    session (the tests' own on-disk cache, conftest.py) and shared with the runs on it."""
    from railcosim.runs.sides import _soil_model
    return _soil_model(c.foundation.soil_params(), tuple(c.track.centred_sleeper_x))


def track_with_force(*overrides: str):
    """Rail + sleepers of a case, loaded by the (cut) contact force as a prescribed input."""
    c = case(*overrides)
    system = build_system(c)
    return c, system, assemble(system, ["rail", "sleepers"], {"contact": "T"})


def rail_w(s, x):
    """Rail deflections (w DOFs) in node order."""
    return x[s.dofs("rail")[0::2]]


def energy(s, x, v):
    return 0.5 * v @ (s.M @ v) + 0.5 * x @ (s.K @ x)
