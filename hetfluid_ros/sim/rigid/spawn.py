"""Where a new body may start: out of static geometry, and whether it overlaps other bodies.

A dynamic body spawned into static geometry (a floor, a tank wall, a static body) is moved out
along the shortest of a set of candidate directions (the 26 cube directions plus the normals of
the scene's planes) to the first position where no sphere overlaps static geometry by more
than ``CLEARANCE`` radii; if none lies within ``max_shift`` the spawn is refused (ValueError).
A spring alone cannot do this: a sphere centre deep inside a wall is pushed out along the
nearest face, which for a thin wall may be the far one.

Body-body overlap at spawn is allowed; such bodies are flagged "separating" and the contact
kernel pushes them apart no faster than ``max_separation_speed`` (see :mod:`..contact`).
"""

from __future__ import annotations

import itertools

import numpy as np
import warp as wp

from ..contact import static_overlap_depth

MARCH_STEP = 0.5  # coarse search step along a direction [sphere radii]
BISECTIONS = 10  # refinement of the first clear shift: error MARCH_STEP / 2**BISECTIONS radii
CLEARANCE = 0.002  # overlap [sphere radii] a moved-out body may keep


def _directions(plane_normals) -> np.ndarray:
    """Unit candidate directions (k, 3): the 26 neighbours of a cube cell, then plane normals."""
    cube = np.array([d for d in itertools.product((-1, 0, 1), repeat=3) if any(d)], np.float64)
    dirs = [cube / np.linalg.norm(cube, axis=1, keepdims=True)]
    if len(plane_normals):
        dirs.append(np.asarray(plane_normals, np.float64).reshape(-1, 3))
    return np.concatenate(dirs)


class StaticClearance:
    """Deepest overlap [m] of a body's spheres with the static scene: its contact points and its
    solids (oriented boxes, exact, with r + the depth of a centre inside one), one Warp launch per
    batch of candidate positions, on the model's device."""

    def __init__(self, static_hash, static_x: wp.array, static_r: wp.array, static_reach: float, device, solids):
        self.hash, self.x, self.r, self.reach, self.device = static_hash, static_x, static_r, static_reach, device
        self.solids = solids  # (centres, axes, half extents) Warp arrays

    def depth(self, centers: np.ndarray, radius: float, shifts: np.ndarray) -> np.ndarray:
        """(m,) deepest overlap [m] of the spheres ``centers`` ((s,3) [m]) moved by each of ``shifts`` ((m,3))."""
        pts = (shifts[:, None, :] + centers[None, :, :]).reshape(-1, 3)
        out = wp.zeros(len(pts), dtype=float, device=self.device)
        wp.launch(static_overlap_depth, len(pts),
                  [self.hash.id, self.x, self.r, self.reach, *self.solids,
                   wp.array(pts.astype(np.float32), dtype=wp.vec3, device=self.device), float(radius), out],
                  device=self.device)
        return out.numpy().reshape(len(shifts), len(centers)).max(axis=1)

    def push_out(self, centers: np.ndarray, radius: float, tolerance: float, max_shift: float,
                 plane_normals=()) -> np.ndarray | None:
        """Shortest shift (3,) [m] after which no sphere overlaps a static point by more than
        ``CLEARANCE`` radii (it just touches, so its springs hold almost no energy); zeros if
        no sphere overlaps by more than ``tolerance`` [m]; None if no candidate within
        ``max_shift`` [m] is clear."""
        if self.depth(centers, radius, np.zeros((1, 3)))[0] <= tolerance:
            return np.zeros(3)
        tolerance = CLEARANCE * radius
        step = MARCH_STEP * radius
        distances = np.arange(1, int(np.ceil(max_shift / step)) + 1) * step
        best = None
        for d in _directions(plane_normals):
            free = np.flatnonzero(self.depth(centers, radius, distances[:, None] * d) <= tolerance)
            if len(free) and (best is None or distances[free[0]] < best[0]):
                best = (distances[free[0]], d)
        if best is None:
            return None
        hi, d = best
        lo = hi - step  # not free (or the start); hi is free: bisect to the first free shift
        for _ in range(BISECTIONS):
            mid = 0.5 * (lo + hi)
            if self.depth(centers, radius, (mid * d)[None])[0] <= tolerance:
                hi = mid
            else:
                lo = mid
        return hi * d


def overlapping_bodies(centers: list, radii: np.ndarray, lo: np.ndarray, hi: np.ndarray, candidates: np.ndarray,
                       tolerance: float) -> np.ndarray:
    """(n,) bool: bodies with a sphere overlapping a sphere of another body by more than
    ``tolerance`` [m]. centers: per body (s_k, 3) world sphere centres [m]; radii (n,);
    lo/hi: (n, 3) AABBs; candidates: (p, 2) body pairs whose boxes overlap."""
    out = np.zeros(len(radii), dtype=bool)
    for i, j in candidates:
        reach = radii[i] + radii[j]
        a = centers[i][np.all((centers[i] >= lo[j] - reach) & (centers[i] <= hi[j] + reach), axis=1)]
        b = centers[j][np.all((centers[j] >= lo[i] - reach) & (centers[j] <= hi[i] + reach), axis=1)]
        for k in range(0, len(a), 1024):
            dist = np.linalg.norm(a[k:k + 1024, None, :] - b[None, :, :], axis=2)
            if dist.size and reach - dist.min() > tolerance:
                out[i] = out[j] = True
                break
    return out
