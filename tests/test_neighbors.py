"""Fixed-capacity neighbour rows (sim/neighbors.py): the points within h, as brute force finds them;
a row too long for its capacity reruns the frame with longer rows (bit-identical to a run that never
overflowed), and a collapse past any row length stops with SimulationDiverged."""

import numpy as np
import pytest
import warp as wp

from hetfluid_ros.sim import neighbors
from hetfluid_ros.sim.boundary import WallCells, near_wall, wall_cells
from hetfluid_ros.sim.config import SolverConfig
from hetfluid_ros.sim.hashing import SpatialHash
from hetfluid_ros.sim.kernels import spiky
from hetfluid_ros.sim.model import ModelBuilder
from hetfluid_ros.sim.world import SimulationDiverged, World


class _Boundary:
    def __init__(self, points, h):
        self.positions = wp.array(points.astype(np.float32), dtype=wp.vec3, device="cpu")
        self.table = SpatialHash(h, "cpu", dim=16)
        self.table.build(self.positions)
        self.cells = wall_cells(self.positions, h)
        self.count = len(points)


@wp.kernel
def _point_ids(grid: wp.uint64, out: wp.array(dtype=int)):
    tid = wp.tid()
    out[tid] = wp.hash_grid_point_id(grid, tid)


def test_rows_hold_exactly_the_points_within_h_and_overflow_is_counted():
    rng = np.random.default_rng(3)
    h = 0.1
    x_np = rng.uniform(-0.3, 0.3, (400, 3)) - 5.0  # away from the origin: the hash wraps
    walls = rng.uniform(-0.35, 0.35, (300, 3)) - 5.0
    x = wp.array(x_np.astype(np.float32), dtype=wp.vec3, device="cpu")
    fluid = SpatialHash(h, "cpu", dim=16)
    fluid.build(x)
    bnd = _Boundary(walls, h)
    lst = neighbors.FixedNeighborList("cpu", 0.05, h)
    lst.build(fluid, x, bnd, _launches())
    ids = wp.zeros(len(x_np), dtype=int, device="cpu")
    wp.launch(_point_ids, len(x_np), [fluid.id, ids], device="cpu")
    r = lst.rows
    index, nf, nt = r.index.numpy(), r.fluid_count.numpy(), r.total_count.numpy()
    xf, wf = x_np.astype(np.float32), walls.astype(np.float32)
    for tid, i in enumerate(ids.numpy()):
        entries = [int(index[tid * r.row_stride + k * r.slot_stride]) for k in range(nt[tid])]
        near_f = np.flatnonzero(((xf - xf[i]) ** 2).sum(1, dtype=np.float32) < np.float32(h * h))
        near_w = np.flatnonzero(((wf - xf[i]) ** 2).sum(1, dtype=np.float32) < np.float32(h * h))
        assert sorted(entries[:nf[tid]]) == near_f.tolist() and sorted(entries[nf[tid]:]) == near_w.tolist()
    longest = int(nt.max())
    assert not lst.overflowed()
    lst.capacity = longest - 1  # negative control: a row that no longer fits is reported
    lst._resize(len(x_np))
    lst.build(fluid, x, bnd, _launches())
    assert lst.overflowed() and lst.longest == longest and lst.rows.total_count.numpy().max() == longest - 1


def _launches():
    from hetfluid_ros.sim.launches import LaunchCache

    return LaunchCache("cpu")


def _tank(**params):
    cfg = SolverConfig.from_mapping({"spacing": 0.02, **params})
    b = ModelBuilder(cfg)
    b.add_tank([0, 0, 0], [0.2, 0.1, 0.2])
    b.add_fluid_box([0, 0, 0], [0.1, 0.1, 0.12])
    return World(b.finalize("cpu"))


def _short_rows(world, capacity):
    lst = world.solver.neighbors
    lst.capacity = capacity
    lst._resize(lst.n)


def test_an_overflowed_frame_is_rerun_with_longer_rows_bit_identical():
    reference, short = _tank(), _tank()
    _short_rows(short, 8)  # far below the 33 a full kernel holds
    truncated = _tank()
    _short_rows(truncated, 8)
    truncated.solver.evaluate(truncated.state)  # negative control: truncated rows give other forces
    reference.solver.evaluate(reference.state)
    assert not np.array_equal(truncated.state.a.numpy(), reference.state.a.numpy())
    for _ in range(2):
        reference.step_frame()
        short.step_frame()
    assert short.solver.neighbors.capacity > 8
    assert np.array_equal(short.positions(), reference.positions())
    assert np.array_equal(short.velocities(), reference.velocities())


def test_a_collapse_past_any_row_length_stops_with_a_clear_error(monkeypatch):
    world = _tank()
    monkeypatch.setattr(neighbors, "MAX_CAPACITY", 16)
    _short_rows(world, 16)
    x0 = world.positions()
    with pytest.raises(SimulationDiverged, match="within h .* the fluid has collapsed"):
        world.step_frame()
    assert np.array_equal(world.positions(), x0)  # rolled back: no truncated state is left to publish


@wp.kernel
def _near(cells: WallCells, q: wp.array(dtype=wp.vec3), out: wp.array(dtype=int)):
    i = wp.tid()
    out[i] = 1 if near_wall(cells, q[i]) else 0


@pytest.mark.parametrize("offset", [0.0, -7.3])
def test_wall_cells_never_miss_a_sample_within_h(offset):
    rng = np.random.default_rng(4)
    h = 0.05
    samples = rng.uniform(-0.5, 0.5, (60, 3)) + offset
    samples[:20] = np.round(samples[:20] / h) * h  # on cell faces, edges and corners
    # queries at just under h from a sample, and anywhere
    d = rng.normal(size=(3000, 3))
    near = samples[rng.integers(0, 60, 3000)] + 0.99999 * h * d / np.linalg.norm(d, axis=1)[:, None]
    q = np.concatenate([near, rng.uniform(-0.7, 0.7, (3000, 3)) + offset]).astype(np.float32)
    pts = wp.array(samples.astype(np.float32), dtype=wp.vec3, device="cpu")
    out = wp.zeros(len(q), dtype=int, device="cpu")
    wp.launch(_near, len(q), [wall_cells(pts, h), wp.array(q, dtype=wp.vec3, device="cpu"), out], device="cpu")
    flagged = out.numpy() == 1
    d2 = ((q[:, None, :] - samples.astype(np.float32)[None]) ** 2).sum(-1).min(1)
    assert flagged[d2 < h * h].all()  # never "no wall" where a sample is within h
    assert (~flagged).sum() > 1000  # and it does rule out most of the far queries


@wp.kernel
def _walked_density(fluid_grid: wp.uint64, x: wp.array(dtype=wp.vec3), static_grid: wp.uint64,
                    xb: wp.array(dtype=wp.vec3), psi: wp.array(dtype=float), mass: float, h: float, scale: float,
                    walls_first: int, rho: wp.array(dtype=float)):
    """The density as the passes computed it before the rows: two hash walks (fluid, then walls)."""
    i = wp.tid()
    xi = x[i]
    fluid = float(0.0)
    q = wp.hash_grid_query(fluid_grid, xi, h)
    j = int(0)
    while wp.hash_grid_query_next(q, j):
        fluid += mass * spiky(wp.length_sq(xi - x[j]), h)
    walls = float(0.0)
    qb = wp.hash_grid_query(static_grid, xi, h)
    b = int(0)
    while wp.hash_grid_query_next(qb, b):
        walls += psi[b] * spiky(wp.length_sq(xi - xb[b]), h)
    total = float(0.0)
    if walls_first:  # the negative control: the same terms, summed in another order
        total = walls
        q2 = wp.hash_grid_query(fluid_grid, xi, h)
        while wp.hash_grid_query_next(q2, j):
            total += mass * spiky(wp.length_sq(xi - x[j]), h)
    else:
        total = fluid
        qb2 = wp.hash_grid_query(static_grid, xi, h)
        while wp.hash_grid_query_next(qb2, b):
            total += psi[b] * spiky(wp.length_sq(xi - xb[b]), h)
    rho[i] = scale * total


def test_row_sums_are_the_hash_walk_sums_bit_for_bit():
    """The rows hold the walk's non-zero terms in the walk's order, so the density is unchanged to
    the last bit; summing the same terms in another order is not (the test can tell)."""
    world = _tank()
    for _ in range(3):
        world.step_frame()  # a moving, mixed state, not the fresh lattice
    s, m, bnd = world.solver, world.model, world.solver.boundary
    s.evaluate(world.state)
    out = []
    for walls_first in (0, 1):
        rho = wp.zeros(world.state.count, dtype=float, device="cpu")
        wp.launch(_walked_density, world.state.count, [s.fluid_hash.id, world.state.x, bnd.table.id, bnd.positions,
                                                       bnd.psi, m.particle_mass, m.h, m.density_scale, walls_first,
                                                       rho], device="cpu")
        out.append(rho.numpy())
    assert np.array_equal(world.state.rho.numpy(), out[0])
    assert not np.array_equal(world.state.rho.numpy(), out[1])
