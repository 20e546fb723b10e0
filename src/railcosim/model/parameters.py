"""Physical parameters of vehicles and track (SI units), with the paper's values as defaults.

These pydantic models are both the in-code parameter holders and the schema of the case files
(``railcosim.io.case``): one definition, validated before any computation.

Defaults: Olivier, Verlinden & Kouroussis (2020), *Multibody Syst. Dyn.*, Table 1 and §2.1;
suspension values from Kouroussis, Verlinden & Conti (2012), *Veh. Syst. Dyn.* 50(4).
Vehicle masses the paper does not give are typical per-rail (half-vehicle) values of a
high-speed passenger car (Zhai, *Vehicle–Track Coupled Dynamics*, Springer 2020, Table 2.1:
wheelset 2 t, bogie frame 3.2 t with pitch inertia 3.2 t m^2, bogie wheelbase 2.5 m), halved
because the 2D model carries one rail.
"""
from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

GRAVITY = 9.81  # m/s^2


class Params(BaseModel):
    """Base: unknown keys, infinities and NaN are errors, values are immutable; every number
    has a finite range (wide physical bounds: outside them a run overflows or cannot start)."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True,
                              allow_inf_nan=False)


class RailParams(Params):
    """Euler–Bernoulli rail (Table 1)."""

    young_modulus: float = Field(210e9, ge=1e6, le=1e13, description="Young's modulus E_r [Pa]")
    area: float = Field(63.8e-4, ge=1e-6, le=1.0, description="cross-section A_r [m^2]")
    second_moment: float = Field(1987.8e-8, ge=1e-12, le=1.0,
                                 description="second moment of area I_r [m^4]")
    density: float = Field(7800.0, ge=1.0, le=1e5, description="density rho_r [kg/m^3]")

    @property
    def EI(self) -> float:
        return self.young_modulus * self.second_moment

    @property
    def mass_per_length(self) -> float:
        return self.density * self.area


class TrackParams(Params):
    """Discretely supported track: rail on railpads, sleepers (masses) on ballast."""

    rail: RailParams = Field(default_factory=RailParams)
    n_sleepers: int = Field(81, ge=2, le=100_000, description="number of sleepers [-]")
    sleeper_spacing: float = Field(0.6, ge=0.05, le=10.0, description="sleeper spacing [m]")
    elements_per_bay: int = Field(2, ge=1, le=64, description="rail elements between sleepers [-]")
    sleeper_mass: float = Field(90.84, ge=1e-3, le=1e5, description="sleeper mass (one rail) [kg]")
    railpad_stiffness: float = Field(180e6, ge=1.0, le=1e12,
                                     description="railpad stiffness k_p [N/m]")
    railpad_damping: float = Field(28e3, ge=0, le=1e9, description="railpad damping d_p [N s/m]")
    ballast_stiffness: float = Field(25.5e6, ge=1.0, le=1e12,
                                     description="ballast stiffness k_b [N/m]")
    ballast_damping: float = Field(40e3, ge=0, le=1e9, description="ballast damping d_b [N s/m]")
    gravity: bool = Field(True, description="self-weight of rail and sleepers")

    @property
    def length(self) -> float:
        """Rail length (m): from the first to the last sleeper (free ends)."""
        return (self.n_sleepers - 1) * self.sleeper_spacing

    @property
    def element_length(self) -> float:
        return self.sleeper_spacing / self.elements_per_bay

    @property
    def centred_sleeper_x(self) -> np.ndarray:
        """Sleeper positions from the middle of the track (the soil kernel's centre) [m]."""
        return np.arange(self.n_sleepers) * self.sleeper_spacing - self.length / 2


class ContactParams(Params):
    """Non-linear Hertz wheel/rail contact, f = K_Hz delta^(3/2) for delta > 0."""

    hertz_constant: float = Field(92.86e9, ge=1e6, le=1e14, description="K_Hz [N/m^1.5]")


class WheelParams(Params):
    """Single wheel: one vertical DOF, loaded by its weight (paper §2.1)."""

    type: Literal["wheel"] = "wheel"
    mass: float = Field(10_000.0, ge=1e-3, le=1e6, description="wheel mass (its weight loads the "
                        "rail) [kg]")

    @property
    def static_wheel_load(self) -> float:
        """Static load of the wheel on the rail, m g [N]."""
        return self.mass * GRAVITY


class HalfCarParams(Params):
    """Half-car: two wheels, a bogie (bounce + pitch) and a part of the car body (bounce).

    ``car_mass = None`` tunes the car mass so that each wheel's static load equals
    ``wheel_load``: ``m_car = 2 wheel_load / g - m_bogie - 2 m_wheel``.
    """

    type: Literal["halfcar"] = "halfcar"
    wheel_mass: float = Field(1000.0, ge=1e-3, le=1e6, description="half wheelset mass [kg]")
    bogie_mass: float = Field(1600.0, ge=1e-3, le=1e6, description="half bogie frame mass [kg]")
    bogie_pitch_inertia: float = Field(1600.0, ge=1e-3, le=1e7,
                                       description="bogie pitch inertia [kg m^2]")
    axle_spacing: float = Field(2.5, ge=0.1, le=50.0, description="bogie wheelbase [m]")
    primary_stiffness: float = Field(6e6, ge=1.0, le=1e12, description="k1 per wheel [N/m]")
    primary_damping: float = Field(0.5e3, ge=0, le=1e9, description="d1 per wheel [N s/m]")
    secondary_stiffness: float = Field(0.5e6, ge=1.0, le=1e12, description="k2 [N/m]")
    secondary_damping: float = Field(30e3, ge=0, le=1e9, description="d2 [N s/m]")
    wheel_load: float = Field(10_000.0 * GRAVITY, ge=10.0, le=1e7,
                              description="static load per wheel [N]")
    car_mass: float | None = Field(None, ge=1e-3, le=1e7,
                                   description="car body part mass [kg]; none: tuned")

    @property
    def tuned_car_mass(self) -> float:
        if self.car_mass is not None:
            return self.car_mass
        m = 2 * self.wheel_load / GRAVITY - self.bogie_mass - 2 * self.wheel_mass
        if m <= 0:
            raise ValueError(
                f"vehicle.wheel_load: {self.wheel_load:g} N is too small for the wheel and bogie "
                f"masses (tuned car mass {m:.1f} kg <= 0; allowed: wheel_load > "
                f"{self.wheel_load - m * GRAVITY / 2:g} N, or give vehicle.car_mass)")
        return m

    @property
    def static_wheel_load(self) -> float:
        """Static load of each wheel, g (m_car + m_bogie + 2 m_wheel) / 2 [N] (``wheel_load``
        when the car mass is tuned)."""
        return GRAVITY * (self.tuned_car_mass + self.bogie_mass + 2 * self.wheel_mass) / 2

    @model_validator(mode="after")
    def _positive_car_mass(self) -> "HalfCarParams":
        self.tuned_car_mass  # noqa: B018 (raises ValueError when not positive)
        return self
