"""Co-simulation approaches the monolithic solution; zero-order-hold coupling is first order."""
import numpy as np
import pytest

from helpers import case
from railcosim.cosim.master import Master
from railcosim.integrate.newmark import Newmark
from railcosim.model.build import build_system
from railcosim.runs.monolithic import monolithic_static
from railcosim.runs.sides import build_sides, integration_order

T, DT = 0.01, 1e-6


def monolithic_rail(*sets):
    """Rail deflection at T of the monolithic run (dt = DT) of the default case with ``sets``."""
    system = build_system(case(f"solver.dt={DT}", *sets))
    s, x0, f0 = monolithic_static(system)
    nm = Newmark(s, DT)
    nm.set_state(0, x0, 0 * x0, 0 * x0, f0)
    nm.advance(T)
    return nm.x[s.dofs("rail")[0::2]]


@pytest.fixture(scope="module")
def reference():
    return monolithic_rail()


def rail_error(ref, H, *sets):
    c = case(f"solver.dt={DT}", "solver.method='cosim'", f"cosim.macro_step={H}", *sets)
    subs = integration_order(c, *build_sides(c))
    master = Master(subs, c.cosim.scheme, c.cosim.feedthrough)
    master.initialize(0.0)
    for _ in range(int(round(T / H))):
        master.step(H)
    rail = {**subs[1].snapshot(), **subs[0].snapshot()}["rail_deflection"]
    return np.max(np.abs(rail - ref)) / np.max(np.abs(ref))


CONFIGS = [
    ("cosim.split='wheel_rail'", "cosim.coupling='X-X'"),
    ("cosim.split='wheel_rail'", "cosim.coupling='X-T'"),
    ("cosim.split='rail_sleeper'", "cosim.coupling='X-X'"),
    ("cosim.split='rail_sleeper'", "cosim.coupling='X-T'"),
    ("cosim.split='wheel_rail'", "cosim.coupling='X-T'", "cosim.scheme='gauss_seidel'"),
    ("cosim.split='wheel_rail'", "cosim.coupling='X-T'", "cosim.scheme='gauss_seidel'",
     "cosim.first='lower'"),
    ("cosim.split='wheel_rail'", "cosim.coupling='T-X'"),
]


@pytest.mark.parametrize("sets", CONFIGS)
def test_error_first_order_in_macro_step(reference, sets):
    """Errors at H = 1e-5, 2e-5, 4e-5 s (micro-step 1e-6 s): ratio 2 per doubling (1.7..2.3);
    at H equal to the micro-step the error is below 1e-3 of the deflection."""
    errs = [rail_error(reference, H, *sets) for H in (1e-5, 2e-5, 4e-5)]
    ratios = [errs[1] / errs[0], errs[2] / errs[1]]
    assert all(1.7 < r < 2.3 for r in ratios), (errs, ratios)
    assert rail_error(reference, 1e-6, *sets) < min(1e-3, errs[0] / 3)


@pytest.mark.parametrize("split", ["wheel_rail", "rail_sleeper"])
def test_halfcar_cosim_approaches_monolithic(split):
    """Two wheels (two contacts, suspension in the upper subsystem): at H = micro-step the
    co-simulated rail deflection is within 1e-3 of the monolithic one."""
    err = rail_error(monolithic_rail("vehicle.type='halfcar'"), DT, "vehicle.type='halfcar'",
                     f"cosim.split='{split}'", "cosim.coupling='X-T'")
    assert err < 1e-3
