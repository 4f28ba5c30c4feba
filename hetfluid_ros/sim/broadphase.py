"""CPU broad phase: which dynamic bodies need GPU narrow-phase work this substep (paper §5.2).

Each body's world AABB is tested against a coarse occupancy grid of the fluid, against the
other bodies and against the static scene's AABBs. The outcome is a flag per body and the
paper's Figure 4 arrays: the ids of the active bodies (any flag set) with the offset and count
of their spheres in a compacted sphere array. Only those spheres are hashed and go through the
GPU narrow phase; bodies with no flag are integrated on the CPU in free flight.

Overlap convention: every box is closed, so boxes that only touch (a shared face, edge or
corner, ``a_hi == b_lo``) overlap. A margin (e.g. speed * dt) widens the body boxes so that one
broad phase stays valid for a whole frame.

Pure numpy. Internally boxes are kept as (3, n) arrays: reductions and gathers along the long
axis are several times faster than on (n, 3). Large array operations release the GIL, so the
per-body work can be split over a thread pool; results do not depend on the thread count.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

FLAG_FLUID = np.uint8(1)
FLAG_BODY = np.uint8(2)
FLAG_STATIC = np.uint8(4)

# hetfluid_ros.bench.broadphase_bench, 10k bodies on the 2-core development machine: two
# threads ranged from 15% faster (while other processes loaded the machine) to 50% slower
# than one; the ~10 us numpy calls leave little work between GIL hand-offs.
DEFAULT_THREADS = 1
DEFAULT_MAX_OCCUPANCY_CELLS = 1 << 22  # dense block cap: 4 Mi cells -> 4 MiB of flags + 16 MiB of sums

_BITS_PER_AXIS = 21  # three cell coordinates packed into one int64 key
_MAX_CELLS_PER_AXIS = (1 << _BITS_PER_AXIS) - 2  # one spare cell on each side for neighbour offsets
_CELL_INFLATION = 1.0 + 1e-6  # keeps "overlap => neighbouring cells" true under rounding
_MIN_BODIES_PER_THREAD = 2048  # smaller chunks cost more in thread hand-offs than they save
_MAX_LARGE_BODIES = 64  # bodies wider than the grid cell, paired by sort-and-sweep instead
# below this many bodies one all-pairs test on x, then y and z on its survivors, beats building
# the grid (teapot_rain's 200 bodies: 0.1 ms against 1.3 ms on the 2-core development machine)
_GRID_MIN_BODIES = 512
_MAX_SCALED_COORDINATE = 2.0**52  # |x / cell_size| beyond this loses integer precision


# -- input validation -------------------------------------------------------------------------
def _as_boxes(lo, hi, lo_name: str, hi_name: str) -> tuple[np.ndarray, np.ndarray]:
    """Box corners ((n, 3) [m]) as float64 (3, n) arrays; ValueError naming the bad argument."""
    lo = _as_points(lo, lo_name)
    hi = _as_points(hi, hi_name)
    if lo.shape != hi.shape:
        raise ValueError(f"{hi_name} has shape {hi.shape[::-1]}, expected {lo.shape[::-1]} like {lo_name}")
    inverted = (lo > hi).any(axis=0)
    if inverted.any():
        raise ValueError(f"{lo_name} must be <= {hi_name} on every axis (box {int(np.argmax(inverted))})")
    return lo, hi


def _as_points(values, name: str) -> np.ndarray:
    """(n, 3) finite values as a float64 (3, n) array."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"{name} contains NaN or infinite values")
    return np.ascontiguousarray(array.T)


def _as_per_body(values, n: int, name: str, dtype) -> np.ndarray:
    array = np.asarray(values)
    if array.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {array.shape}")
    return array.astype(dtype, copy=False)


def _positive(value, name: str) -> float:
    value = float(value)
    if not (np.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return value


def _non_negative(value, name: str) -> float:
    value = float(value)
    if not (np.isfinite(value) and value >= 0.0):
        raise ValueError(f"{name} must be a non-negative finite number, got {value!r}")
    return value


# -- fluid occupancy ----------------------------------------------------------------------------
class FluidOccupancy:
    """A coarse occupancy grid of the fluid, queried with body AABBs in O(1) per body.

    Cell ``k`` (integer (3,)) is the closed box ``[k * cell_size, (k + 1) * cell_size]``, anchored
    at the world origin, and is occupied when at least one fluid particle lies in it. The
    occupied cells are stored as a dense boolean block over their bounding box plus a 3D
    summed-area table, so "does this box touch an occupied cell" costs eight lookups. With a
    single cell this is the paper's fluid-AABB test; finer cells skip bodies that are inside
    the fluid's AABB but nowhere near the liquid (e.g. above a sloshing surface).

    If the block would exceed ``max_cells`` the cell size is doubled until it fits, so memory
    stays bounded for a fluid spread out over a large world (the test stays conservative).

    ``padding`` [m] widens the fluid region on every side: particles interact with body
    spheres up to one kernel radius beyond their centres, so pass the kernel radius (or the
    fluid-rigid contact distance) there.
    """

    def __init__(self, cells, cell_size: float, *, padding: float = 0.0,
                 max_cells: int = DEFAULT_MAX_OCCUPANCY_CELLS):
        """``cells``: (m, 3) integer coordinates of occupied cells (duplicates allowed), e.g.
        ``floor(positions / cell_size)`` computed on the GPU; ``cell_size`` [m]."""
        cells = np.asarray(cells)
        if cells.ndim != 2 or cells.shape[1] != 3:
            raise ValueError(f"cells must have shape (m, 3), got {cells.shape}")
        if cells.size and not np.issubdtype(cells.dtype, np.integer):
            raise ValueError(f"cells must hold integer cell coordinates, got dtype {cells.dtype}")
        if int(max_cells) < 1:
            raise ValueError(f"max_cells must be at least 1, got {max_cells!r}")
        self.cell_size = _positive(cell_size, "cell_size")
        self.padding = _non_negative(padding, "padding")
        cells = cells.astype(np.int64, copy=False)
        if cells.size == 0:
            self._set_block(np.zeros(3, dtype=np.int64), np.zeros((0, 0, 0), dtype=bool))
            return
        lowest, highest = _column_min(cells), _column_max(cells)
        if not (-_MAX_SCALED_COORDINATE < lowest.min() and highest.max() < _MAX_SCALED_COORDINATE):
            raise ValueError("cells must lie within +-2**52 (queries compute cell indices in float64)")
        while _volume(highest - lowest + 1) > int(max_cells):
            # Floor division: cell k of size 2h holds cells 2k and 2k+1 of size h.
            cells, lowest, highest = cells // 2, lowest // 2, highest // 2
            self.cell_size *= 2.0
        self._set_block(lowest, _occupied_block(cells, lowest, highest))

    @classmethod
    def from_positions(cls, positions, cell_size: float, *, padding: float = 0.0,
                       max_cells: int = DEFAULT_MAX_OCCUPANCY_CELLS) -> FluidOccupancy:
        """Occupancy of fluid particle ``positions`` ((n, 3) [m], float32 or float64)."""
        positions = np.asarray(positions)
        if positions.ndim != 2 or positions.shape[1] != 3:
            raise ValueError(f"positions must have shape (n, 3), got {positions.shape}")
        # Divide (not multiply by 1/h): the same rounding as the queries, so a box touching a
        # particle always reaches that particle's cell.
        scaled = np.divide(positions, _positive(cell_size, "cell_size"), dtype=np.float64)
        if scaled.size and not (-_MAX_SCALED_COORDINATE < scaled.min() and scaled.max() < _MAX_SCALED_COORDINATE):
            raise ValueError("positions contain NaN/inf or lie too far from the origin for this cell_size")
        return cls(np.floor(scaled, out=scaled).astype(np.int64), cell_size, padding=padding, max_cells=max_cells)

    @classmethod
    def from_block(cls, origin, occupied, cell_size: float, *, padding: float = 0.0) -> FluidOccupancy:
        """Occupancy from a dense bool block (3D) whose cell [0, 0, 0] is world cell ``origin``
        ((3,) int) of size ``cell_size`` [m], e.g. marked on the device (:mod:`.occupancy`)."""
        occupied = np.asarray(occupied, dtype=bool)
        if occupied.ndim != 3:
            raise ValueError(f"occupied must be a 3D block, got shape {occupied.shape}")
        out = cls.__new__(cls)
        out.cell_size = _positive(cell_size, "cell_size")
        out.padding = _non_negative(padding, "padding")
        out._set_block(np.asarray(origin, dtype=np.int64).reshape(3), occupied)
        return out

    def _set_block(self, origin: np.ndarray, occupied: np.ndarray) -> None:
        """Store the occupancy block (3D bool) whose cell [0, 0, 0] is world cell ``origin``."""
        self.origin = origin
        self.shape = occupied.shape
        self.occupied = occupied
        # A leading zero plane on every axis, so a block sum needs no bounds special case.
        count_type = np.int32 if occupied.size < 2**31 else np.int64
        sums = np.zeros(tuple(s + 1 for s in self.shape), dtype=count_type)
        sums[1:, 1:, 1:] = occupied.cumsum(0, dtype=count_type).cumsum(1).cumsum(2)
        self._prefix_sums = sums.ravel()

    @property
    def is_empty(self) -> bool:
        return self.occupied.size == 0

    @property
    def occupied_cell_count(self) -> int:
        return int(self._prefix_sums[-1])

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """World box [m] of the occupied cells' block, without padding: ((3,), (3,)) float64."""
        return self.origin * self.cell_size, (self.origin + np.array(self.shape)) * self.cell_size

    def overlaps(self, lo, hi) -> np.ndarray:
        """Whether each closed box [lo, hi] ((n, 3) [m]) touches an occupied, padded cell: (n,) bool."""
        return self._overlaps(*_as_boxes(lo, hi, "lo", "hi"))

    def _overlaps(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """overlaps() for validated (3, n) corners."""
        if self.is_empty or lo.shape[1] == 0:
            return np.zeros(lo.shape[1], dtype=bool)
        dims = np.array(self.shape)[:, None]
        # Closed cell k touches [a, b] iff k*h <= b and (k+1)*h >= a, i.e. ceil(a/h)-1 <= k <= floor(b/h).
        first = np.ceil((lo - self.padding) / self.cell_size) - 1.0 - self.origin[:, None]
        last = np.floor((hi + self.padding) / self.cell_size) - self.origin[:, None]
        first = np.clip(first, 0, dims).astype(np.int64)  # clip in float: no int64 overflow
        stop = np.clip(last + 1, 0, dims).astype(np.int64)
        return (first < stop).all(axis=0) & (self._occupied_count(first, stop) > 0)

    def _occupied_count(self, start: np.ndarray, stop: np.ndarray) -> np.ndarray:
        """Occupied cells in the half-open blocks [start, stop) ((3, n) int64) by inclusion-exclusion."""
        strides = np.array([(self.shape[1] + 1) * (self.shape[2] + 1), self.shape[2] + 1, 1])[:, None]
        start, stop = start * strides, stop * strides  # flat offsets per axis
        x, y, z = (start[0], stop[0]), (start[1], stop[1]), (start[2], stop[2])
        total = np.zeros(start.shape[1], dtype=self._prefix_sums.dtype)
        for cx, cy, cz in np.ndindex(2, 2, 2):
            corner = np.take(self._prefix_sums, x[cx] + y[cy] + z[cz])
            total += corner if (cx + cy + cz) % 2 else -corner  # the (stop, stop, stop) corner counts +1
        return total


def _occupied_block(cells: np.ndarray, lowest: np.ndarray, highest: np.ndarray) -> np.ndarray:
    """Dense bool block over [lowest, highest] ((3,) int64) with the (m, 3) ``cells`` set."""
    shape = tuple(int(s) for s in highest - lowest + 1)
    strides = (shape[1] * shape[2], shape[2], 1)
    # Built column by column (no (m, 3) temporary). Far from the origin the products may
    # wrap around int64, but the wrap cancels: the result lies in [0, block size).
    flat = cells[:, 0] * strides[0]
    flat += cells[:, 1] * strides[1]
    flat += cells[:, 2]
    flat -= np.dot(lowest, strides)
    occupied = np.zeros(shape[0] * shape[1] * shape[2], dtype=bool)
    occupied[flat] = True
    return occupied.reshape(shape)


def _column_min(a: np.ndarray) -> np.ndarray:
    return np.array([a[:, k].min() for k in range(a.shape[1])])  # faster than a.min(axis=0) for (n, 3)


def _column_max(a: np.ndarray) -> np.ndarray:
    return np.array([a[:, k].max() for k in range(a.shape[1])])


def _volume(extent: np.ndarray) -> int:
    return int(extent[0]) * int(extent[1]) * int(extent[2])  # Python ints: no overflow


# -- static scene ---------------------------------------------------------------------------------
class _StaticIndex:
    """Answers "does this body box touch any static box" with per-axis bit sets.

    On one axis, the static boxes overlapping a body interval [a, b] are those starting at or
    before b (a prefix in start order) that also end at or after a (a suffix in end order).
    Prefix and suffix unions are precomputed as bit sets of the m statics (ceil(m / 64) words),
    so a body costs two binary searches and two lookups per axis; the axis sets are ANDed.
    """

    def __init__(self, lo: np.ndarray, hi: np.ndarray):
        """lo, hi: (3, m) static box corners [m]."""
        m = lo.shape[1]
        one_hot = np.zeros((max(1, -(-m // 64)), m), dtype=np.uint64)  # (words, m)
        one_hot[np.arange(m) // 64, np.arange(m)] = np.left_shift(np.uint64(1), (np.arange(m) % 64).astype(np.uint64))
        zero = np.zeros((len(one_hot), 1), dtype=np.uint64)
        self.axes = []
        for axis in range(3):
            by_start, by_end = np.argsort(lo[axis], kind="stable"), np.argsort(hi[axis], kind="stable")
            started = np.bitwise_or.accumulate(np.concatenate([zero, one_hot[:, by_start]], axis=1), axis=1)
            ended_after = np.concatenate([one_hot[:, by_end], zero], axis=1)[:, ::-1]
            not_ended = np.bitwise_or.accumulate(ended_after, axis=1)[:, ::-1]
            self.axes.append((lo[axis, by_start], started, hi[axis, by_end], np.ascontiguousarray(not_ended)))

    def touches(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """lo, hi: (3, n) body corners [m]. Returns (n,) bool."""
        common = None
        for axis, (starts, started, ends, not_ended) in enumerate(self.axes):
            overlapping = np.take(started, np.searchsorted(starts, hi[axis], "right"), axis=1) \
                & np.take(not_ended, np.searchsorted(ends, lo[axis], "left"), axis=1)
            common = overlapping if common is None else common & overlapping
        return common.any(axis=0)


def static_overlaps(body_lo, body_hi, static_lo, static_hi) -> np.ndarray:
    """Whether each body box ((n, 3) [m]) touches any static box ((m, 3) [m]): (n,) bool."""
    body_lo, body_hi = _as_boxes(body_lo, body_hi, "body_lo", "body_hi")
    static_lo, static_hi = _as_boxes(static_lo, static_hi, "static_lo", "static_hi")
    return _StaticIndex(static_lo, static_hi).touches(body_lo, body_hi)


# -- body-body pairs ------------------------------------------------------------------------------
def _overlapping(lo: np.ndarray, hi: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The candidate pairs (a[r], b[r]) whose boxes overlap, ids into (3, n) corners.

    Filters one axis at a time on 1D gathers: fewer and smaller temporaries than a (3, k) test.
    """
    for axis in range(3):
        axis_lo, axis_hi = lo[axis], hi[axis]
        touching = (np.take(axis_lo, a) <= np.take(axis_hi, b)) & (np.take(axis_lo, b) <= np.take(axis_hi, a))
        keep = np.flatnonzero(touching)
        a, b = np.take(a, keep), np.take(b, keep)
    return a, b


def _expand_ranges(starts: np.ndarray, stops: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All (row, value) with starts[row] <= value < stops[row], row-major: two (k,) intp arrays."""
    rows = np.flatnonzero(stops > starts)  # many ranges are empty: drop them before repeating
    starts, counts = np.take(starts, rows), np.take(stops, rows) - np.take(starts, rows)
    firsts = np.cumsum(counts) - counts
    values = np.arange(int(counts.sum())) - np.repeat(firsts - starts, counts)
    return np.repeat(rows, counts), values


# Forward neighbour columns (dx, dy); each is searched over dz = -1..1. With the own column's
# cell above, these are the 13 lexicographically positive neighbour cells: every pair of
# distinct neighbouring cells is visited from exactly one side.
_FORWARD_COLUMNS = np.array([(0, 1), (1, -1), (1, 0), (1, 1)], dtype=np.int64)


class _BodyGrid:
    """Uniform grid over the bodies, for body-body pairs in O(n) expected time.

    The cell is at least as wide as every "small" body, so two overlapping small bodies have
    the cells of their ``lo`` corners at most one apart on each axis: a body looks into its own
    cell (partners later in grid order) and the 13 forward neighbour cells. The cell is the
    widest body no larger than twice the median, grown so that at most 64 bodies stay wider:
    those "large" bodies are paired by sort-and-sweep instead of coarsening the grid.

    Cells are hashed into a power-of-two table of about 4n buckets (Warp's HashGrid idea),
    bits laid out as x|y|z in the grid's own axis order, whose z is the world axis needing the
    fewest cells. z never wraps, so the cells z-1, z, z+1 of a column are three consecutive
    buckets: one range lookup per column.
    x and y wrap; bucket mates from other cells are dropped by comparing exact keys. A larger
    table means fewer such mates but more memory to clear per call; 4n measured best.
    """

    def __init__(self, lo: np.ndarray, hi: np.ndarray):
        """lo, hi: (3, n) body corners [m], n >= 1."""
        self.lo, self.hi = lo, hi
        extent = np.maximum(np.maximum(hi[0] - lo[0], hi[1] - lo[1]), hi[2] - lo[2])
        cell = _grid_cell_size(lo, extent)
        is_small = extent * _CELL_INFLATION <= cell
        self.large = np.flatnonzero(~is_small)
        small = np.flatnonzero(is_small)
        corner = np.array([lo[0].min(), lo[1].min(), lo[2].min()])[:, None]
        coords = np.floor((np.take(lo, small, axis=1) - corner) / cell).astype(np.int64) + 1  # >= 1
        coords = coords[np.argsort([int(c.max(initial=0)) for c in coords])[::-1]]  # fewest cells last: z
        self._layout_table(coords)
        buckets = self._bucket(*coords)
        order = np.argsort(buckets)
        self.body = np.take(small, order)  # body id at each grid position (bucket order)
        self.coords = np.take(coords, order, axis=1)
        self.buckets = np.take(buckets, order)
        self.keys = _pack(self.coords)
        counts = np.bincount(buckets, minlength=self.table_size).astype(np.int32)
        self.bucket_stop = np.cumsum(counts, dtype=np.int32)  # int32: half the memory traffic
        self.bucket_start = self.bucket_stop - counts
        self.position_count = len(small)

    def _layout_table(self, coords: np.ndarray) -> None:
        """Choose the bucket bits for (3, s) cell coordinates."""
        bits = [(int(c.max(initial=0)) + 1).bit_length() for c in coords]  # room for the +1 neighbour
        budget = max(bits[2], (4 * coords.shape[1] - 1).bit_length())
        while sum(bits) > budget:
            bits[int(bits[1] > bits[0])] -= 1  # wrap x or y, never z
        self.masks = ((1 << bits[0]) - 1, (1 << bits[1]) - 1)
        self.shifts = (bits[1] + bits[2], bits[2])
        self.table_size = 1 << sum(bits)

    def _bucket(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        return ((x & self.masks[0]) << self.shifts[0]) | ((y & self.masks[1]) << self.shifts[1]) | z

    def small_pairs(self, positions: slice) -> np.ndarray:
        """Overlapping small-body pairs found from the grid positions ``positions``: (k, 2) body ids."""
        own = np.arange(self.position_count)[positions]
        keys = self.keys[positions]
        x, y, z = self.coords[:, positions]
        columns = np.concatenate([self._bucket(x + dx, y + dy, z) for dx, dy in _FORWARD_COLUMNS])
        # Row blocks: the own column (later bodies of this cell, then the cell above), then
        # each forward column's cells z-1..z+1.
        query = np.tile(own, len(_FORWARD_COLUMNS) + 1)
        starts = np.concatenate([own + 1, np.take(self.bucket_start, columns - 1)])
        stops = np.concatenate([np.take(self.bucket_stop, self.buckets[positions] + 1),
                                np.take(self.bucket_stop, columns + 1)])
        column_keys = np.concatenate([keys] + [keys + _pack(np.array([dx, dy, 0])) for dx, dy in _FORWARD_COLUMNS])
        return self._candidates(query, starts, stops, column_keys)

    def _candidates(self, query, starts, stops, column_keys) -> np.ndarray:
        """Body pairs (query[r], p) for grid positions p in [starts[r], stops[r]) whose cell is
        in the column column_keys[r] within one cell along z, and whose boxes overlap: (k, 2) ids."""
        rows, partners = _expand_ranges(starts, stops)
        dz = np.take(self.keys, partners) - np.take(column_keys, rows)  # in [-1, 1] only in that column
        keep = np.flatnonzero(np.abs(dz) <= 1)
        a, b = _overlapping(self.lo, self.hi, np.take(self.body, np.take(query, np.take(rows, keep))),
                            np.take(self.body, np.take(partners, keep)))
        return np.stack([a, b], axis=1)

    def large_pairs(self) -> np.ndarray:
        """Overlapping pairs that involve at least one large body: (k, 2) body ids."""
        other, index = _sweep_pairs(self.lo, self.hi, np.take(self.lo, self.large, axis=1),
                                    np.take(self.hi, self.large, axis=1))
        large = self.large[index]
        is_large = np.zeros(self.lo.shape[1], dtype=bool)
        is_large[self.large] = True
        # Skip self pairs, and see each large-large pair once (from its smaller-id side).
        keep = (other != large) & (~is_large[other] | (other < large))
        return np.stack([other[keep], large[keep]], axis=1)


def _grid_cell_size(lo: np.ndarray, extent: np.ndarray) -> float:
    """Grid cell [m]: see _BodyGrid. extent: (n,) widest side of each body [m]."""
    cell = float(extent[extent <= 2.0 * np.median(extent)].max())
    if len(extent) > _MAX_LARGE_BODIES:  # at most _MAX_LARGE_BODIES stay wider than the cell
        cell = max(cell, float(np.partition(extent, -_MAX_LARGE_BODIES - 1)[-_MAX_LARGE_BODIES - 1]))
    cell *= _CELL_INFLATION
    span = max(float(lo[axis].max() - lo[axis].min()) for axis in range(3))
    cell = max(cell, span / (_MAX_CELLS_PER_AXIS - 1))  # cell coordinates must fit 21 bits
    return cell if cell > 0.0 else 1.0  # all bodies are one point: any cell works


def _pack(coords: np.ndarray) -> np.ndarray:
    """Exact cell key of coordinates (3, ...) in [0, 2^21); offsets may be packed too, since
    key(c) + key(d) == key(c + d) while c + d stays in range."""
    return (coords[0] << (2 * _BITS_PER_AXIS)) + (coords[1] << _BITS_PER_AXIS) + coords[2]


def _sweep_pairs(a_lo, a_hi, b_lo, b_hi) -> tuple[np.ndarray, np.ndarray]:
    """All (i, j) with box a[i] overlapping box b[j], for a small set b: two (k,) intp arrays.

    Sort-and-sweep on the axis where the fewest (a, b) intervals overlap. On that axis a pair
    overlaps exactly when b starts inside a (found in b's sorted starts) or a starts strictly
    inside b (found in a's sorted starts); both candidate sets are filtered on all axes.
    Inputs: (3, na) and (3, nb) float64 corners [m].
    """
    if a_lo.shape[1] == 0 or b_lo.shape[1] == 0:
        return np.empty(0, dtype=np.intp), np.empty(0, dtype=np.intp)
    axis = _least_overlapping_axis(a_lo, a_hi, b_lo, b_hi)
    b_order = np.argsort(b_lo[axis])
    b_starts = b_lo[axis, b_order]
    ia, jb = _expand_ranges(np.searchsorted(b_starts, a_lo[axis], "left"),
                            np.searchsorted(b_starts, a_hi[axis], "right"))
    a_order = np.argsort(a_lo[axis])
    a_starts = a_lo[axis, a_order]
    jb2, ia2 = _expand_ranges(np.searchsorted(a_starts, b_lo[axis], "right"),
                              np.searchsorted(a_starts, b_hi[axis], "right"))
    i = np.concatenate([ia, a_order[ia2]])
    j = np.concatenate([b_order[jb], jb2])
    overlap = ((np.take(a_lo, i, axis=1) <= np.take(b_hi, j, axis=1))
               & (np.take(b_lo, j, axis=1) <= np.take(a_hi, i, axis=1))).all(axis=0)
    return i[overlap], j[overlap]


def _least_overlapping_axis(a_lo, a_hi, b_lo, b_hi) -> int:
    """Axis with the fewest overlapping (a, b) intervals, counted per a as
    #(b starting at or before a's end) - #(b ending before a's start)."""
    counts = [int((np.searchsorted(np.sort(b_lo[axis]), a_hi[axis], "right")
                   - np.searchsorted(np.sort(b_hi[axis]), a_lo[axis], "left")).sum()) for axis in range(3)]
    return int(np.argmin(counts))


def _canonical_pairs(pairs: np.ndarray, n: int) -> np.ndarray:
    """Pairs as (i, j) with i < j, sorted, as (k, 2) int32."""
    i, j = np.minimum(pairs[:, 0], pairs[:, 1]), np.maximum(pairs[:, 0], pairs[:, 1])
    keys = np.sort(i.astype(np.int64) * n + j)
    return np.stack([keys // n, keys % n], axis=1).astype(np.int32)


def body_pairs(lo, hi) -> np.ndarray:
    """All overlapping pairs among closed boxes [lo, hi] ((n, 3) [m]): (k, 2) int32, i < j, sorted."""
    lo, hi = _as_boxes(lo, hi, "lo", "hi")
    return _find_pairs(lo, hi, lambda work, n: [work(slice(0, n))])


def _find_pairs(lo: np.ndarray, hi: np.ndarray, map_chunks) -> np.ndarray:
    """body_pairs on validated (3, n) corners; map_chunks(work, n) runs work(slice) over range(n)."""
    if lo.shape[1] < 2:
        return np.empty((0, 2), dtype=np.int32)
    if lo.shape[1] < _GRID_MIN_BODIES:
        return _all_pairs(lo, hi)
    grid = _BodyGrid(lo, hi)
    found = map_chunks(grid.small_pairs, grid.position_count) + [grid.large_pairs()]
    return _canonical_pairs(np.concatenate(found), lo.shape[1])


def _all_pairs(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """body_pairs by testing every pair on x, then the survivors on y and z: (k, 2) int32, sorted."""
    x_lo, x_hi = lo[0], hi[0]
    on_x = (x_lo[:, None] <= x_hi[None, :]) & (x_lo[None, :] <= x_hi[:, None])
    a, b = np.nonzero(np.triu(on_x, k=1))  # row-major: sorted by a, then b
    a, b = _overlapping(lo, hi, a, b)
    return np.stack([a, b], axis=1).astype(np.int32)


def _touched(ids: np.ndarray, n: int) -> np.ndarray:
    touched = np.zeros(n, dtype=bool)
    touched[ids] = True
    return touched


# -- the broad phase ------------------------------------------------------------------------------
@dataclass(frozen=True)
class BroadPhaseResult:
    """Outcome of one broad phase over n bodies, k of them active.

    flags: (n,) uint8, FLAG_FLUID | FLAG_BODY | FLAG_STATIC per body (0: free flight on the CPU).
    active: (k,) int32 ids of the bodies with any flag, ascending.
    sphere_offset: (k,) int32 first index of each active body's spheres in the compacted sphere
        array (exclusive prefix sum of sphere_count).
    sphere_count: (k,) int32 spheres of each active body.
    total_active_spheres: length of the compacted sphere array.
    pairs: (p, 2) int32 overlapping body pairs (i < j), sorted; candidates for the narrow phase.
    wall_s: wall time of the broad phase [s].
    """

    flags: np.ndarray
    active: np.ndarray
    sphere_offset: np.ndarray
    sphere_count: np.ndarray
    total_active_spheres: int
    pairs: np.ndarray
    wall_s: float

    def active_sphere_indices(self, sphere_start) -> np.ndarray:
        """Indices of the active bodies' spheres in the full sphere array, in compacted order
        (the paper's Figure 4 position array is ``sphere_positions[indices]``).

        sphere_start: (n,) int, first sphere of each body in the full array. Returns (s,) int32.
        """
        sphere_start = _as_per_body(sphere_start, len(self.flags), "sphere_start", np.int64)
        shift = np.repeat(sphere_start[self.active] - self.sphere_offset, self.sphere_count)
        return (np.arange(self.total_active_spheres) + shift).astype(np.int32)


class BroadPhase:
    """Flags bodies touching the fluid, other bodies or the static scene (paper §5.2).

    threads: worker threads for the per-body work (1: run inline, no pool).
    margin: [m] added to every side of every body box, e.g. max speed * dt so that one broad
        phase covers a whole frame of substeps.
    Use as a context manager, or call :meth:`close`, to stop the worker threads.
    """

    def __init__(self, threads: int = DEFAULT_THREADS, margin: float = 0.0):
        if int(threads) != threads or threads < 1:
            raise ValueError(f"threads must be a positive integer, got {threads!r}")
        self.threads = int(threads)
        self.margin = _non_negative(margin, "margin")
        self._pool = ThreadPoolExecutor(self.threads, "broadphase") if self.threads > 1 else None
        self._statics = None  # (lo, hi, _StaticIndex) of the last static boxes

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __enter__(self) -> BroadPhase:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def run(self, body_lo, body_hi, fluid: FluidOccupancy | None, static_lo, static_hi, sphere_counts,
            awake=None) -> BroadPhaseResult:
        """Broad phase for n bodies.

        body_lo, body_hi: (n, 3) world AABB corners [m] of the bodies' spheres (margin not added).
        fluid: occupancy of the fluid, or None for no fluid.
        static_lo, static_hi: (m, 3) static scene AABB corners [m] (m may be 0), or None for none.
        sphere_counts: (n,) int, spheres per body.
        awake: (n,) bool or None (all awake). A sleeping body ignores static geometry and other
            sleeping bodies (it rests on them) but is still flagged by the fluid or an awake body.
        """
        t0 = time.perf_counter()
        body_lo, body_hi = _as_boxes(body_lo, body_hi, "body_lo", "body_hi")
        if static_lo is None and static_hi is None:
            static_lo = static_hi = np.empty((0, 3))
        statics = self._static_index(static_lo, static_hi)
        n = body_lo.shape[1]
        sphere_counts = _as_per_body(sphere_counts, n, "sphere_counts", np.int64)
        if np.any(sphere_counts < 0):
            raise ValueError("sphere_counts must be non-negative")
        awake = np.ones(n, dtype=bool) if awake is None else _as_per_body(awake, n, "awake", bool)
        if fluid is not None and not isinstance(fluid, FluidOccupancy):
            raise ValueError(f"fluid must be a FluidOccupancy or None, got {type(fluid).__name__}")
        body_lo, body_hi = body_lo - self.margin, body_hi + self.margin

        in_fluid, on_static = self._per_body_tests(body_lo, body_hi, fluid, statics)
        pairs = _find_pairs(body_lo, body_hi, self._map_chunks)
        pairs = pairs[awake[pairs[:, 0]] | awake[pairs[:, 1]]]
        flags = (in_fluid * FLAG_FLUID) | (_touched(pairs.ravel(), n) * FLAG_BODY) \
            | ((on_static & awake) * FLAG_STATIC)
        return self._compact(flags.astype(np.uint8), sphere_counts, pairs, t0)

    def _static_index(self, static_lo, static_hi) -> _StaticIndex:
        """The index of the static boxes, rebuilt only when they differ from the last call's
        (the static scene rarely changes; comparing is far cheaper than indexing)."""
        lo, hi = _as_boxes(static_lo, static_hi, "static_lo", "static_hi")
        cached = self._statics
        if cached is None or cached[0].shape != lo.shape or not (np.array_equal(cached[0], lo)
                                                                  and np.array_equal(cached[1], hi)):
            self._statics = cached = (lo, hi, _StaticIndex(lo, hi))
        return cached[2]

    def _per_body_tests(self, lo, hi, fluid, statics) -> tuple[np.ndarray, np.ndarray]:
        """Fluid and static contact per body, split over body chunks: two (n,) bool."""
        def test_chunk(chunk: slice):
            chunk_lo, chunk_hi = lo[:, chunk], hi[:, chunk]
            in_fluid = fluid._overlaps(chunk_lo, chunk_hi) if fluid is not None \
                else np.zeros(chunk_lo.shape[1], dtype=bool)
            return in_fluid, statics.touches(chunk_lo, chunk_hi)

        results = self._map_chunks(test_chunk, lo.shape[1])
        return np.concatenate([r[0] for r in results]), np.concatenate([r[1] for r in results])

    def _map_chunks(self, work, n: int) -> list:
        """work(slice) over up to ``threads`` contiguous chunks of range(n), results in chunk order."""
        parts = max(1, min(self.threads, n // _MIN_BODIES_PER_THREAD))
        bounds = np.linspace(0, n, parts + 1).astype(int)
        chunks = [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:])]
        if self._pool is None or parts == 1:
            return [work(chunk) for chunk in chunks]
        return list(self._pool.map(work, chunks))

    @staticmethod
    def _compact(flags, sphere_counts, pairs, t0) -> BroadPhaseResult:
        active = np.flatnonzero(flags).astype(np.int32)
        count = sphere_counts[active].astype(np.int32)
        offset = np.cumsum(count, dtype=np.int64) - count
        total = int(count.sum(dtype=np.int64))
        return BroadPhaseResult(flags, active, offset.astype(np.int32), count, total, pairs,
                                time.perf_counter() - t0)
