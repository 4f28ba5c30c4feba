"""Mass properties of a body made of equal lattice cells.

Each sphere of radius ``r`` stands for one cell of a cubic lattice of spacing ``h = 2 r``, i.e. a
solid cube of side ``h`` and volume ``h**3`` centred on the sphere. The body's mass, centre of
mass and inertia tensor are those of that union of cubes: each cube contributes its own inertia
``m_c h**2 / 6`` (on the diagonal) plus the parallel-axis term of its offset from the centre of
mass. A box made of whole cells therefore has exactly the analytic box inertia.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def check_positive_finite(name: str, value) -> float:
    """Return ``value`` as a float, or raise ValueError naming ``name`` unless it is a finite number > 0."""
    if isinstance(value, bool):  # bool is an int subclass; True is not a length
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}") from None
    if not math.isfinite(number) or number <= 0.0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return number


def lattice_cell_volume(radius: float) -> float:
    """Volume [m^3] of the lattice cell one sphere of ``radius`` [m] stands for: ``(2 radius)**3``."""
    return (2.0 * check_positive_finite("radius", radius)) ** 3


@dataclass(frozen=True)
class MassProperties:
    """Rigid-body mass properties of a set of lattice cells."""

    mass: float
    """Total mass [kg]."""
    com: np.ndarray
    """Centre of mass [m], shape (3,), float64, in the frame of the given centres."""
    inertia: np.ndarray
    """Inertia tensor about the centre of mass [kg m^2], shape (3, 3), float64, axes of the given frame."""


def lattice_mass_properties(centers, radius: float, density: float) -> MassProperties:
    """Mass properties of solid cubic cells of side ``2 radius`` centred on ``centers``.

    Args:
        centers: cell (sphere) centres [m], shape (n, 3), n >= 1.
        radius: sphere radius [m]; the cell side is ``2 radius``.
        density: material density [kg/m^3].
    """
    points = np.asarray(centers, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"centers must have shape (n, 3) with n >= 1, got {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError("centers must be finite")
    side = 2.0 * check_positive_finite("radius", radius)
    cell_mass = check_positive_finite("density", density) * side**3
    mass = cell_mass * len(points)
    com = points.mean(axis=0)
    offsets = points - com
    own = len(points) * side**2 / 6.0  # sum of each cube's own inertia, per unit cell mass
    parallel_axis = np.sum(offsets * offsets) * np.eye(3) - offsets.T @ offsets
    inertia = cell_mass * (own * np.eye(3) + parallel_axis)
    return MassProperties(mass=mass, com=com, inertia=inertia)
