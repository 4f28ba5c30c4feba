"""Free-surface height of a resting fluid, by the two definitions the validation cases compare.

``top_particle_level``: the mean over lattice columns of the top particle's z plus half a spacing
(the top of its lattice cell). ``half_density_level``: the SPH surface, the height where the
kernel density sum_j m W_poly6 falls to half the rest density (for a uniform half-space this is
exactly the geometric surface, whatever the kernel). The two differ by up to half a spacing:
the free-surface layers of weakly compressible SPH settle closer together.
``half_density_height_at_wall``: the same SPH surface on a vertical wall itself (the dam break's
residual column), with the fluid mirrored in the free-slip walls around it.
"""

from __future__ import annotations

import numpy as np

from ..sim.kernels import poly6_np


def _outside(x: np.ndarray, exclude_lo, exclude_hi) -> np.ndarray:
    """Particles outside the excluded xy box (a floating body's footprint); all without one."""
    if exclude_lo is None:
        return x
    return x[~np.all((x[:, :2] > exclude_lo) & (x[:, :2] < exclude_hi), axis=1)]


def _column_tops(x: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """(lattice column indices (k,2), top particle z of each (k,))."""
    cols = np.floor(x[:, :2] / spacing).astype(np.int64)
    uniq, inv = np.unique(cols, axis=0, return_inverse=True)
    top = np.full(len(uniq), -np.inf)
    np.maximum.at(top, inv.ravel(), x[:, 2])
    return uniq, top


def top_particle_level(x: np.ndarray, spacing: float, exclude_lo=None, exclude_hi=None) -> float:
    """Mean over lattice columns of the top particle's z plus half a spacing [m]."""
    _, top = _column_tops(_outside(x, exclude_lo, exclude_hi), spacing)
    return float(top.mean() + 0.5 * spacing)


def half_density_level(x: np.ndarray, spacing: float, h: float, mass: float, rest_density: float = 1000.0,
                       exclude_lo=None, exclude_hi=None) -> float:
    """Height [m] where the poly6 density falls to rest_density / 2, averaged over probe columns
    on the lattice at least h inside the fluid's footprint (up to 40 probes)."""
    x = _outside(x, exclude_lo, exclude_hi)
    uniq, _ = _column_tops(x, spacing)
    level = top_particle_level(x, spacing)
    lo, hi = x[:, :2].min(axis=0) + h, x[:, :2].max(axis=0) - h
    probes = uniq[::max(1, len(uniq) // 40)] * spacing + 0.5 * spacing
    probes = probes[np.all((probes > lo) & (probes < hi), axis=1)]
    zs = level + np.linspace(-2.0, 2.0, 161) * spacing
    found = []
    for p in probes:
        near = x[np.all(np.abs(x[:, :2] - p) < h, axis=1)]
        q = np.stack([np.broadcast_to(p[0], zs.shape), np.broadcast_to(p[1], zs.shape), zs], axis=1)
        rho = mass * poly6_np(np.linalg.norm(q[:, None, :] - near[None, :, :], axis=2), h).sum(axis=1)
        below = np.flatnonzero(rho >= 0.5 * rest_density)
        if len(below):
            k = below.max()
            if k + 1 < len(zs):
                found.append(np.interp(0.5 * rest_density, [rho[k + 1], rho[k]], [zs[k + 1], zs[k]]))
    return float(np.mean(found)) if found else level


def half_density_height_at_wall(x: np.ndarray, spacing: float, h: float, mass: float, side_walls: tuple[float, float],
                                rest_density: float = 1000.0, probes: int = 5) -> float:
    """Height [m] where the poly6 density on the wall plane x = 0 falls to rest_density / 2,
    averaged over ``probes`` points across the slab between the side walls y = side_walls.

    On the wall the fluid's own kernel sum is only half a neighbourhood, so the fluid within h of
    the wall is mirrored in it, and in the side walls (with the corner images): a free-slip wall
    is a symmetry plane of the flow, so the images are the flow's continuation and the kernel sum
    at x = 0 reads the surface where the fluid meets the wall, as half_density_level does inside
    the fluid. 0.0 when no fluid is within h of the wall.
    """
    y0, y1 = side_walls
    near = x[x[:, 0] < h]
    if len(near) == 0:
        return 0.0
    copies = [near]
    for mx in (False, True):
        for plane in (None, y0, y1):
            if not mx and plane is None:
                continue
            c = near.copy()
            if mx:
                c[:, 0] = -c[:, 0]
            if plane is not None:
                c[:, 1] = 2.0 * plane - c[:, 1]
            copies.append(c)
    images = np.concatenate(copies)
    top = near[:, 2].max()
    # the surface lies within a few h below the top particle by the wall; the whole height only if not
    for bottom in (max(0.0, top - 3.0 * h), 0.0):
        zs = np.arange(bottom, top + h, spacing / 20.0)
        found = [_half_density_crossing(images[images[:, 2] > bottom - h], y, zs, h, mass, rest_density)
                 for y in np.linspace(y0, y1, probes)]
        found = [z for z in found if z is not None]
        if found:
            return float(np.mean(found))
    return 0.0


def _half_density_crossing(points: np.ndarray, y: float, zs: np.ndarray, h: float, mass: float,
                           rest_density: float) -> float | None:
    """Highest z of ``zs`` on the line (0, y, z) where the poly6 density of ``points`` falls through
    rest_density / 2, interpolated; None if it never reaches it (or never falls)."""
    local = points[np.abs(points[:, 1] - y) < h]
    q = np.stack([np.zeros_like(zs), np.full_like(zs, y), zs], axis=1)
    rho = mass * poly6_np(np.linalg.norm(q[:, None, :] - local[None, :, :], axis=2), h).sum(axis=1)
    wet = np.flatnonzero(rho >= 0.5 * rest_density)
    if len(wet) == 0 or wet.max() + 1 >= len(zs):
        return None
    k = wet.max()
    return float(np.interp(0.5 * rest_density, [rho[k + 1], rho[k]], [zs[k + 1], zs[k]]))
