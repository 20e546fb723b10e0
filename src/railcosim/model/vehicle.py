"""Vehicles in 2D (vertical plane), minimal coordinates, downward-positive displacements.

* Single wheel: one DOF ``z_w``, weight ``m g``.
* Half-car: DOFs ``[z_car, z_bogie, pitch_bogie, z_wheel_front, z_wheel_rear]``; the bogie point
  above a wheel at ``+-a`` (``a`` = half wheelbase, front at ``+a``) moves by
  ``z_bogie + (+-a) * pitch`` (pitch positive nose-down). Primary springs join bogie points
  to wheels, the secondary spring joins the car to the bogie centre.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .parameters import GRAVITY, ContactParams, HalfCarParams, WheelParams
from .system import HertzContact, Part, SpringDamper, System, Tip

VEHICLE_KEY = 1e12  # vehicle DOFs are ordered after the track's


def _vehicle_part(labels: list[str], masses: list[float], gravity_masses: list[float]) -> Part:
    n = len(labels)
    zero = sp.csr_matrix((n, n))
    return Part("vehicle", labels, sp.diags(masses).tocsr(), zero, zero,
                np.asarray(gravity_masses, float) * GRAVITY, VEHICLE_KEY + np.arange(n))


def add_vehicle(system: System, vehicle: WheelParams | HalfCarParams, contact: ContactParams,
                x_front: float, speed: float) -> None:
    """Add the vehicle and its Hertz contact(s); the front wheel is at ``x_front`` at t = 0."""
    if isinstance(vehicle, WheelParams):
        system.add_part(_vehicle_part(["wheel"], [vehicle.mass], [vehicle.mass]))
        wheels = [(0, 0.0)]
    else:
        a = vehicle.axle_spacing / 2
        mc, mb, mw = vehicle.tuned_car_mass, vehicle.bogie_mass, vehicle.wheel_mass
        system.add_part(_vehicle_part(
            ["car", "bogie", "bogie_pitch", "wheel_front", "wheel_rear"],
            [mc, mb, vehicle.bogie_pitch_inertia, mw, mw], [mc, mb, 0.0, mw, mw]))
        system.springs.append(SpringDamper(
            "secondary", 0, Tip("vehicle", (0,), (1.0,)), Tip("vehicle", (1,), (1.0,)),
            vehicle.secondary_stiffness, vehicle.secondary_damping))
        for i, (arm, wheel_dof) in enumerate([(a, 3), (-a, 4)]):
            system.springs.append(SpringDamper(
                "primary", i, Tip("vehicle", (1, 2), (1.0, arm)),
                Tip("vehicle", (wheel_dof,), (1.0,)),
                vehicle.primary_stiffness, vehicle.primary_damping))
        wheels = [(3, 0.0), (4, -vehicle.axle_spacing)]
    for i, (dof, dx) in enumerate(wheels):
        system.contacts.append(HertzContact(
            i, Tip("vehicle", (dof,), (1.0,)), "rail", x_front + dx, speed, contact.hertz_constant))
