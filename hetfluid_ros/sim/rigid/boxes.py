"""World AABBs of the bodies' oriented boxes, for the broad phase: every window, every body.

One compiled loop (numba, as :mod:`..broadphase_kernels`, which says why numba): numpy took
~200 us at 2,300 bodies and ~1 ms at 10,000 for the rotation matrices and the two matrix-vector
products, this ~20 and ~170 (CPU). The arithmetic is that of
:func:`.bodies.quat_to_matrix_np` and :func:`.bodies._matvec`; the half extents sum the axes in
the order (0 + 2) + 1, the order numpy's einsum took for them, so the boxes (and the flags) are
bit-identical to the numpy code this replaced. numba contracts no multiply-add into an FMA
without fastmath, so the order holds on every machine.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_warm = False


@njit(nogil=True, cache=True)
def _oriented_boxes(x, q, center, half, lo, hi):
    for k in range(x.shape[0]):
        qx, qy, qz, qw = q[k, 0], q[k, 1], q[k, 2], q[k, 3]
        for i in range(3):
            if i == 0:
                r0, r1, r2 = 1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qz * qw), 2.0 * (qx * qz + qy * qw)
            elif i == 1:
                r0, r1, r2 = 2.0 * (qx * qy + qz * qw), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qx * qw)
            else:
                r0, r1, r2 = 2.0 * (qx * qz - qy * qw), 2.0 * (qy * qz + qx * qw), 1.0 - 2.0 * (qx * qx + qy * qy)
            c = x[k, i] + (r0 * center[k, 0] + r1 * center[k, 1] + r2 * center[k, 2])
            h = (abs(r0) * half[k, 0] + abs(r2) * half[k, 2]) + abs(r1) * half[k, 1]
            lo[k, i] = c - h
            hi[k, i] = c + h


def oriented_boxes(x: np.ndarray, q: np.ndarray, center: np.ndarray, half: np.ndarray) -> tuple:
    """(lo, hi), (n, 3) [m]: world AABBs of boxes centred at ``center`` with half extents ``half``
    (body frame, (n, 3) [m]) of bodies at ``x`` ((n, 3) [m]) turned by ``q`` ((n, 4) xyzw)."""
    x, q, center, half = (np.ascontiguousarray(a, dtype=np.float64) for a in (x, q, center, half))
    lo, hi = np.empty_like(x), np.empty_like(x)
    _oriented_boxes(x, q, center, half, lo, hi)
    return lo, hi


def warm_up() -> None:
    """Compile (first run on a machine) or load from numba's cache, so no timed window pays it."""
    global _warm
    if not _warm:
        _warm = True
        one = np.zeros((1, 3))
        oriented_boxes(one, np.array([[0.0, 0.0, 0.0, 1.0]]), one, one)
