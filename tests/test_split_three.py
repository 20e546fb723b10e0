"""The split in three, vehicle | track | soil (``cosim.split = 'wheel_rail+sleeper_soil'``): the
contact and the ballast cut together, the master over three subsystems connected by name.

On the small mesh of test_soil_coupling (21 sleepers, soil radius 12 m) against the monolithic
vehicle/track/soil Newmark run at the same step (dt = 0.2 ms everywhere): the static start is
the monolithic one; iterated to convergence at H = dt the macro step is the monolithic Newmark
step (every cut element with both ends at t + H), so the runs agree to the iteration
tolerance, for Jacobi and Gauss–Seidel (vehicle, track, soil); explicit Gauss–Seidel converges
as H decreases, and the extra contact cut costs accuracy against the two-way sleeper/soil
co-simulation at the same H.
"""
import re

import numpy as np
import pytest

from helpers import case, shared_soil
from railcosim.reference.monolithic_soil import run_track_soil
from railcosim.runs.cosim import make_master
from railcosim.runs.sides import (
    three_guess,
    three_subsystems,
)
from test_soil_coupling import BASE, DT, cosim

# the soil: about 0.1 s per step on the shared machine; MKL on one thread (conftest.py)
pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("mkl_one_thread")]

T = 0.0064  # s: 32 steps of dt
THREE = ("cosim.split='wheel_rail+sleeper_soil'",)


def probe_sets(c):
    return (f"foundation.probes=[{{name='under', x={10 * c.track.sleeper_spacing}}}]",)


@pytest.fixture(scope="module")
def reference():
    """The monolithic run: soil displacement under sleeper 10 and the contact force."""
    c = case(*BASE, f"solver.t_end={T}")
    x = c.track.centred_sleeper_x
    model = shared_soil(c)
    ref = run_track_soil(c, model, [("under", float(x[10]), 0.0)], DT, T)
    return c, model, ref["soil_displacement"][:, 0], ref["contact_force"][:, 0]


def three(c0, H, *sets):
    """Soil displacement under sleeper 10, contact force, mean passes: the split in three."""
    c = case(*BASE, f"solver.t_end={T}", f"cosim.macro_step={H}", *THREE, *probe_sets(c0),
             *sets)
    subs = three_subsystems(c)
    master = make_master(c, subs)
    master.initialize(0.0, three_guess(c, subs))
    w, f, passes = [], [], []
    for k in range(int(round(T / H)) + 1):
        if k:
            passes.append(master.step(H).iterations)
        w.append(subs[2].record()["soil_displacement"][0])
        f.append(subs[0].record()["contact_force"][0])  # the vehicle holds the contact
    return np.array(w), np.array(f), np.mean(passes)


def error(w, ref, H):
    """Largest deviation from the monolithic run over its dynamic range (relative)."""
    r = ref[::int(round(H / DT))]
    return float(np.max(np.abs(w - r)) / np.ptp(ref))


@pytest.mark.parametrize("scheme, coupling, acceleration", [
    ("gauss_seidel", "X-T", "cosim.iterations.reuse=8"),  # diverged before the QR2 filter
    ("gauss_seidel", "X-X", "cosim.iterations.reuse=8"),
    ("jacobi", "X-T", "cosim.iterations.reuse=0")])
def test_iterated_split_in_three_is_monolithic(reference, scheme, coupling, acceleration):
    """Iterated with IQN-ILS to 1e-10 at H = dt: the static start and every step within 1e-6
    of the monolithic run's dynamic range (soil) and of the static wheel load (contact
    force), in at most 12 passes per macro step (measured: 5 to 8)."""
    c, _, w_ref, f_ref = reference
    w, f, passes = three(c, DT, f"cosim.scheme='{scheme}'", f"cosim.coupling='{coupling}'",
                         "cosim.iterations.max=40", "cosim.iterations.tolerance=1e-10",
                         acceleration)
    assert w[0] == pytest.approx(w_ref[0], rel=1e-9)
    assert error(w, w_ref, DT) < 1e-6
    assert np.max(np.abs(f[1:] - f_ref[1:])) < 1e-6 * c.static_wheel_load
    assert passes <= 12, passes


@pytest.fixture(scope="module")
def explicit(reference):
    """Explicit runs of the split in three: {(scheme, H): (soil displacement, error)}."""
    c, model, w_ref, _ = reference
    out = {}
    for scheme in ("gauss_seidel", "jacobi"):
        for H in (DT, 2 * DT, 4 * DT):
            w = three(c, H, f"cosim.scheme='{scheme}'")[0]
            out[scheme, H] = w, error(w, w_ref, H)
    return out


def test_explicit_split_in_three(explicit):
    """Explicit (X-T, 'exchange'): Gauss–Seidel's error against the monolithic run grows with
    H and is below 5 % of the dynamic range at H = dt (measured: 2.5 %, 11 %, 69 % at
    H = 0.2, 0.4, 0.8 ms); explicit Jacobi chatters at the contact cut (the W/R X-T Jacobi
    instability: measured 20 %, 48 %, 85 %; with 'held' 101 %, 76 %, 23 %, what 'exchange'
    gave while the master evaluated the vehicle's contact force before passing it the track's
    rail kinematics), far less accurate than Gauss–Seidel at H = dt (8x)."""
    e = [explicit["gauss_seidel", H][1] for H in (DT, 2 * DT, 4 * DT)]
    assert e[0] < e[1] < e[2], e
    assert e[0] < 0.05, e
    assert all(explicit["jacobi", H][1] > 0.1 for H in (DT, 2 * DT, 4 * DT))
    assert explicit["jacobi", DT][1] > 5 * explicit["gauss_seidel", DT][1]


def test_against_two_way_soil_cosimulation(reference, explicit):
    """At H = dt the two-way sleeper/soil Gauss–Seidel run is closer to the monolithic one than
    the split in three (the contact cut adds its coupling error), and the two co-simulations
    agree within twice the three-way's error (measured: 0.9 %, 2.5 %, 3.4 % apart)."""
    c, model, w_ref, _ = reference
    x = c.track.centred_sleeper_x
    w2 = cosim((c, x, model, [("under", float(x[10]), 0.0)], None), DT, "gauss_seidel", t_end=T)
    w3, e3 = explicit["gauss_seidel", DT]  # the explicit test's run
    e2 = error(w2, w_ref, DT)
    assert e2 < e3
    assert np.max(np.abs(w3 - w2)) / np.ptp(w_ref) < 2 * e3


def test_run_from_the_command_line(tmp_path):
    """`railcosim run` of the shipped case split in three (2 ms of it): completed, the
    coupling variables of both cuts recorded along their dimensions, the micro-steps of the
    three subsystems, the contact force about the static wheel load."""
    from typer.testing import CliRunner

    from railcosim.cli import app
    from railcosim.io.results import open_result

    out = tmp_path / "three.nc"
    sets = ("solver.t_end=0.002", "output.snapshot_times=[]", "solver.dt=2e-5",
            "cosim.check_stability=false")  # its 2 x 200 macro steps: test_stability_three
    res = CliRunner().invoke(app, ["run", "beyond/wheel_medium_three_GS", "-o", str(out),
                                   "--no-plot", *[a for s in sets for a in ("--set", s)]])
    assert res.exit_code == 0, res.output
    with open_result(out) as ds:
        assert ds.attrs["status"] == "completed"
        assert "wheel_rail+sleeper_soil" in ds.attrs["cosim"]
        assert ds["coupling_contact_force"].dims[1:] == ("contact",)
        assert ds["coupling_ballast_force"].shape[1:] == (21,)
        assert {f"micro_steps_{s}" for s in ("vehicle", "track", "soil")} <= set(ds)
        f = ds["contact_force"].values
        assert np.all(np.abs(f / 98_100 - 1) < 0.2), f


@pytest.mark.parametrize("sets, words", [
    (("cosim.coupling='T-X'",), "cosim.coupling: with split 'wheel_rail+sleeper_soil'"),
    (("cosim.processes=true",), "runs its three subsystems in this process"),
    (("foundation.type='rigid'",), "'wheel_rail+sleeper_soil' needs foundation.type = 'soil'")])
def test_case_validation(sets, words):
    from railcosim.errors import CaseError
    with pytest.raises(CaseError, match=re.escape(words)):
        case(*BASE, *THREE, *sets)


@pytest.mark.parametrize("command", ["serve", "fmu"])
def test_two_sided_commands_refuse_three(tmp_path, command):
    """`serve` and `fmu` take one side of a split in two: one line, exit code 2."""
    from typer.testing import CliRunner

    from railcosim.cli import app

    args = [command, "beyond/wheel_medium_three_GS", "--side", "upper"]
    res = CliRunner().invoke(app, args + (["-o", str(tmp_path / "x.fmu")] if command == "fmu"
                                          else []))
    assert res.exit_code == 2 and "three subsystems" in res.output and "Traceback" not in \
        res.output, res.output
