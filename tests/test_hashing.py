"""Hash-table neighbour queries equal brute force: negative and far coordinates, cell faces."""

import numpy as np
import pytest
import warp as wp

from hetfluid_ros.sim.hashing import SpatialHash


@wp.kernel
def neighbour_count_and_sum(grid: wp.uint64, queries: wp.array(dtype=wp.vec3), points: wp.array(dtype=wp.vec3),
                            radius: float, count: wp.array(dtype=int), index_sum: wp.array(dtype=wp.int64)):
    q = wp.tid()
    x = queries[q]
    it = wp.hash_grid_query(grid, x, radius)
    j = int(0)
    c = int(0)
    s = wp.int64(0)
    while wp.hash_grid_query_next(it, j):
        if wp.length_sq(points[j] - x) <= radius * radius:
            c += 1
            s += wp.int64(j) * wp.int64(j) + wp.int64(7)
    count[q] = c
    index_sum[q] = s


def _query(points, queries, cell, radius):
    table = SpatialHash(cell, "cpu", dim=16)  # a small grid wraps often: far points share buckets
    pts = wp.array(points.astype(np.float32), dtype=wp.vec3, device="cpu")
    qs = wp.array(queries.astype(np.float32), dtype=wp.vec3, device="cpu")
    table.build(pts)
    count = wp.zeros(len(queries), dtype=int, device="cpu")
    sums = wp.zeros(len(queries), dtype=wp.int64, device="cpu")
    wp.launch(neighbour_count_and_sum, len(queries), [table.id, qs, pts, radius, count, sums], device="cpu")
    return count.numpy(), sums.numpy()


def _brute(points, queries, radius):
    p, q = points.astype(np.float32), queries.astype(np.float32)
    d2 = ((q[:, None, :] - p[None, :, :]) ** 2).sum(-1, dtype=np.float32)
    hit = d2 <= np.float32(radius) * np.float32(radius)
    idx = np.arange(len(p), dtype=np.int64)
    return hit.sum(1), (hit * (idx * idx + 7)).sum(1)


@pytest.mark.parametrize("offset", [0.0, -3.7, 1000.0, -1000.0])
def test_same_table_queries_match_brute_force(offset):
    rng = np.random.default_rng(1)
    cell = 0.05
    pts = rng.uniform(-0.4, 0.4, (1500, 3)) + offset
    pts[:300] = np.round(pts[:300] / cell) * cell  # exactly on cell faces, edges and corners
    count, sums = _query(pts, pts, cell, cell)
    ref_count, ref_sums = _brute(pts, pts, cell)
    np.testing.assert_array_equal(count, ref_count)
    np.testing.assert_array_equal(sums, ref_sums)
    assert count.min() >= 1  # every point finds itself


def test_cross_table_query_with_other_cell_size():
    """The paper's mapping: query a table of one cell size from particles of another."""
    rng = np.random.default_rng(2)
    table_points = rng.uniform(-1, 1, (2000, 3))
    queries = rng.uniform(-1.1, 1.1, (500, 3))
    for cell, radius in [(0.02, 0.05), (0.2, 0.07), (0.1, 0.1)]:
        count, sums = _query(table_points, queries, cell, radius)
        ref_count, ref_sums = _brute(table_points, queries, radius)
        np.testing.assert_array_equal(count, ref_count)
        np.testing.assert_array_equal(sums, ref_sums)


def test_bad_cell_size_is_rejected():
    with pytest.raises(ValueError, match="cell_size"):
        SpatialHash(0.0, "cpu")
