"""The two-step reference model (vehicle/track on a rigid foundation, then the soil)."""
from ..cosim.soil_run import run_two_step

__all__ = ["run_two_step"]
