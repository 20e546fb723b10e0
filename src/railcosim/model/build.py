"""Build the mechanical :class:`System` of a case (vehicle + track on the rigid foundation)."""
from __future__ import annotations

from .system import System
from .track import add_track
from .vehicle import add_vehicle


def build_system(case) -> System:
    """Vehicle, rail, sleepers, railpads, ballast and Hertz contact(s) of ``case``."""
    system = System()
    add_track(system, case.track)
    add_vehicle(system, case.vehicle, case.contact, case.x_front_at_zero, case.motion.speed)
    return system
