"""Free-surface height of a resting fluid, by the two definitions the validation cases compare.

``top_particle_level``: the mean over lattice columns of the top particle's z plus half a spacing
(the top of its lattice cell). ``half_density_level``: the SPH surface, the height where the
kernel density sum_j m W_poly6 falls to half the rest density (for a uniform half-space this is
exactly the geometric surface, whatever the kernel). The two differ by up to half a spacing:
the free-surface layers of weakly compressible SPH settle closer together.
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
