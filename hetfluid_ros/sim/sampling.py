"""Particle sampling of fluid blocks and static geometry (NumPy, host side).

Walls are sampled on the fluid's own lattice (spacing dx, first layer dx/2 outside the wall
face, as many layers as the kernel radius needs) so that a wall looks to the fluid like frozen
fluid; such samples get the fluid particle's mass as their boundary volume psi. Meshes get one
surface layer, whose psi follows Akinci et al. 2012 (computed in :mod:`boundary`).
"""

from __future__ import annotations

import math

import numpy as np


def _axis_fill(lo: float, hi: float, spacing: float) -> np.ndarray:
    """Cell-centred coordinates filling [lo, hi] with the spacing stretched to fit exactly."""
    n = max(1, int(round((hi - lo) / spacing)))
    step = (hi - lo) / n
    return lo + (np.arange(n) + 0.5) * step


def _grid(xs, ys, zs) -> np.ndarray:
    g = np.meshgrid(xs, ys, zs, indexing="ij")
    return np.stack([a.ravel() for a in g], axis=1)


def layer_count(spacing: float, thickness: float) -> int:
    return max(1, int(math.ceil(thickness / spacing - 1e-9)))


FIT_TOLERANCE = 1e-3
"""[spacings] a fluid extent this close below a whole number of spacings still holds that many:
0.1 / (0.1 / 15) is 14.999999999999998 in floating point, and a spacing written to 7 digits
(0.146 / 12 as 0.0121667) leaves 11.99997 (the last cell then overhangs by at most 0.05% of a spacing)."""


def fluid_axis_count(lo: float, hi: float, spacing: float) -> int:
    """Fluid particles along one axis of [lo, hi]: as many as fit with half a spacing to each face."""
    return int(math.floor((hi - lo) / spacing + FIT_TOLERANCE))


def fluid_box(lo, hi, spacing: float) -> np.ndarray:
    """Fluid particles on a cubic lattice of exactly ``spacing`` inside [lo, hi]; shape (n,3) [m].

    Every particle's cell (the cube of side ``spacing`` around it) lies inside the box: each axis
    holds floor(extent / spacing) particles, centred, so no particle is closer than half a
    spacing to a face (an extent that is a whole number of spacings is filled exactly; one
    thinner than a spacing holds none).
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    axes = []
    for k in range(3):
        n = fluid_axis_count(lo[k], hi[k], spacing)
        axes.append(0.5 * (lo[k] + hi[k]) + (np.arange(n) - 0.5 * (n - 1)) * spacing)
    return _grid(*axes)


def tank_walls(lo, hi, spacing: float, thickness: float, open_top: bool = True) -> np.ndarray:
    """Walls of a container whose inner (fluid) region is [lo, hi], ``thickness`` thick."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    layers = layer_count(spacing, thickness)
    outside = (np.arange(layers) + 0.5) * spacing
    axes = [np.concatenate([lo[k] - outside[::-1], _axis_fill(lo[k], hi[k], spacing), hi[k] + outside])
            for k in range(3)]
    if open_top:
        axes[2] = axes[2][axes[2] < hi[2]]
    pts = _grid(*axes)
    inner = np.all((pts > lo) & (pts < hi), axis=1)
    return pts[~inner]


def solid_box_shell(lo, hi, spacing: float, thickness: float) -> np.ndarray:
    """Samples of a solid box obstacle: the lattice inside it within ``thickness`` of a face."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    pts = _grid(*[_axis_fill(lo[k], hi[k], spacing) for k in range(3)])
    depth = np.minimum(pts - lo, hi - pts).min(axis=1)
    return pts[depth < thickness]


def plane_patch(point, normal, size, spacing: float, thickness: float) -> np.ndarray:
    """A finite plane (rectangle ``size`` = (su, sv) centred on ``point``) with layers behind it."""
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, helper)
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    su, sv = size
    cu = _axis_fill(-su / 2, su / 2, spacing)
    cv = _axis_fill(-sv / 2, sv / 2, spacing)
    cw = -(np.arange(layer_count(spacing, thickness)) + 0.5) * spacing
    g = _grid(cu, cv, cw)
    return np.asarray(point, float) + g[:, :1] * u + g[:, 1:2] * v + g[:, 2:3] * n


Solid = tuple  # (centre (3,), axes (3,3) rows = local x, y, z, half extents (3,)) [m]: an oriented box


def box_solid(lo, hi) -> Solid:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return 0.5 * (lo + hi), np.eye(3), 0.5 * (hi - lo)


def tank_solids(lo, hi, thickness: float, open_top: bool) -> list:
    """The floor, four side walls (and the lid) of a tank with inner region [lo, hi] as solid boxes."""
    lo, hi, t = np.asarray(lo, float), np.asarray(hi, float), float(thickness)
    olo, ohi = lo - t, hi + t
    top = hi[2] if open_top else ohi[2]
    pieces = [box_solid(olo, [ohi[0], ohi[1], lo[2]])]  # floor
    if not open_top:
        pieces.append(box_solid([olo[0], olo[1], hi[2]], ohi))
    pieces += [box_solid([olo[0], olo[1], lo[2]], [lo[0], ohi[1], top]), box_solid([hi[0], olo[1], lo[2]], [ohi[0], ohi[1], top]),
               box_solid([lo[0], olo[1], lo[2]], [hi[0], lo[1], top]), box_solid([lo[0], hi[1], lo[2]], [hi[0], ohi[1], top])]
    return pieces


def plane_solid(point, normal, size, thickness: float) -> Solid:
    """The slab behind a plane patch (as :func:`plane_patch` samples it)."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, helper)
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    center = np.asarray(point, float) - 0.5 * thickness * n
    return center, np.stack([u, v, n]), np.array([size[0] / 2, size[1] / 2, thickness / 2])


def solid_of_samples(points: np.ndarray, solids: list) -> np.ndarray:
    """Index of the first solid that contains each sample (every sample lies in one)."""
    out = np.full(len(points), -1, np.int64)
    for k in range(len(solids) - 1, -1, -1):
        c, axes, half = solids[k]
        local = (points - c) @ axes.T
        out[np.all(np.abs(local) <= half + 1e-9, axis=1)] = k
    return out


def mesh_surface(vertices: np.ndarray, faces: np.ndarray, spacing: float) -> np.ndarray:
    """One layer of points on a triangle mesh surface, about ``spacing`` apart (deterministic)."""
    tri = vertices[faces]  # (f, 3, 3)
    edge = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    counts = np.maximum(1, np.ceil(edge / spacing).astype(int))
    out = []
    for count in np.unique(counts):
        sel = tri[counts == count]
        i, j = np.meshgrid(np.arange(count + 1), np.arange(count + 1), indexing="ij")
        keep = i + j <= count
        a = (i[keep] / count)[:, None]
        b = (j[keep] / count)[:, None]
        w = np.concatenate([1 - a - b, a, b], axis=1)  # barycentric weights (k, 3)
        out.append(np.einsum("kc,fcd->fkd", w, sel).reshape(-1, 3))
    pts = np.concatenate(out) if out else np.zeros((0, 3))
    # shared edges and vertices produce duplicates: merge points closer than spacing/4
    key = np.round(pts / (0.25 * spacing)).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    return pts[np.sort(first)]
