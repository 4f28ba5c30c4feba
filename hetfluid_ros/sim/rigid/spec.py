"""What a user asks for when adding a rigid body (from a scene file, a ROS marker, a test)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

SHAPES = ("box", "sphere", "cylinder", "mesh")


@dataclass(frozen=True)
class BodySpec:
    """A rigid body request, validated on construction (ValueError names the bad field).

    Attributes:
        name: unique key, e.g. ``"ns/id"`` for a ROS marker; adding an existing name replaces it
        shape: one of 'box', 'sphere', 'cylinder', 'mesh'
        size: box: full extents (x, y, z) [m]; sphere: (radius,) [m]; cylinder: (radius, height) [m],
            axis along body z; mesh: scale factors (sx, sy, sz)
        mesh_path: file path of the mesh (shape 'mesh' only)
        position: centre of the shape's frame in the world [m], shape (3,)
        orientation: unit quaternion (x, y, z, w), shape (4,)
        linear_velocity: [m/s], shape (3,); angular_velocity: [rad/s], world frame, shape (3,)
        density: [kg/m^3]; static: never moves; friction: Coulomb coefficient; restitution: in (0, 1]
        sphere_radius: discretisation sphere radius [m]; None = the world's default
    """

    name: str
    shape: str
    size: tuple
    position: tuple = (0.0, 0.0, 0.0)
    orientation: tuple = (0.0, 0.0, 0.0, 1.0)
    linear_velocity: tuple = (0.0, 0.0, 0.0)
    angular_velocity: tuple = (0.0, 0.0, 0.0)
    density: float = 500.0
    static: bool = False
    friction: float = 0.5
    restitution: float = 0.5
    sphere_radius: float | None = None
    mesh_path: str | None = None
    extra: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError("name: must be a non-empty string")
        if self.shape not in SHAPES:
            raise ValueError(f"shape: must be one of {', '.join(SHAPES)}, got {self.shape!r}")
        want = {"box": 3, "sphere": 1, "cylinder": 2, "mesh": 3}[self.shape]
        size = _finite(self.size, "size", want)
        if np.any(size <= 0):
            raise ValueError(f"size: every entry must be positive, got {size.tolist()}")
        if self.shape == "mesh" and not self.mesh_path:
            raise ValueError("mesh_path: required for shape 'mesh'")
        object.__setattr__(self, "size", tuple(size.tolist()))
        for label in ("position", "linear_velocity", "angular_velocity"):
            object.__setattr__(self, label, tuple(_finite(getattr(self, label), label, 3).tolist()))
        q = _finite(self.orientation, "orientation", 4)
        norm = float(np.linalg.norm(q))
        if not 0.5 < norm < 2.0:
            raise ValueError(f"orientation: quaternion norm {norm:.3g} is not close to 1")
        object.__setattr__(self, "orientation", tuple((q / norm).tolist()))
        _check_range(self.density, "density", 1e-3, 1e6)
        _check_range(self.friction, "friction", 0.0, 10.0)
        _check_range(self.restitution, "restitution", 1e-3, 1.0)
        if self.sphere_radius is not None:
            _check_range(self.sphere_radius, "sphere_radius", 1e-5, 100.0)


def _finite(value, label, length) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{label}: expected {length} numbers, got {value!r}") from None
    if arr.shape != (length,):
        raise ValueError(f"{label}: expected {length} numbers, got {len(arr)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{label}: must be finite, got {arr.tolist()}")
    return arr


def _check_range(value, label, low, high):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{label}: expected a finite number, got {value!r}")
    if not low <= value <= high:
        raise ValueError(f"{label}: {value:g} is outside [{low:g}, {high:g}]")
