"""Compiled loops of the CPU broad phase: one numba ``prange`` iteration per body, GIL released.

Why numba rather than a native extension: numba and llvmlite install as wheels wherever numpy
does, so ``pip install`` (and ament_python's setup.py) needs no compiler or build step;
``nogil=True`` releases the GIL for the whole call, so the broad phase runs beside the thread
that launches GPU work; ``prange`` spreads the bodies over numba's thread pool
(``numba.set_num_threads`` chooses how many cores); and the loops stay one Python source next
to their numpy callers. The price is compiling each function on its first call: ``cache=True``
keeps the machine code in ``__pycache__`` (seconds, once per machine and source version), and
:func:`warm_up` pays it up front, before any timed or real-time window.

Every iteration reads shared inputs and writes only its own body's outputs, so the results do
not depend on the thread count. The float arithmetic follows the closed-box predicates operation
for operation (no fastmath), so the flags equal tests/test_broadphase.py's brute-force references.
Only serial stretches are O(n) bookkeeping (the grid's counting sort, grouping pairs).

Array layouts: boxes are (n, 3) float64, C order (a body's six corner values lie together).
"""

from __future__ import annotations

import contextlib
import os
import threading

# The broad phase runs in short bursts, once a window. OpenMP's default is to spin between them,
# taking the cores the simulation, cloud and other processes need (on the loaded 2-core machine,
# find_pairs at 2,304 bodies took 312 ms a window spinning against 1.9 ms passive): sleep
# instead. Read when numba first loads its OpenMP layer; a value the user set wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numba  # noqa: E402
import numpy as np  # noqa: E402
from numba import njit, prange  # noqa: E402

_SERIAL = dict(nogil=True, cache=True)
# small scalar helpers, inlined into the per-body loops
_INLINE = dict(nogil=True, cache=True, inline="always")
_PARALLEL = dict(parallel=True, nogil=True, cache=True)

BITS_PER_AXIS = 21  # three grid cell coordinates packed into one int64 key
MAX_CELLS_PER_AXIS = (1 << BITS_PER_AXIS) - 2  # one spare cell on each side for neighbour offsets
CELL_INFLATION = 1.0 + 1e-6  # keeps "overlap => neighbouring cells" true under rounding
MAX_LARGE_BODIES = 64  # at most this many bodies wider than the grid cell: tested against all bodies instead

# numba's fallback 'workqueue' threading layer aborts the process if two threads enter parallel
# code at once; the broad phase may run on a worker thread while another thread pairs bodies.
PARALLEL_LOCK = threading.RLock()


def core_count() -> int:
    """The most threads the broad phase uses: numba's pool (one per CPU of the machine), but no
    more than the CPUs this process may run on (a container's affinity mask can be smaller)."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else numba.config.NUMBA_NUM_THREADS
    return max(1, min(int(numba.config.NUMBA_NUM_THREADS), cpus))


@contextlib.contextmanager
def threads(count: int):
    """Run this thread's parallel loops on ``count`` threads (numba's setting is per calling thread)."""
    previous = numba.get_num_threads()
    if count == previous:  # set_num_threads checks the pool each call: skip it when nothing changes
        yield
        return
    numba.set_num_threads(count)
    try:
        yield
    finally:
        numba.set_num_threads(previous)


# -- per-body tests -----------------------------------------------------------------------------
@njit(**_INLINE)
def _cell_span(a, b, padding, cell, origin, dim):
    """Block cells [first, stop) that the closed interval [a, b] widened by ``padding`` touches:
    closed cell k touches it iff ceil((a - pad) / h) - 1 <= k <= floor((b + pad) / h); clipped to
    [0, dim] in float, so a far box cannot overflow int64."""
    first = np.ceil((a - padding) / cell) - 1.0 - origin
    stop = np.floor((b + padding) / cell) - origin + 1.0
    return np.int64(min(max(first, 0.0), dim)), np.int64(min(max(stop, 0.0), dim))


@njit(**_PARALLEL)
def body_tests(lo, hi, margin, padding, cell, origin, shape, sums, starts, started, ends, not_ended,
               wide_lo, wide_hi, extent, in_fluid, on_static):
    """Every per-body test in one parallel pass (each pass costs a wake-up of the thread pool).

    lo, hi: (n, 3) boxes [m], written widened by ``margin`` to wide_lo, wide_hi; extent[i] = the
    widened box's widest side. Fluid (skipped if the block is empty): padding, cell [m], origin
    (3,) float64 world cell of block cell 0, shape (3,) int64, sums the flat 3D summed-area
    table with a leading zero plane per axis. Statics (m may be 0): the per-axis bit sets of
    broadphase._StaticIndex, starts/ends (3, m) ascending, started/not_ended (3, m + 1, words).
    in_fluid[i], on_static[i] = whether box i touches an occupied padded cell / a static box.

    Returns (boxes that are non-finite or inverted, then the smallest and largest widened lo
    corner per axis). The searches are written out: a helper taking arrays would count their
    references on every call, which costs more than the search.
    """
    s0, s1 = (shape[1] + 1) * (shape[2] + 1), shape[2] + 1
    d0, d1, d2 = np.float64(shape[0]), np.float64(shape[1]), np.float64(shape[2])
    fluid = shape[0] * shape[1] * shape[2] > 0
    m, words = starts.shape[1], started.shape[2]
    sets = np.empty((lo.shape[0] if m else 0, 6), np.int64)
    bad = 0
    low0 = low1 = low2 = np.inf
    high0 = high1 = high2 = -np.inf
    for i in prange(lo.shape[0]):
        ok = True
        for axis in range(3):
            a, b = lo[i, axis], hi[i, axis]
            ok = ok and np.isfinite(a) and np.isfinite(b) and a <= b
            wide_lo[i, axis], wide_hi[i, axis] = a - margin, b + margin
        bad += not ok
        x0, y0, z0, x1, y1, z1 = wide_lo[i, 0], wide_lo[i, 1], wide_lo[i, 2], wide_hi[i, 0], wide_hi[i, 1], wide_hi[i, 2]
        extent[i] = max(x1 - x0, y1 - y0, z1 - z0)
        low0, low1, low2 = min(low0, x0), min(low1, y0), min(low2, z0)
        high0, high1, high2 = max(high0, x0), max(high1, y0), max(high2, z0)
        touches = False
        if fluid:
            a0, a1 = _cell_span(x0, x1, padding, cell, origin[0], d0)
            b0, b1 = _cell_span(y0, y1, padding, cell, origin[1], d1)
            c0, c1 = _cell_span(z0, z1, padding, cell, origin[2], d2)
            if a0 < a1 and b0 < b1 and c0 < c1:
                a0, a1, b0, b1 = a0 * s0, a1 * s0, b0 * s1, b1 * s1
                touches = (sums[a1 + b1 + c1] - sums[a0 + b1 + c1] - sums[a1 + b0 + c1] - sums[a1 + b1 + c0]
                           + sums[a0 + b0 + c1] + sums[a0 + b1 + c0] + sums[a1 + b0 + c0] - sums[a0 + b0 + c0]) > 0
        in_fluid[i] = touches
        hit = False
        if m:
            # per axis: statics starting at or before the box's end (searchsorted 'right'), and
            # statics ending before its start ('left')
            for axis in range(3):
                low, high, x = 0, m, wide_hi[i, axis]
                while low < high:
                    mid = (low + high) >> 1
                    if starts[axis, mid] <= x:
                        low = mid + 1
                    else:
                        high = mid
                sets[i, 2 * axis] = low
                low, high, x = 0, m, wide_lo[i, axis]
                while low < high:
                    mid = (low + high) >> 1
                    if ends[axis, mid] < x:
                        low = mid + 1
                    else:
                        high = mid
                sets[i, 2 * axis + 1] = low
            sx, ex, sy, ey, sz, ez = sets[i, 0], sets[i, 1], sets[i, 2], sets[i, 3], sets[i, 4], sets[i, 5]
            for w in range(words):
                if (started[0, sx, w] & not_ended[0, ex, w] & started[1, sy, w] & not_ended[1, ey, w]
                        & started[2, sz, w] & not_ended[2, ez, w]):
                    hit = True
                    break
        on_static[i] = hit
    return bad, low0, low1, low2, high0, high1, high2


@njit(**_SERIAL)
def flag_bodies(in_fluid, on_static, awake, pairs, sphere_counts):
    """The flags (n,) uint8 (FLUID 1 | BODY 2 | STATIC 4, static contact only while awake) and
    the Figure 4 arrays: active ids, their sphere offsets and counts (int32), the sphere total."""
    n = in_fluid.shape[0]
    flags = np.empty(n, np.uint8)
    for i in range(n):
        flags[i] = np.uint8(1) * in_fluid[i] | np.uint8(4) * (on_static[i] and awake[i])
    for p in range(pairs.shape[0]):
        flags[pairs[p, 0]] |= np.uint8(2)
        flags[pairs[p, 1]] |= np.uint8(2)
    active = np.flatnonzero(flags).astype(np.int32)
    count = np.empty(active.shape[0], np.int32)
    offset = np.empty(active.shape[0], np.int32)
    total = 0
    for k in range(active.shape[0]):
        count[k] = sphere_counts[active[k]]
        offset[k] = total
        total += sphere_counts[active[k]]
    return flags, active, offset, count, total


# -- body-body pairs --------------------------------------------------------------------------
BUCKETS_PER_BODY = 8  # hash table size per small body: fewer bucket mates against more table to scan
PARTNER_SLOTS = 8  # partners kept per body in the first pass; a body with more is scanned again
SCAN_BLOCK = 4096  # buckets per block of the parallel prefix sum
# The neighbour cells a small body scans (_scan): its own cell's later bodies, the cell above, and
# the forward columns (dx, dy) = (0, 1), (1, -1), (1, 0), (1, 1) over dz = -1..1. These are the 13
# lexicographically positive neighbours: every pair of distinct neighbouring cells is visited from
# exactly one side.


@njit(**_SERIAL)
def _bit_length(v):
    bits = 0
    while v > 0:
        v >>= 1
        bits += 1
    return bits


@njit(**_INLINE)
def _bucket(x, y, z, x_mask, y_mask, y_bits, z_cells):
    """Hash bucket of grid cell (x, y, z): x and y wrap at their masks, z never does, so the
    cells z-1, z, z+1 of a column are consecutive buckets."""
    return (((x & x_mask) << y_bits) | (y & y_mask)) * z_cells + z


@njit(**_INLINE)
def _pack(x, y, z):
    """Exact cell key of coordinates in [0, 2^21); key(c) + key(d) == key(c + d) while in range."""
    return (x << (2 * BITS_PER_AXIS)) + (y << BITS_PER_AXIS) + z


@njit(**_PARALLEL)
def _prefix_sums(counts, first):
    """first[b] = counts[0] + ... + counts[b] (inclusive), in parallel blocks of SCAN_BLOCK."""
    blocks = (counts.shape[0] + SCAN_BLOCK - 1) // SCAN_BLOCK
    block_start = np.empty(blocks + 1, np.int64)
    for k in prange(blocks):
        total = 0
        for b in range(k * SCAN_BLOCK, min((k + 1) * SCAN_BLOCK, counts.shape[0])):
            total += counts[b]
        block_start[k + 1] = total
    block_start[0] = 0
    for k in range(blocks):  # serial, no array expression: each would be one more parallel loop
        block_start[k + 1] += block_start[k]
    for k in prange(blocks):
        total = block_start[k]
        for b in range(k * SCAN_BLOCK, min((k + 1) * SCAN_BLOCK, counts.shape[0])):
            total += counts[b]
            first[b] = total


@njit(**_PARALLEL)
def build_grid(lo, hi, awake, extent, bounds):
    """Uniform grid over the bodies, hashed into a table of about BUCKETS_PER_BODY buckets per body.

    The cell is the widest body no larger than twice the median extent (estimated on at most
    ~256 bodies: the cell sets only the speed, never the result), grown so that at most
    MAX_LARGE_BODIES stay wider. Every other ("small") body is at most one cell wide, so two
    overlapping small bodies have the cells of their ``lo`` corners at most one apart on each
    axis. The grid's z is the world axis with the fewest cells and never wraps (see _bucket);
    bucket mates from other cells are told apart by their exact keys. Bodies are counting-sorted
    by bucket (ascending ids within one), and their boxes, keys and awake flags copied in that
    order, so a column's candidates are read from consecutive memory.

    extent: (n,) widest side of each box; bounds: smallest and largest lo corner per axis (6,).
    Returns (coords (n, 3) int64 grid cell of each body (-1: large); layout (4,) the _bucket
    constants; first (T + 1,) int64, bucket b holding grid positions [first[b], first[b + 1]);
    position (n,) of each small body; grid_key (s,); grid_box (s, 6) lo | hi; grid_body (s,);
    grid_awake (s,)).
    """
    n = lo.shape[0]
    sample = np.sort(extent[::max(1, n // 256)])
    limit = sample[(sample.shape[0] - 1) // 2] + sample[sample.shape[0] // 2]  # twice the median
    cell = 0.0
    wider = 0
    for i in prange(n):  # reductions: the widest body within the limit, and how many exceed it
        cell = max(cell, extent[i] if extent[i] <= limit else 0.0)
        wider += extent[i] > limit
    if wider > MAX_LARGE_BODIES:  # the (MAX_LARGE_BODIES + 1)-th widest body sets the cell
        widest = np.sort(extent[extent > limit])
        cell = max(cell, widest[wider - MAX_LARGE_BODIES - 1])
    cell *= CELL_INFLATION
    span = max(bounds[3] - bounds[0], bounds[4] - bounds[1], bounds[5] - bounds[2])
    cell = max(cell, span / (MAX_CELLS_PER_AXIS - 1))
    if cell == 0.0:
        cell = 1.0  # all bodies are one point: any cell works
    top = np.empty(3, np.int64)  # largest cell coordinate per world axis (cells start at 1: room for -1)
    for axis in range(3):
        top[axis] = np.int64(np.floor((bounds[3 + axis] - bounds[axis]) / cell)) + 1
    az = 0 if top[0] <= min(top[1], top[2]) else (1 if top[1] <= top[2] else 2)  # fewest cells: grid z
    ax, ay = (az + 1) % 3, (az + 2) % 3
    x_bits, y_bits = _bit_length(top[ax] + 1), _bit_length(top[ay] + 1)  # room for the +1 neighbour
    z_cells = top[az] + 2  # 0 ... top + 1: the neighbours of every body's cell
    while x_bits + y_bits > 0 and (np.int64(1) << (x_bits + y_bits)) * z_cells > BUCKETS_PER_BODY * n:
        if y_bits > x_bits:
            y_bits -= 1  # wrap x or y, never z
        else:
            x_bits -= 1
    x_mask, y_mask = (np.int64(1) << x_bits) - 1, (np.int64(1) << y_bits) - 1
    table = (np.int64(1) << (x_bits + y_bits)) * z_cells
    coords = np.empty((n, 3), np.int64)
    bucket = np.empty(n, np.int64)
    small_count = 0
    for i in prange(n):
        if extent[i] * CELL_INFLATION <= cell:
            x = np.int64(np.floor((lo[i, ax] - bounds[ax]) / cell)) + 1
            y = np.int64(np.floor((lo[i, ay] - bounds[ay]) / cell)) + 1
            z = np.int64(np.floor((lo[i, az] - bounds[az]) / cell)) + 1
            coords[i, 0], coords[i, 1], coords[i, 2] = x, y, z
            bucket[i] = _bucket(x, y, z, x_mask, y_mask, y_bits, z_cells)
            small_count += 1
        else:
            coords[i, 0] = -1
    counts = np.zeros(table, np.int64)  # a parallel fill: the table is ~BUCKETS_PER_BODY x n
    for i in range(n):
        if coords[i, 0] >= 0:
            counts[bucket[i]] += 1
    first = np.empty(table + 1, np.int64)
    _prefix_sums(counts, first)
    first[table] = small_count
    position = np.empty(n, np.int64)
    grid_body = np.empty(small_count, np.int64)
    for i in range(n - 1, -1, -1):  # counting sort; first[b] ends at bucket b's first position
        if coords[i, 0] >= 0:
            first[bucket[i]] -= 1
            position[i] = first[bucket[i]]
            grid_body[position[i]] = i
    grid_key = np.empty(small_count, np.int64)
    grid_box = np.empty((small_count, 6))
    grid_awake = np.empty(small_count, np.bool_)
    for p in prange(small_count):
        i = grid_body[p]
        grid_key[p] = _pack(coords[i, 0], coords[i, 1], coords[i, 2])
        for k in range(3):
            grid_box[p, k], grid_box[p, 3 + k] = lo[i, k], hi[i, k]
        grid_awake[p] = awake[i]
    layout = np.array([x_mask, y_mask, y_bits, z_cells])
    return coords, layout, first, position, grid_key, grid_box, grid_body, grid_awake


@njit(**_PARALLEL)
def _scan(bodies, lo, hi, awake, coords, layout, first, position, grid_key, grid_box, grid_body, grid_awake,
          out, out_at, room, counts):
    """For each body i = bodies[t]: the bodies whose boxes overlap its box, each pair of bodies
    found from one side only, pairs of two sleepers skipped. The first room[t] ids go to
    out[out_at[t]:], unordered; counts[t] = how many there are. An empty ``bodies`` scans every
    body, t = i, with PARTNER_SLOTS places at out[i * PARTNER_SLOTS:] (out_at and room unused).

    A small body looks at its cell's later bodies, the cell above, and the other 12 forward
    neighbour cells (see above); a large body tests every small body and the later large
    ones. The loop body is written out: helpers taking arrays would count their references on
    every call, which doubled the time."""
    x_mask, y_mask, y_bits, z_cells = layout[0], layout[1], layout[2], layout[3]
    every = bodies.shape[0] == 0
    scanned = lo.shape[0] if every else bodies.shape[0]
    for t in prange(scanned):  # no `continue` or tuple lookups inside: either keeps numba from parallelising
        if every:  # int64 like the ids in ``bodies`` (a prange index is unsigned: mixed, they type as float)
            i = np.int64(t)
            at, limit = i * PARTNER_SLOTS, PARTNER_SLOTS
        else:
            i, at, limit = bodies[t], out_at[t], room[t]
        found, wake = 0, awake[i]
        x0, y0, z0, x1, y1, z1 = lo[i, 0], lo[i, 1], lo[i, 2], hi[i, 0], hi[i, 1], hi[i, 2]
        if coords[i, 0] < 0:
            for j in range(lo.shape[0]):
                if (coords[j, 0] >= 0 or j > i) and j != i and (wake or awake[j]) \
                        and lo[j, 0] <= x1 and x0 <= hi[j, 0] and lo[j, 1] <= y1 and y0 <= hi[j, 1] \
                        and lo[j, 2] <= z1 and z0 <= hi[j, 2]:
                    if found < limit:
                        out[at + found] = j
                    found += 1
        else:
            x, y, z = coords[i, 0], coords[i, 1], coords[i, 2]
            key = _pack(x, y, z)
            for column in range(5):
                if column == 0:  # later bodies of the own cell, then the cell above: dz 0 or 1
                    own = _bucket(x, y, z, x_mask, y_mask, y_bits, z_cells)
                    start, stop, column_key, lowest = position[i] + 1, first[own + 2], key, 0
                else:  # the forward columns (dx, dy) = (0, 1), (1, -1), (1, 0), (1, 1), dz -1..1
                    dx = 0 if column == 1 else 1
                    dy = 1 if column == 1 else column - 3
                    below = _bucket(x + dx, y + dy, z - 1, x_mask, y_mask, y_bits, z_cells)
                    start, stop, lowest = first[below], first[below + 3], -1
                    column_key = key + _pack(dx, dy + 1, 0) - _pack(0, 1, 0)  # dy may be -1: no negative shift
                for p in range(start, stop):
                    dz = grid_key[p] - column_key
                    if lowest <= dz <= 1 and (wake or grid_awake[p]) \
                            and grid_box[p, 0] <= x1 and x0 <= grid_box[p, 3] and grid_box[p, 1] <= y1 \
                            and y0 <= grid_box[p, 4] and grid_box[p, 2] <= z1 and z0 <= grid_box[p, 5]:
                        if found < limit:
                            out[at + found] = grid_body[p]
                        found += 1
        counts[t] = found


@njit(**_PARALLEL)
def find_pairs(lo, hi, awake, extent, bounds):
    """All overlapping pairs (i < j) of closed boxes [lo, hi] where body i or j is awake,
    sorted: (k, 2) int32. extent, bounds: see build_grid (from body_tests).

    The first scan keeps up to PARTNER_SLOTS partners per body; the rare bodies with more are
    scanned again into exactly sized storage. The pairs found (from either side) are then
    grouped by their smaller id, and each group sorted."""
    n = lo.shape[0]
    if n < 2:
        return np.empty((0, 2), np.int32)
    coords, layout, first, position, grid_key, grid_box, grid_body, grid_awake = build_grid(lo, hi, awake, extent, bounds)
    # The O(n) bookkeeping below is written as serial loops: in a parallel function every numpy
    # array expression becomes a parallel loop, and each wakes the pool and joins it again,
    # which costs more than these few stores per body.
    nothing = np.empty(0, np.int64)
    slots = np.empty(n * PARTNER_SLOTS, np.int64)
    counts = np.empty(n, np.int64)
    _scan(nothing, lo, hi, awake, coords, layout, first, position, grid_key, grid_box, grid_body, grid_awake,
          slots, nothing, nothing, counts)
    found_at = np.empty(n, np.int64)  # where each body's partners are: slots, or extra if crowded
    crowded_count = extra_size = 0
    for i in range(n):
        found_at[i] = i * PARTNER_SLOTS
        if counts[i] > PARTNER_SLOTS:
            crowded_count += 1
            extra_size += counts[i]
    extra = np.empty(extra_size, np.int64)
    if crowded_count:
        crowded, extra_at = np.empty(crowded_count, np.int64), np.empty(crowded_count, np.int64)
        extra_room = np.empty(crowded_count, np.int64)
        k = at = 0
        for i in range(n):
            if counts[i] > PARTNER_SLOTS:
                crowded[k], extra_at[k], extra_room[k], found_at[i] = i, at, counts[i], at
                at += counts[i]
                k += 1
        _scan(crowded, lo, hi, awake, coords, layout, first, position, grid_key, grid_box, grid_body, grid_awake,
              extra, extra_at, extra_room, np.empty(crowded_count, np.int64))
    offsets = np.empty(n + 1, np.int64)  # pairs whose smaller id is each body, then their offsets
    for i in range(n + 1):
        offsets[i] = 0
    for i in range(n):
        found = extra if counts[i] > PARTNER_SLOTS else slots
        for k in range(found_at[i], found_at[i] + counts[i]):
            offsets[min(i, found[k]) + 1] += 1
    fill = np.empty(n, np.int64)
    for i in range(n):
        offsets[i + 1] += offsets[i]
        fill[i] = offsets[i]
    partner = np.empty(offsets[n], np.int64)
    for i in range(n):
        found = extra if counts[i] > PARTNER_SLOTS else slots
        for k in range(found_at[i], found_at[i] + counts[i]):
            owner = min(i, found[k])
            partner[fill[owner]] = max(i, found[k])
            fill[owner] += 1
    pairs = np.empty((offsets[n], 2), np.int32)
    for i in prange(n):
        for a in range(offsets[i] + 1, offsets[i + 1]):  # insertion sort: a body has few partners
            value, b = partner[a], a - 1
            while b >= offsets[i] and partner[b] > value:
                partner[b + 1] = partner[b]
                b -= 1
            partner[b + 1] = value
        for p in range(offsets[i], offsets[i + 1]):
            pairs[p, 0], pairs[p, 1] = i, partner[p]
    return pairs
