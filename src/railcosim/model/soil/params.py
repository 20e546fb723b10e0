"""Parameters of the homogeneous linear elastic soil (paper §2.1: rho = 1540 kg/m3, nu = 0.25,
beta = 0.0004 s; soft / medium / stiff soils of E = 10 / 155 / 750 MPa)."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class SoilParams:
    """Soil material, geometry and discretisation (SI units).

    Attributes
    ----------
    young_modulus : float
        E [Pa].
    poisson_ratio : float
        nu [-], 0 <= nu < 0.5.
    density : float
        rho [kg/m3].
    rayleigh_beta : float
        Stiffness-proportional Rayleigh damping C = beta K [s].
    radius : float
        Radius of the hemispherical kernel [m], centred at the origin (track along x through it).
    target_frequency : float
        Highest frequency to resolve [Hz]; far-field element size h = c_s / (f * n_per_wavelength).
    elements_per_wavelength : float
        Elements per shear wavelength at ``target_frequency`` (about 10 for P1, 5 for P2).
    element_order : int
        1 (linear) or 2 (quadratic) tetrahedra.
    symmetry : bool
        Model only y >= 0 with u_y = 0 on the plane y = 0 (the track centreline).
    footing_length : float
        Sleeper length across the track (y) [m]; the whole sleeper, halved when ``symmetry``.
    footing_width : float
        Sleeper width along the track (x) [m].
    track_element_size : float or None
        Element size at the track [m]; None: min(h_far, footing_width / 2).
    size_growth : float
        Growth rate dh/dd of the element size with the distance d from the track [-].
    boundary_spring_normal, boundary_spring_tangential : float
        Dimensionless factors a_N, a_T of the boundary springs k = a G / R per unit area
        (viscous-spring boundary, Deeks & Randolph 1994); 0 disables them.
    """

    young_modulus: float
    poisson_ratio: float = 0.25
    density: float = 1540.0
    rayleigh_beta: float = 4.0e-4
    radius: float = 30.0
    target_frequency: float = 40.0
    elements_per_wavelength: float = 6.0
    element_order: int = 1
    symmetry: bool = True
    footing_length: float = 2.6
    footing_width: float = 0.25
    track_element_size: float | None = None
    size_growth: float = 0.25
    boundary_spring_normal: float = 2.0
    boundary_spring_tangential: float = 1.0

    def __post_init__(self):
        positive = ("young_modulus", "density", "radius", "target_frequency",
                    "elements_per_wavelength", "footing_length", "footing_width", "size_growth")
        for name in positive:
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"SoilParams.{name}: must be finite and > 0, got {value!r}")
        checks = {
            "poisson_ratio": 0.0 <= self.poisson_ratio < 0.5,
            "rayleigh_beta": 0.0 <= self.rayleigh_beta < 1.0,
            "boundary_spring_normal": self.boundary_spring_normal >= 0.0,
            "boundary_spring_tangential": self.boundary_spring_tangential >= 0.0,
        }
        ranges = {"poisson_ratio": "[0, 0.5)", "rayleigh_beta": "[0, 1) s",
                  "boundary_spring_normal": ">= 0", "boundary_spring_tangential": ">= 0"}
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"SoilParams.{name}: must be in {ranges[name]}, "
                                 f"got {getattr(self, name)!r}")
        if self.element_order not in (1, 2):
            raise ValueError("SoilParams.element_order: must be 1 or 2, "
                             f"got {self.element_order!r}")
        if self.track_element_size is not None and not self.track_element_size > 0:
            raise ValueError("SoilParams.track_element_size: must be > 0 or None, "
                             f"got {self.track_element_size!r}")
        if self.footing_length >= self.radius or self.footing_width >= self.radius:
            raise ValueError(f"SoilParams.footing_length: {self.footing_length:g} m and "
                             f"footing_width {self.footing_width:g} m must be smaller than "
                             f"radius = {self.radius:g} m")

    def check_sleepers(self, sleeper_x) -> None:
        """``ValueError`` unless the footings at ``sleeper_x`` [m] lie inside the kernel,
        hypot(|x| + footing_width, footing_length) < radius, and do not overlap."""
        x = np.sort(np.asarray(sleeper_x, float))
        reach = float(np.max(np.hypot(np.abs(x) + self.footing_width, self.footing_length)))
        if not reach < self.radius:
            raise ValueError(f"radius: {self.radius:g} m must exceed {reach:.4g} m, the distance "
                             "from the kernel's centre to the farthest footing corner (allowed: "
                             f"radius > {reach:.4g} m, or a shorter track)")
        gap = float(np.min(np.diff(x))) if len(x) > 1 else np.inf
        if not self.footing_width < gap:
            raise ValueError(f"footing_width: {self.footing_width:g} m must be smaller than the "
                             f"sleeper spacing {gap:g} m (allowed: footings that do not overlap)")

    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + nu)) [Pa]."""
        return self.young_modulus / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def lame_lambda(self) -> float:
        """lambda = E nu / ((1 + nu)(1 - 2 nu)) [Pa]."""
        nu = self.poisson_ratio
        return self.young_modulus * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))

    @property
    def shear_wave_speed(self) -> float:
        """c_s = sqrt(G / rho) [m/s]."""
        return float(np.sqrt(self.shear_modulus / self.density))

    @property
    def pressure_wave_speed(self) -> float:
        """c_p = sqrt((lambda + 2 G) / rho) [m/s]."""
        return float(np.sqrt((self.lame_lambda + 2.0 * self.shear_modulus) / self.density))

    @property
    def far_element_size(self) -> float:
        """h_far = c_s / (f_target * n_per_wavelength) [m]."""
        return self.shear_wave_speed / (self.target_frequency * self.elements_per_wavelength)

    @property
    def near_element_size(self) -> float:
        """Element size at the track [m]."""
        if self.track_element_size is not None:
            return min(self.track_element_size, self.far_element_size)
        return min(self.far_element_size, 0.5 * self.footing_width)

    @property
    def load_factor(self) -> float:
        """Soil force per one-rail ballast force: 1 (half sleeper, symmetry), else 2."""
        return 1.0 if self.symmetry else 2.0

    def with_(self, **changes) -> SoilParams:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


SOIL_PRESETS: dict[str, SoilParams] = {
    "soft": SoilParams(young_modulus=10.0e6),
    "medium": SoilParams(young_modulus=155.0e6),
    "stiff": SoilParams(young_modulus=750.0e6),
}
