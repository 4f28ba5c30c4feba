"""Rigid bodies as equal-radius spheres on a cubic lattice.

A body (triangle mesh or primitive) becomes the spheres of radius ``r`` centred on the points of a
cubic lattice of spacing ``2 r`` that lie inside the solid. Each sphere stands for one lattice
cell of volume ``(2 r)**3``; mass, centre of mass and inertia are those of these cells
(:mod:`.mass`). The lattice is centred on the body's bounding box, so a thin body gets at least
its mid layer, and a box whose sides are whole multiples of ``2 r`` is represented exactly.

Inside test for meshes (after the paper's depth peeling, Everitt 2001): the lattice lines along
x, y and z are intersected with all triangles, and a lattice point is solid when, along each of
its three lines, it lies between the first entry and the last exit (the outermost crossings). So
a point is solid exactly when rays in all six axis directions hit the surface:

* material of a closed mesh is solid;
* enclosed cavities count as solid (the hollow teapot, its hollow handle, its spout bore), also
  when they open to the outside through a channel that no axis-parallel line runs through;
* concave pockets visible along an axis (the teapot's handle hole) stay empty; a pocket hidden
  from all six axis directions is filled (turning the teapot changes its filled volume by less
  than 0.4 %, and the bunny fills to its exact volume, see docs/discretization.md);
* only the outermost crossings matter, so meshes that are not watertight (open seams, holes
  inside the body, parts that merely touch, duplicate vertices, inconsistent winding) are filled
  robustly; a hole on the outer surface leaves empty exactly the lattice lines that pass through
  it (an open cup stays an open cup).

Lines through vertices or edges are resolved by symbolic perturbation with edges in canonical
order, so a line through a shared edge or vertex meets exactly one of the triangles around it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import trimesh

from .mass import check_positive_finite, lattice_cell_volume, lattice_mass_properties

LATTICE_CELL_LIMIT = 1 << 26
"""Most lattice cells [count] over a body's bounding box; a smaller radius is refused (memory, time)."""

_PAIR_BATCH = 1 << 20  # (triangle, lattice line) pairs tested per batch: bounds scratch memory


class MeshError(ValueError):
    """A mesh source that cannot become spheres: missing or unreadable file, no triangles,
    non-finite vertices, bad face indices, or a flat mesh that encloses no volume."""


@dataclass(frozen=True)
class SphereSet:
    """A rigid body as equal-radius spheres; each stands for a lattice cell of volume ``(2 radius)**3``."""

    centers: np.ndarray
    """Sphere centres [m], shape (sphere_count, 3), float64, in the body frame: origin at the centre
    of mass, axes those of the source mesh or primitive (not principal axes). Read-only."""
    radius: float
    """Sphere radius [m]; the lattice spacing is ``2 radius``."""
    mass: float
    """Body mass [kg]: density * sphere_count * (2 radius)**3."""
    inertia: np.ndarray
    """Inertia tensor about the centre of mass [kg m^2], shape (3, 3), float64, body axes. Read-only."""
    com_in_source: np.ndarray
    """Centre of mass [m], shape (3,), float64, in the source frame (mesh coordinates after
    ``scale``; primitives are centred on the origin). Read-only."""
    volume: float
    """Solid volume the spheres stand for [m^3]: sphere_count * (2 radius)**3."""

    @property
    def sphere_count(self) -> int:
        """Number of spheres."""
        return len(self.centers)


def spheres_from_mesh(
    source,
    radius: float,
    density: float,
    scale=(1.0, 1.0, 1.0),
    max_spheres: int | None = None,
) -> SphereSet:
    """Fill a triangle mesh with spheres (see the module docstring for the inside rule).

    Args:
        source: a mesh file path (str or os.PathLike, any format trimesh reads) or a trimesh.Trimesh.
        radius: sphere radius [m].
        density: material density [kg/m^3].
        scale: scale factors along the source x, y, z (or one factor) [-], applied before filling.
        max_spheres: most spheres accepted; None for no limit.

    Raises:
        MeshError: the source cannot be read or encloses no volume.
        ValueError: an argument is invalid (the message names it), the radius is too small for
            the lattice limit, or the body needs more than ``max_spheres`` spheres.
    """
    radius = check_positive_finite("radius", radius)
    density = check_positive_finite("density", density)
    scale = _positive_vector3("scale", scale)
    max_spheres = _check_max_spheres(max_spheres)
    vertices, faces, label = _load_triangles(source)
    vertices = vertices * scale
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    if np.any(hi - lo <= 0.0):
        flat_axis = "xyz"[int(np.argmin(hi - lo))]
        raise MeshError(f"{label}: mesh is flat (zero extent along {flat_axis}) and encloses no volume")
    axes = _lattice_axes(lo, hi, 2.0 * radius, label)
    solid = _enclosed_lattice_points(vertices, faces, axes)
    return _sphere_set(solid, axes, radius, density, max_spheres, label, _surface_centroid(vertices, faces))


def spheres_from_box(size, radius: float, density: float, max_spheres: int | None = None) -> SphereSet:
    """Fill a box centred on the origin with spheres.

    Args:
        size: full extents along x, y, z [m], shape (3,).
        radius: sphere radius [m].
        density: material density [kg/m^3].
        max_spheres: most spheres accepted; None for no limit.
    """
    half = 0.5 * _positive_vector3("size", size)
    radius, density, max_spheres = _check_common(radius, density, max_spheres)
    axes = _lattice_axes(-half, half, 2.0 * radius, "box")
    x, y, z = np.meshgrid(*axes, indexing="ij", sparse=True)
    solid = (np.abs(x) <= half[0]) & (np.abs(y) <= half[1]) & (np.abs(z) <= half[2])
    return _sphere_set(solid, axes, radius, density, max_spheres, "box", np.zeros(3))


def spheres_from_sphere(
    sphere_radius: float, radius: float, density: float, max_spheres: int | None = None
) -> SphereSet:
    """Fill a solid ball of radius ``sphere_radius`` [m] centred on the origin with spheres of ``radius`` [m].

    Args:
        sphere_radius: radius of the ball [m].
        radius: sphere radius [m].
        density: material density [kg/m^3].
        max_spheres: most spheres accepted; None for no limit.
    """
    ball = check_positive_finite("sphere_radius", sphere_radius)
    radius, density, max_spheres = _check_common(radius, density, max_spheres)
    half = np.full(3, ball)
    axes = _lattice_axes(-half, half, 2.0 * radius, "sphere")
    x, y, z = np.meshgrid(*axes, indexing="ij", sparse=True)
    solid = x**2 + y**2 + z**2 <= ball**2
    return _sphere_set(solid, axes, radius, density, max_spheres, "sphere", np.zeros(3))


def spheres_from_cylinder(
    cyl_radius: float, height: float, radius: float, density: float, max_spheres: int | None = None
) -> SphereSet:
    """Fill a solid cylinder centred on the origin, axis along z, with spheres.

    Args:
        cyl_radius: cylinder radius [m].
        height: cylinder length along z [m].
        radius: sphere radius [m].
        density: material density [kg/m^3].
        max_spheres: most spheres accepted; None for no limit.
    """
    cylinder = check_positive_finite("cyl_radius", cyl_radius)
    half_height = 0.5 * check_positive_finite("height", height)
    radius, density, max_spheres = _check_common(radius, density, max_spheres)
    half = np.array([cylinder, cylinder, half_height])
    axes = _lattice_axes(-half, half, 2.0 * radius, "cylinder")
    x, y, z = np.meshgrid(*axes, indexing="ij", sparse=True)
    solid = (x**2 + y**2 <= cylinder**2) & (np.abs(z) <= half_height)
    return _sphere_set(solid, axes, radius, density, max_spheres, "cylinder", np.zeros(3))


_SHAPE_BUILDERS = {
    "mesh": (spheres_from_mesh, {"source"}, {"scale"}),
    "box": (spheres_from_box, {"size"}, set()),
    "sphere": (spheres_from_sphere, {"sphere_radius"}, set()),
    "cylinder": (spheres_from_cylinder, {"cyl_radius", "height"}, set()),
}


def spheres_from_shape(
    shape: str, radius: float, density: float, max_spheres: int | None = None, **params
) -> SphereSet:
    """Dispatch by shape name, e.g. from a scene file: ``spheres_from_shape("box", 0.05, 500.0, size=(1, 1, 1))``.

    Shapes and their parameters: ``mesh`` (source, optional scale), ``box`` (size), ``sphere``
    (sphere_radius), ``cylinder`` (cyl_radius, height). Unknown shapes and missing or unknown
    parameters raise ValueError naming them.
    """
    if shape not in _SHAPE_BUILDERS:
        raise ValueError(f"shape must be one of {sorted(_SHAPE_BUILDERS)}, got {shape!r}")
    builder, required, optional = _SHAPE_BUILDERS[shape]
    missing = sorted(required - params.keys())
    unknown = sorted(params.keys() - required - optional)
    if missing:
        raise ValueError(f"shape {shape!r} needs parameter(s) {missing}")
    if unknown:
        raise ValueError(f"shape {shape!r} has unknown parameter(s) {unknown}")
    return builder(radius=radius, density=density, max_spheres=max_spheres, **params)


# -- argument checks ----------------------------------------------------------------------------


def _check_common(radius, density, max_spheres):
    return (
        check_positive_finite("radius", radius),
        check_positive_finite("density", density),
        _check_max_spheres(max_spheres),
    )


def _positive_vector3(name: str, value) -> np.ndarray:
    """A scalar or 3 values, each a positive finite number, as a float64 array of shape (3,)."""
    values = np.atleast_1d(np.asarray(value, dtype=object))
    if values.ndim != 1 or len(values) not in (1, 3):
        raise ValueError(f"{name} must be a positive number or 3 positive numbers, got {value!r}")
    numbers = [check_positive_finite(f"{name}[{i}]", v) for i, v in enumerate(values)]
    return np.broadcast_to(np.array(numbers, dtype=np.float64), (3,)).copy()


def _check_max_spheres(max_spheres):
    if max_spheres is None:
        return None
    if isinstance(max_spheres, bool) or not isinstance(max_spheres, (int, np.integer)) or max_spheres < 1:
        raise ValueError(f"max_spheres must be None or a positive integer, got {max_spheres!r}")
    return int(max_spheres)


# -- mesh input ---------------------------------------------------------------------------------


def _load_triangles(source) -> tuple[np.ndarray, np.ndarray, str]:
    """Vertices [m] (float64, (nv, 3)), faces (int64, (nf, 3)) and a label naming the source."""
    if isinstance(source, trimesh.Trimesh):
        label = str(source.metadata.get("file_name", "trimesh.Trimesh"))
        mesh = source
    elif isinstance(source, (str, os.PathLike)):
        label = os.fspath(source)
        mesh = _read_mesh_file(label)
    else:
        raise MeshError(f"mesh source must be a file path or a trimesh.Trimesh, got {type(source).__name__}")
    vertices = np.array(mesh.vertices, dtype=np.float64)
    faces = np.array(mesh.faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0 or len(vertices) == 0:
        raise MeshError(f"{label}: mesh is empty (no triangles)")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise MeshError(f"{label}: face indices outside 0..{len(vertices) - 1}")
    if not np.all(np.isfinite(vertices[faces])):
        raise MeshError(f"{label}: mesh has non-finite vertex coordinates (NaN or inf)")
    return vertices, faces, label


def _read_mesh_file(path: str) -> trimesh.Trimesh:
    if not os.path.exists(path):
        raise MeshError(f"{path}: mesh file not found")
    if not os.path.isfile(path):
        raise MeshError(f"{path}: not a file")
    try:
        # process=False keeps NaN vertices visible to the check above instead of dropping them
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise MeshError(f"{path}: cannot read mesh ({type(exc).__name__}: {exc})") from exc
    if not isinstance(mesh, trimesh.Trimesh):
        raise MeshError(f"{path}: file holds no triangle mesh")
    return mesh


def _surface_centroid(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted centroid of the triangles [m], shape (3,): where a too-small body's one sphere goes."""
    corners = vertices[faces]
    areas = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    if areas.sum() <= 0.0:
        return corners.reshape(-1, 3).mean(axis=0)
    return (areas[:, None] * corners.mean(axis=1)).sum(axis=0) / areas.sum()


# -- lattice ------------------------------------------------------------------------------------


def _lattice_axes(lo: np.ndarray, hi: np.ndarray, spacing: float, label: str) -> list[np.ndarray]:
    """Lattice point coordinates [m] along x, y, z, centred on the box [lo, hi].

    Per axis, round(extent / spacing) points (at least one) span the box, plus one point beyond
    each side, so every lattice point inside the box is included and an extent of k spacings
    holds exactly k points.
    """
    counts = np.maximum(np.rint((hi - lo) / spacing), 1.0) + 2.0
    cells = float(np.prod(counts))
    if cells > LATTICE_CELL_LIMIT:
        raise ValueError(
            f"radius={spacing / 2:g} is too small for {label}: its bounding box holds {cells:.3g} "
            f"lattice cells of (2 radius)^3, more than the limit of {LATTICE_CELL_LIMIT}"
        )
    centre = 0.5 * (lo + hi)
    return [centre[d] + (np.arange(int(n)) - (n - 1.0) / 2.0) * spacing for d, n in enumerate(counts)]


def _enclosed_lattice_points(vertices: np.ndarray, faces: np.ndarray, axes: list[np.ndarray]) -> np.ndarray:
    """Boolean grid, shape (len(axes[0]), len(axes[1]), len(axes[2])): point lies between the first
    and last surface crossing of its lattice line along each of x, y and z."""
    solid = np.ones([len(a) for a in axes], dtype=bool)
    for axis in range(3):
        across = ((axis + 1) % 3, (axis + 2) % 3)
        first, last = _outermost_crossings(vertices, faces, axis, axes[across[0]], axes[across[1]])
        along = axes[axis]
        between = (along >= first[..., None]) & (along <= last[..., None])
        solid &= np.moveaxis(between, (0, 1, 2), (across[0], across[1], axis))
    return solid


def _outermost_crossings(vertices, faces, axis: int, u: np.ndarray, v: np.ndarray):
    """First and last crossing [m] of the mesh with each lattice line parallel to ``axis``.

    The line (i, j) passes through (u[i], v[j]) in the plane of the axes (axis+1)%3, (axis+2)%3.
    Returns two arrays of shape (len(u), len(v)): the smallest and largest crossing coordinate
    along ``axis``, +inf and -inf where the line misses the mesh.
    """
    projected = vertices[:, [(axis + 1) % 3, (axis + 2) % 3]]
    depth = vertices[:, axis]
    first = np.full((len(u), len(v)), np.inf)
    last = np.full((len(u), len(v)), -np.inf)
    for tri, i, j in _candidate_pairs(projected, faces, u, v):
        t = _crossing_depth(projected, depth, faces[tri], np.stack([u[i], v[j]], axis=1))
        hit = ~np.isnan(t)
        np.minimum.at(first, (i[hit], j[hit]), t[hit])
        np.maximum.at(last, (i[hit], j[hit]), t[hit])
    return first, last


def _candidate_pairs(projected, faces, u, v):
    """Yield (triangle, i, j) index arrays of the lattice lines (u[i], v[j]) inside each
    triangle's projected bounding box (exact comparisons), in batches of bounded size."""
    corners = projected[faces]
    lo, hi = corners.min(axis=1), corners.max(axis=1)
    i0, i1 = np.searchsorted(u, lo[:, 0], side="left"), np.searchsorted(u, hi[:, 0], side="right")
    j0, j1 = np.searchsorted(v, lo[:, 1], side="left"), np.searchsorted(v, hi[:, 1], side="right")
    nj = j1 - j0
    counts = (i1 - i0) * nj
    starts = np.cumsum(counts) - counts
    first = 0
    while first < len(faces):
        stop = max(int(np.searchsorted(starts, starts[first] + _PAIR_BATCH)), first + 1)
        tri = np.repeat(np.arange(first, stop), counts[first:stop])
        offset = starts[first] + np.arange(len(tri)) - starts[tri]  # pair index within its triangle
        yield tri, i0[tri] + offset // nj[tri], j0[tri] + offset % nj[tri]
        first = stop


def _crossing_depth(projected, depth, tri_faces, points):
    """Coordinate along the line where the triangle crosses it [m], or NaN where the point
    (shape (k, 2), in the projection plane) lies outside the projected triangle."""
    sides, weights = [], []
    for corner in range(3):
        a = projected[tri_faces[:, (corner + 1) % 3]]
        b = projected[tri_faces[:, (corner + 2) % 3]]
        side, area = _side_of_edge(a, b, points)
        sides.append(side)
        weights.append(area)  # twice the area opposite `corner`: its barycentric weight
    inside = (sides[0] != 0) & (sides[0] == sides[1]) & (sides[1] == sides[2])
    weights = np.stack(weights, axis=1)
    corner_depth = depth[tri_faces]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (weights * corner_depth).sum(axis=1) / weights.sum(axis=1)
    # a sliver's weights are pure rounding: keep its crossing within the triangle's depth range
    t = np.clip(t, corner_depth.min(axis=1), corner_depth.max(axis=1))
    return np.where(inside, t, np.nan)


def _side_of_edge(a, b, p):
    """Side (+1 left, -1 right) of points p of the edge a -> b, and the doubled signed area (a, b, p).

    Ties (p on the edge's line) are broken by perturbing p by (eps, eps^2); the edge is evaluated
    in lexicographic order of its end points so both triangles sharing it see the same numbers.
    A side of 0 means a degenerate (zero-length) projected edge.
    """
    swap = (a[:, 0] > b[:, 0]) | ((a[:, 0] == b[:, 0]) & (a[:, 1] > b[:, 1]))
    first = np.where(swap[:, None], b, a)
    edge = np.where(swap[:, None], a, b) - first
    area = edge[:, 0] * (p[:, 1] - first[:, 1]) - edge[:, 1] * (p[:, 0] - first[:, 0])
    side = np.sign(area)
    side = np.where(side == 0, -np.sign(edge[:, 1]), side)
    side = np.where(side == 0, np.sign(edge[:, 0]), side)
    flip = np.where(swap, -1.0, 1.0)
    return side * flip, area * flip


# -- result -------------------------------------------------------------------------------------


def _sphere_set(solid, axes, radius, density, max_spheres, label, fallback_center) -> SphereSet:
    """Spheres at the solid lattice points; one sphere at ``fallback_center`` if none is solid."""
    count = int(np.count_nonzero(solid))
    if max_spheres is not None and count > max_spheres:
        raise ValueError(f"{label} at radius={radius:g} needs {count} spheres, more than max_spheres={max_spheres}")
    if count == 0:  # body thinner than the lattice: it still needs a collision sphere
        points = np.asarray(fallback_center, dtype=np.float64).reshape(1, 3)
    else:
        index = np.nonzero(solid)
        points = np.stack([axes[d][index[d]] for d in range(3)], axis=1)
    props = lattice_mass_properties(points, radius, density)
    return SphereSet(
        centers=_read_only(points - props.com),
        radius=radius,
        mass=props.mass,
        inertia=_read_only(props.inertia),
        com_in_source=_read_only(props.com),
        volume=len(points) * lattice_cell_volume(radius),
    )


def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array
