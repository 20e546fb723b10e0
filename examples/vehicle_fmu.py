"""A foreign vehicle model as an FMI 2.0 co-simulation FMU: the single wheel, written with
pythonfmu alone (no railcosim), to run on railcosim's track.

    python -m pythonfmu build -f examples/vehicle_fmu.py --handle-state --serialize-state
    railcosim run paper/wheel_rigid_cosim_WR_XT_J --set "cosim.coupling='T-X'" \
        --set "cosim.upper.fmu='SingleWheel.fmu'" \
        --set "cosim.upper.fmu_map={F='contact.force', z='contact.a.x'}" \
        --set output.checkpoint_interval=0 -o wheel_fmu.nc

Model: a wheel of mass ``m`` loaded by its weight and the contact force ``F`` (input, N,
compression positive), ``m z'' = m g - F``, ``z`` (output) its displacement (m, positive
downward, from the unloaded geometry), starting at rest at ``z0``.  Micro-steps of at most ``dt``
by Newmark's average-acceleration rule with the force held over the communication step.
The defaults are the paper's single wheel (10 t) and ``z0`` its static position on the
paper's track; change them in ``__init__`` or with pythonfmu's ``newargs``.
"""
import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class SingleWheel(Fmi2Slave):
    author = "railcosim example"
    description = "single wheel (mass under gravity and a contact force), positive downward"

    def __init__(self, mass=10000.0, z0=1.7600719956637758e-3, dt=1e-6, g=9.81, **kwargs):
        super().__init__(**kwargs)
        self.mass, self.z0, self.dt, self.g = mass, z0, dt, g
        self.F = mass * g  # N: the static contact force
        self.z, self.v, self.a = z0, 0.0, 0.0
        for name in ("mass", "z0", "dt", "g"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.fixed))
        self.register_variable(Real("F", causality=Fmi2Causality.input))
        self.register_variable(Real("z", causality=Fmi2Causality.output))
        for name in ("v", "a"):  # the rest of the state (get/set FMU state)
            self.register_variable(Real(name, causality=Fmi2Causality.local))

    def exit_initialization_mode(self):
        self.z, self.v = self.z0, 0.0
        self.a = self.g - self.F / self.mass

    def do_step(self, current_time, step_size):
        n = max(math.ceil(step_size / self.dt - 1e-9), 1)
        h = step_size / n
        a1 = self.g - self.F / self.mass
        for _ in range(n):
            self.z += h * self.v + 0.25 * h * h * (self.a + a1)
            self.v += 0.5 * h * (self.a + a1)
            self.a = a1
        return math.isfinite(self.z)
