"""Biggs' vehicle crossing a simply supported beam (Biggs 1964, *Introduction to Structural
Dynamics*, §8; Yang & Yau 1997, *J. Struct. Eng.* 123(11)): a coupling case beyond the track.

A two-DOF vehicle — a sprung mass (part ``body``) on a suspension spring–dashpot (group
``suspension``) over an unsprung mass (part ``wheel``) — rolls at constant speed over an
Euler–Bernoulli beam (the rail of :func:`~railcosim.model.track.rail_part`, part ``rail``, one
bay of ``span`` from x = 0 to x = span) on two end supports (group ``support``: stiff springs
to the ground under the end nodes, free rotations), the wheel on the beam through a Hertz
contact; the wheel is at x = 0 at t = 0.  Gravity loads the vehicle only (the beam starts
straight).  Displacements are positive downward, as everywhere in railcosim.

:data:`SPLITS` cuts it at the suspension (body | wheel, beam) or at the contact (body, wheel |
beam), in the form of :data:`railcosim.cosim.split.SPLITS` (upper parts, lower parts, group).
The default contact is soft (K_Hz = 2e9 N/m^1.5, a linearised 4e7 N/m, a tyre rather than a
steel wheel): with the rail's 92.86e9 the explicit contact split of this 20-element beam
chatters and diverges at H >= 0.1 ms.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from pydantic import Field

from .parameters import GRAVITY, Params, RailParams, TrackParams
from .system import GROUND, HertzContact, Part, SpringDamper, System, Tip
from .track import rail_part
from .vehicle import VEHICLE_KEY

SPLITS = {"suspension": (("body",), ("wheel", "rail"), "suspension"),
          "contact": (("body", "wheel"), ("rail",), "contact")}


class BiggsParams(Params):
    """The beam, the vehicle and the crossing (defaults: a 10 m steel beam, a 2.5 t vehicle
    whose suspension (5 Hz) lies below the beam's first frequency (11.5 Hz), at 20 m/s)."""

    span: float = Field(10.0, gt=0, le=10.0, description="beam span L [m]")
    elements: int = Field(20, ge=2, le=64, description="beam elements [-]")
    beam: RailParams = Field(default_factory=lambda: RailParams(
        young_modulus=210e9, area=0.05, second_moment=1e-3, density=7800.0))
    support_stiffness: float = Field(1e13, gt=0, le=1e16, description="end supports [N/m]")
    body_mass: float = Field(2000.0, gt=0, le=1e7, description="sprung mass M [kg]")
    wheel_mass: float = Field(500.0, gt=0, le=1e7, description="unsprung mass m [kg]")
    suspension_stiffness: float = Field(2e6, gt=0, le=1e12, description="k_s [N/m]")
    suspension_damping: float = Field(1e4, ge=0, le=1e9, description="c_s [N s/m]")
    hertz_constant: float = Field(2e9, gt=0, le=1e14, description="K_Hz [N/m^1.5]")
    speed: float = Field(20.0, gt=0, le=1e3, description="v [m/s]")

    @property
    def crossing_time(self) -> float:
        return self.span / self.speed

    def track(self) -> TrackParams:
        """The beam as a one-bay rail without self-weight."""
        return TrackParams(rail=self.beam, n_sleepers=2, sleeper_spacing=self.span,
                           elements_per_bay=self.elements, gravity=False)


def biggs_system(p: BiggsParams) -> System:
    """Parts ``body``, ``wheel``, ``rail``; groups ``suspension``, ``support``, the contact."""
    system = System()
    rail, geometry = rail_part(p.track())
    system.add_part(rail)
    system.rails[rail.name] = geometry
    for i, (name, m) in enumerate((("body", p.body_mass), ("wheel", p.wheel_mass))):
        zero = sp.csr_matrix((1, 1))
        system.add_part(Part(name, [name], sp.csr_matrix([[m]]), zero, zero,
                             np.array([m * GRAVITY]), np.array([VEHICLE_KEY + i])))
    system.springs.append(SpringDamper("suspension", 0, Tip("body", (0,), (1.0,)),
                                       Tip("wheel", (0,), (1.0,)), p.suspension_stiffness,
                                       p.suspension_damping))
    for i, node in enumerate((0, p.elements)):
        system.springs.append(SpringDamper("support", i, Tip("rail", (2 * node,), (1.0,)),
                                           GROUND, p.support_stiffness, 0.0))
    system.contacts.append(HertzContact(0, Tip("wheel", (0,), (1.0,)), "rail", 0.0, p.speed,
                                        p.hertz_constant))
    return system
