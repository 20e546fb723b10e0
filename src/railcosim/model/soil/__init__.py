"""3D finite element soil: homogeneous elastic hemisphere with absorbing boundary and rigid
sleeper footings (paper §2.1, §4.2)."""
from .mesh import Footprint, estimated_dofs, hemisphere_mesh, sleeper_footprints, soil_mesh
from .params import SOIL_PRESETS, SoilParams
from .subsystem import (
    SoilModel,
    SoilSubsystem,
    build_model,
    default_probes,
    soil_model,
    write_pvd,
    write_surface_vtu,
)

__all__ = [
    "SOIL_PRESETS",
    "Footprint",
    "SoilModel",
    "SoilParams",
    "SoilSubsystem",
    "build_model",
    "estimated_dofs",
    "default_probes",
    "hemisphere_mesh",
    "sleeper_footprints",
    "soil_mesh",
    "soil_model",
    "write_pvd",
    "write_surface_vtu",
]
