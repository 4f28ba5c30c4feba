"""Flat (CSR) neighbour lists built once per step from the hash grids and reused by every pass.

A Jacobi pressure solver makes 2 neighbour passes per iteration; walking the hash grid each time
would cost a cell walk plus the distance filter per pass. :class:`NeighborList` stores, for every
fluid particle i, the indices j of the points within h of it (count, offset, index: CSR) together
with the kernel gradient of each pair, so an iteration is one contiguous loop per particle.

The lists are built in two launches (count, then fill after an exclusive scan); the storage grows
by 25% steps and is never shrunk, so a steady run allocates nothing after its first frames.
The order of j inside a row is the hash grid's (deterministic on one device), so sums over a row
repeat bit-for-bit.
"""

from __future__ import annotations

import warp as wp

from .kernels import spiky_grad


@wp.kernel
def count_neighbors(x: wp.array(dtype=wp.vec3), point_grid: wp.uint64,
                    points: wp.array(dtype=wp.vec3), h: float, exclude_self: int, counts: wp.array(dtype=int)):
    i = wp.tid()
    xi = x[i]
    c = int(0)
    q = wp.hash_grid_query(point_grid, xi, h)
    j = int(0)
    while wp.hash_grid_query_next(q, j):
        if exclude_self == 0 or j != i:
            if wp.length_sq(xi - points[j]) < h * h:
                c += 1
    counts[i] = c


@wp.kernel
def fill_neighbors(x: wp.array(dtype=wp.vec3), point_grid: wp.uint64, points: wp.array(dtype=wp.vec3),
                   h: float, grad_scale: float, exclude_self: int, offsets: wp.array(dtype=int),
                   index: wp.array(dtype=int), grad: wp.array(dtype=wp.vec3)):
    """Row i: indices of the points within h and grad_scale * grad W_spiky(x_i - x_j)."""
    i = wp.tid()
    xi = x[i]
    k = offsets[i]
    q = wp.hash_grid_query(point_grid, xi, h)
    j = int(0)
    while wp.hash_grid_query_next(q, j):
        if exclude_self == 0 or j != i:
            r = xi - points[j]
            r2 = wp.length_sq(r)
            if r2 < h * h:
                index[k] = j
                grad[k] = grad_scale * spiky_grad(r, wp.sqrt(r2), h)
                k += 1


class NeighborList:
    """CSR neighbour list of fluid particles against one point set (fluid itself or boundary samples).

    counts, offsets: int32 (n,); index: int32 (capacity,); grad: vec3 (capacity,) [1/m^4 times
    ``grad_scale``], the kernel gradient at x_i for each pair; ``total``: pairs in use.
    """

    def __init__(self, device):
        self.device = wp.get_device(device)
        self.n = 0
        self.total = 0
        with wp.ScopedDevice(self.device):
            self.counts = wp.zeros(0, dtype=int)
            self.offsets = wp.zeros(0, dtype=int)
            self.index = wp.zeros(1, dtype=int)
            self.grad = wp.zeros(1, dtype=wp.vec3)

    def build(self, x: wp.array, point_grid, points: wp.array, h: float, grad_scale: float,
              exclude_self: bool) -> None:
        """Rows for every x (n,) against ``points`` hashed in ``point_grid`` (ids of HashGrids)."""
        n, d = x.shape[0], self.device
        if self.counts.shape[0] != n:
            self.counts = wp.zeros(n, dtype=int, device=d)
            self.offsets = wp.zeros(n, dtype=int, device=d)
        self.n = n
        if n == 0 or points.shape[0] == 0:
            self.counts.zero_()
            self.offsets.zero_()
            self.total = 0
            return
        ex = 1 if exclude_self else 0
        wp.launch(count_neighbors, n, [x, point_grid, points, h, ex, self.counts], device=d)
        wp.utils.array_scan(self.counts, self.offsets, inclusive=False)
        # one small copy per step: the number of pairs (storage size)
        self.total = int(self.offsets[n - 1:n].numpy()[0] + self.counts[n - 1:n].numpy()[0])
        if self.total > self.index.shape[0]:
            cap = int(self.total * 1.25) + 16
            self.index = wp.zeros(cap, dtype=int, device=d)
            self.grad = wp.zeros(cap, dtype=wp.vec3, device=d)
        wp.launch(fill_neighbors, n, [x, point_grid, points, h, grad_scale, ex, self.offsets, self.index, self.grad],
                  device=d)
