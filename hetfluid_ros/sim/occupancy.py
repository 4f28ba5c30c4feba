"""The broad phase's fluid occupancy built on the device: only the occupied-cell block comes back.

:meth:`..broadphase.FluidOccupancy.from_positions` needs every fluid position on the host (for a
1M-particle scene a 12 MB copy and a CPU grid each broad-phase window). Here two kernels find the
fluid's cell bounds and mark the occupied cells of the dense block on the device; the host reads
24 bytes of bounds and the block (a few kB: one byte per coarse cell), and gets the same cells as
``from_positions`` (float64 division of the float32 positions, floor; the same coarsening by
powers of two while the block exceeds ``max_cells``), hence the same broad phase.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .broadphase import DEFAULT_MAX_OCCUPANCY_CELLS, FluidOccupancy

_BIG = 2**31 - 1


@wp.func
def cell_of(p: wp.vec3, cell: wp.float64):
    return wp.vec3i(int(wp.floor(wp.float64(p[0]) / cell)), int(wp.floor(wp.float64(p[1]) / cell)),
                    int(wp.floor(wp.float64(p[2]) / cell)))


@wp.kernel
def cell_bounds(x: wp.array(dtype=wp.vec3), cell: wp.float64, limit: wp.float64, bounds: wp.array(dtype=int)):
    """bounds[0:3] = min, bounds[3:6] = max cell coordinate; bounds[6] counts positions that are
    non-finite or beyond ``limit`` cells (their cell does not fit an int)."""
    p = x[wp.tid()]
    far = wp.max(wp.max(wp.abs(wp.float64(p[0])), wp.abs(wp.float64(p[1]))), wp.abs(wp.float64(p[2]))) / cell
    if not (wp.isfinite(p) and far < limit):
        wp.atomic_add(bounds, 6, 1)
        return
    c = cell_of(p, cell)
    for k in range(3):
        wp.atomic_min(bounds, k, c[k])
        wp.atomic_max(bounds, 3 + k, c[k])


@wp.kernel
def mark_cells(x: wp.array(dtype=wp.vec3), cell: wp.float64, shift: int, origin: wp.vec3i, shape: wp.vec3i,
               occupied: wp.array(dtype=wp.uint8)):
    """occupied[block cell of x >> shift] = 1 (arithmetic shift: floor division by 2^shift)."""
    c = cell_of(x[wp.tid()], cell)
    i = (c[0] >> shift) - origin[0]
    j = (c[1] >> shift) - origin[1]
    k = (c[2] >> shift) - origin[2]
    occupied[(i * shape[1] + j) * shape[2] + k] = wp.uint8(1)


class DeviceOccupancy:
    """Builds :class:`FluidOccupancy` from a device array of fluid positions (buffers reused)."""

    def __init__(self, device, max_cells: int = DEFAULT_MAX_OCCUPANCY_CELLS):
        self.device = wp.get_device(device)
        self.max_cells = int(max_cells)
        self._bounds = wp.zeros(7, dtype=int, device=self.device)
        # the bounds' start values stay on the device: each build resets them with a device copy, not an upload
        self._init = wp.array(np.array([_BIG] * 3 + [-_BIG] * 3 + [0], np.int32), dtype=int, device=self.device)
        self._occupied = wp.zeros(1, dtype=wp.uint8, device=self.device)

    def find_bounds(self, positions: wp.array, cell_size: float) -> wp.array:
        """Launch the cell-bounds pass of ``positions`` (n > 0); returns the device array of the 7
        ints that :meth:`build` reads (or that a caller reads with other data and hands to it)."""
        wp.copy(self._bounds, self._init)
        wp.launch(cell_bounds, positions.shape[0], [positions, wp.float64(cell_size), wp.float64(2.0**30),
                                                    self._bounds], device=self.device)
        return self._bounds

    def build(self, positions: wp.array, cell_size: float, padding: float = 0.0, bounds=None) -> FluidOccupancy:
        """The occupancy of ``positions`` (wp.array of vec3 [m]); ValueError as ``from_positions``.
        ``bounds``: the 7 ints of :meth:`find_bounds` for these positions, already read back."""
        n, d = positions.shape[0], self.device
        if n == 0:
            return FluidOccupancy(np.zeros((0, 3), np.int64), cell_size, padding=padding, max_cells=self.max_cells)
        if bounds is None:
            bounds = self.find_bounds(positions, cell_size).numpy()
        bounds = np.asarray(bounds).astype(np.int64)
        if bounds[6]:
            raise ValueError("positions contain NaN/inf or lie too far from the origin for this cell_size")
        lowest, highest, shift = bounds[:3], bounds[3:6], 0
        while int(np.prod(((highest >> shift) - (lowest >> shift) + 1).astype(object))) > self.max_cells:
            shift += 1
        low, high = lowest >> shift, highest >> shift
        shape = [int(s) for s in high - low + 1]
        size = shape[0] * shape[1] * shape[2]
        if self._occupied.shape[0] < size:
            self._occupied = wp.zeros(size, dtype=wp.uint8, device=d)
        occupied = self._occupied[:size]
        occupied.zero_()
        wp.launch(mark_cells, n, [positions, wp.float64(cell_size), shift, wp.vec3i(*[int(v) for v in low]),
                                  wp.vec3i(*shape), occupied], device=d)
        block = occupied.numpy().astype(bool).reshape(shape)
        return FluidOccupancy.from_block(low, block, cell_size * 2.0**shift, padding=padding)
