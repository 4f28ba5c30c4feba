"""Rigid bodies: sphere discretisation of meshes and primitives, mass properties."""

from .discretize import (
    LATTICE_CELL_LIMIT,
    MeshError,
    SphereSet,
    spheres_from_box,
    spheres_from_cylinder,
    spheres_from_mesh,
    spheres_from_shape,
    spheres_from_sphere,
)
from .mass import MassProperties, lattice_cell_volume, lattice_mass_properties

__all__ = [
    "LATTICE_CELL_LIMIT",
    "MassProperties",
    "MeshError",
    "SphereSet",
    "lattice_cell_volume",
    "lattice_mass_properties",
    "spheres_from_box",
    "spheres_from_cylinder",
    "spheres_from_mesh",
    "spheres_from_shape",
    "spheres_from_sphere",
]
