"""3D finite element soil: homogeneous elastic hemisphere with absorbing boundary and rigid
sleeper footings (paper §2.1, §4.2)."""
from .mesh import Footprint, estimated_dofs, hemisphere_mesh, sleeper_footprints, soil_mesh
from .model import SoilModel, build_model, default_probes, soil_model
from .params import SOIL_PRESETS, SoilParams

__all__ = [
    "SOIL_PRESETS",
    "Footprint",
    "SoilModel",
    "SoilParams",
    "build_model",
    "estimated_dofs",
    "default_probes",
    "hemisphere_mesh",
    "sleeper_footprints",
    "soil_mesh",
    "soil_model",
]
