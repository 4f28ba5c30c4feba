"""Spatial sorting of fluid particles (the SPlisHSPlasH habit): neighbours become neighbours in
memory, so the gather loops of the density and force kernels hit cache instead of DRAM.

The order comes from the fluid hash table's own cell sort, so it is deterministic.
"""

from __future__ import annotations

import warp as wp

from .hashing import SpatialHash
from .state import State


@wp.kernel
def gather_in_cell_order(grid: wp.uint64, x_in: wp.array(dtype=wp.vec3), v_in: wp.array(dtype=wp.vec3),
                         x_out: wp.array(dtype=wp.vec3), v_out: wp.array(dtype=wp.vec3)):
    tid = wp.tid()
    i = wp.hash_grid_point_id(grid, tid)
    x_out[tid] = x_in[i]
    v_out[tid] = v_in[i]


class CellSorter:
    """Permutes a state's positions and velocities into hash-cell order (derived fields are
    recomputed by the next force evaluation, so only x and v move)."""

    def __init__(self, table: SpatialHash):
        self.table = table
        self._x = None
        self._v = None

    def sort(self, state: State) -> None:
        n = state.count
        if n == 0:
            return
        if self._x is None or self._x.shape[0] != n or self._x.device != state.x.device:
            self._x = wp.empty_like(state.x)
            self._v = wp.empty_like(state.v)
        self.table.build(state.x)
        wp.launch(gather_in_cell_order, n, [self.table.id, state.x, state.v, self._x, self._v],
                  device=state.x.device)
        # swap buffers: no copy back
        state.x, self._x = self._x, state.x
        state.v, self._v = self._v, state.v
