"""Build the mechanical :class:`System` of a case (vehicle + track on its foundation)."""
from __future__ import annotations

from .system import System
from .track import add_track
from .vehicle import add_vehicle


def build_system(case, foundation: str | None = None) -> System:
    """Vehicle, rail, sleepers, railpads, ballast and Hertz contact(s) of ``case``.

    ``foundation="soil"`` ties the ballast to the footings of an external soil part instead of
    the rigid ground.
    """
    system = System()
    add_track(system, case.track, foundation)
    add_vehicle(system, case.vehicle, case.contact, case.x_front_at_zero, case.motion.speed)
    return system
