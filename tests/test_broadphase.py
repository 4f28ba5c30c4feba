"""CPU broad phase against brute-force O(n^2) numpy references.

Convention under test: boxes are closed, so touching faces, edges and corners overlap.
Coordinates are rounded to multiples of 1/8 in most scenes so that exact touching happens
often and is representable exactly in float64.
"""

import numpy as np
import pytest

from hetfluid_ros.sim import broadphase
from hetfluid_ros.sim.broadphase_kernels import core_count
from hetfluid_ros.sim.broadphase import (FLAG_BODY, FLAG_FLUID, FLAG_STATIC, BroadPhase, FluidOccupancy,
                                         body_pairs, static_overlaps)


# -- references -------------------------------------------------------------------------------
def brute_overlap_matrix(a_lo, a_hi, b_lo, b_hi):
    """(na, nb) bool: closed boxes a[i] and b[j] overlap."""
    return ((a_lo[:, None, :] <= b_hi[None, :, :]) & (b_lo[None, :, :] <= a_hi[:, None, :])).all(axis=2)


def brute_pairs(lo, hi):
    i, j = np.nonzero(np.triu(brute_overlap_matrix(lo, hi, lo, hi), k=1))
    return np.stack([i, j], axis=1).astype(np.int32)


def brute_fluid(lo, hi, particles, cell_size, padding):
    """A box touches the fluid iff it touches the closed, padded cell of some particle."""
    if len(particles) == 0:
        return np.zeros(len(lo), dtype=bool)
    cells = np.unique(np.floor(particles / cell_size), axis=0)
    return brute_overlap_matrix(lo, hi, cells * cell_size - padding, (cells + 1) * cell_size + padding).any(axis=1)


def random_boxes(rng, n, spread=4.0, size=0.6, large_fraction=0.0, grid=8.0):
    """n boxes centred in [-spread, spread]^3, rounded to 1/grid; some may be up to 5x larger."""
    centre = rng.uniform(-spread, spread, (n, 3))
    half = rng.uniform(0.0, size / 2, (n, 3))
    large = rng.random(n) < large_fraction
    half[large] *= 5.0
    lo, hi = np.round((centre - half) * grid) / grid, np.round((centre + half) * grid) / grid
    return lo, hi


def run_scene(rng, n=300, m=12):
    lo, hi = random_boxes(rng, n, large_fraction=0.05)
    static_lo, static_hi = random_boxes(rng, m, size=3.0)
    particles = rng.uniform(-3.0, 1.0, (2000, 3)).astype(np.float32)
    counts = rng.integers(0, 80, n)
    return lo, hi, static_lo, static_hi, particles, counts


# -- body-body pairs --------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(6))
def test_body_pairs_match_brute_force(seed):
    rng = np.random.default_rng(seed)
    lo, hi = random_boxes(rng, int(rng.integers(2, 500)), large_fraction=[0.0, 0.02, 0.3][seed % 3])
    np.testing.assert_array_equal(body_pairs(lo, hi), brute_pairs(lo, hi))


def test_body_pairs_with_many_large_bodies_and_points():
    """Half the bodies are 10x larger and some have zero extent: the large-body path."""
    rng = np.random.default_rng(7)
    lo, hi = random_boxes(rng, 400, size=0.3, large_fraction=0.5)
    hi[:40] = lo[:40]
    np.testing.assert_array_equal(body_pairs(lo, hi), brute_pairs(lo, hi))


def test_touching_faces_edges_and_corners_overlap():
    lo = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 1.0], [-1.0, -1.0, -1.0], [2.0 + 1e-12, 0, 0]])
    hi = lo + 1.0
    pairs = {tuple(p) for p in body_pairs(lo, hi)}
    assert (0, 1) in pairs  # shared face x = 1
    assert (0, 2) in pairs  # shared corner (1, 1, 1)
    assert (0, 3) in pairs  # shared corner (0, 0, 0)
    assert (1, 4) not in pairs  # 1e-12 gap


def test_far_apart_clusters_and_huge_coordinates():
    """Bodies a million metres apart: the wrapped grid table must not invent or lose pairs."""
    rng = np.random.default_rng(3)
    lo, hi = random_boxes(rng, 200)
    lo[100:] += 1e6
    hi[100:] += 1e6
    np.testing.assert_array_equal(body_pairs(lo, hi), brute_pairs(lo, hi))


def test_identical_boxes_all_pair():
    """20 boxes in one spot: more partners per body than the first scan keeps (PARTNER_SLOTS)."""
    lo = np.full((20, 3), -2.0)
    pairs = body_pairs(lo, lo.copy())
    assert broadphase.kernels.PARTNER_SLOTS < 19
    np.testing.assert_array_equal(pairs, brute_pairs(lo, lo))
    assert len(pairs) == 190 and pairs.dtype == np.int32


# -- static scene -----------------------------------------------------------------------------
@pytest.mark.parametrize("m", [0, 1, 5, 64, 65, 150])
def test_static_overlaps_match_brute_force(m):
    rng = np.random.default_rng(m)
    lo, hi = random_boxes(rng, 400)
    static_lo, static_hi = random_boxes(rng, m, size=2.0)
    expected = brute_overlap_matrix(lo, hi, static_lo, static_hi).any(axis=1) if m else np.zeros(400, bool)
    np.testing.assert_array_equal(static_overlaps(lo, hi, static_lo, static_hi), expected)


def test_resting_on_the_floor_touches_it():
    floor_lo, floor_hi = np.array([[-10.0, -10.0, -1.0]]), np.array([[10.0, 10.0, 0.0]])
    lo = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1e-9]])
    assert static_overlaps(lo, lo + 0.1, floor_lo, floor_hi).tolist() == [True, False]


# -- fluid occupancy --------------------------------------------------------------------------
@pytest.mark.parametrize("padding", [0.0, 0.25])
def test_occupancy_matches_brute_force_over_particles(padding):
    rng = np.random.default_rng(11)
    particles = np.round(rng.uniform(-3.0, 2.0, (3000, 3)) * 4) / 4  # many on cell faces
    particles = particles[particles[:, 2] < rng.uniform(-1, 1)]  # ragged surface
    lo, hi = random_boxes(rng, 600)
    fluid = FluidOccupancy.from_positions(particles, 0.5, padding=padding)
    np.testing.assert_array_equal(fluid.overlaps(lo, hi), brute_fluid(lo, hi, particles, 0.5, padding))


def test_occupancy_is_conservative_for_every_particle():
    """A box within ``padding`` of a particle (per axis, on either side) is always flagged."""
    rng = np.random.default_rng(12)
    particles = rng.uniform(-2.0, 2.0, (500, 3)).astype(np.float32)
    fluid = FluidOccupancy.from_positions(particles, 0.7, padding=0.1)
    gap = rng.uniform(0.0, 0.1, (500, 3))
    above_lo = particles + gap
    below_hi = particles - gap
    assert fluid.overlaps(above_lo, above_lo + 0.05).all()
    assert fluid.overlaps(below_hi - 0.05, below_hi).all()


def test_occupancy_from_cells_equals_from_positions():
    rng = np.random.default_rng(13)
    particles = rng.uniform(-5.0, 5.0, (1000, 3))
    lo, hi = random_boxes(rng, 300)
    from_positions = FluidOccupancy.from_positions(particles, 0.8, padding=0.1)
    from_cells = FluidOccupancy(np.floor(particles / 0.8).astype(np.int32), 0.8, padding=0.1)
    np.testing.assert_array_equal(from_positions.overlaps(lo, hi), from_cells.overlaps(lo, hi))
    assert from_cells.occupied_cell_count == len(np.unique(np.floor(particles / 0.8), axis=0))


def test_occupancy_coarsens_to_respect_max_cells_and_stays_conservative():
    rng = np.random.default_rng(14)
    particles = np.concatenate([rng.uniform(-1, 1, (500, 3)), rng.uniform(99, 101, (500, 3))])
    lo, hi = random_boxes(rng, 500, spread=100.0, size=4.0)
    fine = FluidOccupancy.from_positions(particles, 0.1)
    coarse = FluidOccupancy.from_positions(particles, 0.1, max_cells=1000)
    assert coarse.occupied.size <= 1000 and coarse.cell_size > fine.cell_size
    assert np.all(coarse.overlaps(lo, hi) >= fine.overlaps(lo, hi))
    np.testing.assert_array_equal(coarse.overlaps(lo, hi), brute_fluid(lo, hi, particles, coarse.cell_size, 0.0))


def test_single_cell_occupancy_is_the_fluid_aabb_test():
    particles = np.array([[0.1, 0.2, 0.3], [0.9, 0.8, 0.7]])
    fluid = FluidOccupancy.from_positions(particles, 1.0)
    assert fluid.occupied_cell_count == 1
    np.testing.assert_array_equal(fluid.aabb()[0], [0, 0, 0])
    np.testing.assert_array_equal(fluid.aabb()[1], [1, 1, 1])
    lo = np.array([[1.0, 1.0, 1.0], [1.01, 0.0, 0.0], [-0.5, -0.5, -0.5]])
    assert fluid.overlaps(lo, lo + 0.2).tolist() == [True, False, False]


def test_empty_fluid_overlaps_nothing():
    fluid = FluidOccupancy.from_positions(np.empty((0, 3), np.float32), 0.5, padding=1.0)
    assert fluid.is_empty and fluid.occupied_cell_count == 0
    lo = np.zeros((4, 3))
    assert not fluid.overlaps(lo, lo + 100.0).any()


# -- the broad phase --------------------------------------------------------------------------
@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("seed", range(3))
def test_run_flags_match_brute_force(seed, threads, monkeypatch):
    monkeypatch.setattr(broadphase, "MIN_BODIES_PER_THREAD", 1)  # 300 bodies: both threads really run
    rng = np.random.default_rng(100 + seed)
    lo, hi, static_lo, static_hi, particles, counts = run_scene(rng)
    fluid = FluidOccupancy.from_positions(particles, 0.6, padding=0.1)
    margin = 0.05
    result = BroadPhase(threads=threads, margin=margin).run(lo, hi, fluid, static_lo, static_hi, counts)
    assert result.threads == min(threads, core_count())
    wide_lo, wide_hi = lo - margin, hi + margin
    pairs = brute_pairs(wide_lo, wide_hi)
    in_pair = np.zeros(len(lo), dtype=bool)
    in_pair[pairs.ravel()] = True
    expected = (brute_fluid(wide_lo, wide_hi, particles.astype(np.float64), 0.6, 0.1) * FLAG_FLUID
                | in_pair * FLAG_BODY
                | brute_overlap_matrix(wide_lo, wide_hi, static_lo, static_hi).any(axis=1) * FLAG_STATIC)
    np.testing.assert_array_equal(result.flags, expected.astype(np.uint8))
    np.testing.assert_array_equal(result.pairs, pairs)
    assert len(set(result.flags.tolist())) > 3  # the scene exercises several flag combinations


def test_compaction_arrays_are_consistent():
    rng = np.random.default_rng(5)
    lo, hi, static_lo, static_hi, particles, counts = run_scene(rng)
    result = BroadPhase().run(lo, hi, FluidOccupancy.from_positions(particles, 0.6), static_lo, static_hi, counts)
    np.testing.assert_array_equal(result.active, np.flatnonzero(result.flags))
    assert result.active.dtype == result.sphere_offset.dtype == result.sphere_count.dtype == np.int32
    np.testing.assert_array_equal(result.sphere_count, counts[result.active])
    np.testing.assert_array_equal(result.sphere_offset, np.cumsum(result.sphere_count) - result.sphere_count)
    assert result.total_active_spheres == counts[result.active].sum()
    assert result.wall_s > 0.0
    assert min(result.stage_s) >= 0.0 and sum(result.stage_s) <= result.wall_s
    starts = np.cumsum(counts) - counts
    expected = np.concatenate([np.arange(starts[b], starts[b] + counts[b]) for b in result.active])
    np.testing.assert_array_equal(result.active_sphere_indices(starts), expected)


def test_results_do_not_depend_on_thread_count():
    """15,000 bodies, so that every thread gets thousands of them."""
    rng = np.random.default_rng(6)
    lo, hi = random_boxes(rng, 15000, spread=25.0, large_fraction=0.002)
    static_lo, static_hi = random_boxes(rng, 20, spread=25.0, size=10.0)
    counts = rng.integers(0, 80, len(lo))
    fluid = FluidOccupancy.from_positions(rng.uniform(-10.0, 5.0, (5000, 3)), 2.0)
    results = [BroadPhase(threads=threads, margin=0.02).run(lo, hi, fluid, static_lo, static_hi, counts)
               for threads in (1, 2)]
    assert len(results[0].pairs) > 100 and len(set(results[0].flags.tolist())) > 3
    assert [r.threads for r in results] == [1, min(2, core_count())]
    for field in ("flags", "active", "sphere_offset", "sphere_count", "pairs"):
        np.testing.assert_array_equal(getattr(results[1], field), getattr(results[0], field))
    assert results[1].total_active_spheres == results[0].total_active_spheres


def test_thread_count_defaults_to_every_core_and_is_capped():
    cores = core_count()
    assert BroadPhase().threads == BroadPhase(threads=0).threads == cores
    assert BroadPhase(threads=cores + 5).threads == cores
    assert BroadPhase(threads=1).threads == 1
    lo = np.arange(broadphase.MIN_BODIES_PER_THREAD * 2 - 1)[:, None] * np.full(3, 2.0)
    assert BroadPhase().run(lo, lo + 1.0, None, None, None, np.ones(len(lo), int)).threads == 1  # too few to split


def test_zero_bodies():
    result = BroadPhase(threads=2).run(np.empty((0, 3)), np.empty((0, 3)), None, None, None, np.empty(0, int))
    assert result.flags.shape == (0,) and result.flags.dtype == np.uint8
    assert result.active.shape == (0,) and result.pairs.shape == (0, 2)
    assert result.total_active_spheres == 0


def test_margin_widens_boxes():
    lo = np.array([[0.0, 0.0, 0.0], [1.2, 0.0, 0.0]])
    counts = np.array([3, 4])
    assert BroadPhase(margin=0.09).run(lo, lo + 1.0, None, None, None, counts).pairs.shape == (0, 2)
    result = BroadPhase(margin=0.1).run(lo, lo + 1.0, None, None, None, counts)
    assert result.pairs.tolist() == [[0, 1]] and result.flags.tolist() == [FLAG_BODY, FLAG_BODY]


def test_sleeping_bodies_ignore_statics_and_each_other_but_not_fluid_or_awake_bodies():
    floor_lo, floor_hi = np.array([[-10.0, -10.0, -1.0]]), np.array([[10.0, 10.0, 0.0]])
    lo = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0],  # two sleepers resting on the floor, touching
                   [5.0, 0.0, 0.0], [5.5, 0.0, 0.0],  # a sleeper hit by an awake body
                   [-5.0, 0.0, 3.0]])  # a sleeper in the fluid
    awake = np.array([False, False, False, True, False])
    fluid = FluidOccupancy.from_positions(np.array([[-4.5, 0.5, 3.5]]), 1.0)
    result = BroadPhase().run(lo, lo + 1.0, fluid, floor_lo, floor_hi, np.ones(5, int), awake=awake)
    assert result.flags.tolist() == [0, 0, FLAG_BODY, FLAG_BODY | FLAG_STATIC, FLAG_FLUID]
    assert result.pairs.tolist() == [[2, 3]]


# -- input validation -------------------------------------------------------------------------
def good_inputs():
    lo = np.zeros((3, 3))
    return dict(body_lo=lo, body_hi=lo + 1.0, fluid=None, static_lo=np.zeros((1, 3)), static_hi=np.ones((1, 3)),
                sphere_counts=np.ones(3, int))


@pytest.mark.parametrize("field, value, message", [
    ("body_lo", np.zeros((3, 2)), "body_lo"),
    ("body_hi", np.zeros((4, 3)) + 1.0, "body_hi"),
    ("body_hi", np.array([[1.0, 1.0, np.nan]] * 3), "body_hi"),
    ("body_hi", -np.ones((3, 3)), "body_lo must be <= body_hi"),
    ("static_lo", np.array([[np.inf, 0.0, 0.0]]), "static_lo"),
    ("static_hi", np.zeros((2, 3)), "static_hi"),
    ("sphere_counts", np.ones(2, int), "sphere_counts"),
    ("sphere_counts", -np.ones(3, int), "sphere_counts"),
    ("awake", np.ones(4, bool), "awake"),
    ("fluid", np.zeros((5, 3)), "fluid"),
])
def test_bad_run_inputs_name_the_argument(field, value, message):
    inputs = good_inputs()
    inputs[field] = value
    with pytest.raises(ValueError, match=message):
        BroadPhase().run(**inputs)


@pytest.mark.parametrize("make, message", [
    (lambda: BroadPhase(threads=-1), "threads"),
    (lambda: BroadPhase(threads=1.5), "threads"),
    (lambda: BroadPhase(margin=-0.1), "margin"),
    (lambda: FluidOccupancy.from_positions(np.zeros((2, 3)), 0.0), "cell_size"),
    (lambda: FluidOccupancy.from_positions(np.zeros((2, 2)), 1.0), "positions"),
    (lambda: FluidOccupancy.from_positions(np.array([[np.nan, 0.0, 0.0]]), 1.0), "positions"),
    (lambda: FluidOccupancy.from_positions(np.zeros((2, 3)), 1.0, padding=-1.0), "padding"),
    (lambda: FluidOccupancy(np.zeros((2, 3)), 1.0), "integer"),
    (lambda: FluidOccupancy(np.zeros((2, 3), int), 1.0, max_cells=0), "max_cells"),
    (lambda: FluidOccupancy(np.full((1, 3), 2**60), 1.0), "cells"),
])
def test_bad_constructor_inputs_name_the_argument(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_automatic_thread_choice_follows_the_faster_and_probes_less_while_it_loses():
    choice = broadphase._ThreadChoice()
    assert choice.pick(1) == 1  # one thread allowed: nothing to choose
    first = choice.pick(8)
    choice.record(first, 1.0)
    second = choice.pick(8)
    choice.record(second, 0.1 if second == 8 else 1.0)
    assert {first, second} == {1, 8}
    picks = []
    for _ in range(200):  # 8 threads stay faster: 1 thread is tried rarely, ever more rarely
        t = choice.pick(8)
        picks.append(t)
        choice.record(t, 0.1 if t == 8 else 1.0)
    probes = [k for k, t in enumerate(picks) if t == 1]
    assert 1 <= len(probes) <= 4 and np.all(np.diff(probes) > choice.FIRST_INTERVAL)
    for _ in range(64):  # now the cores are busy: 8 threads slow down past one thread, the new choice
        t = choice.pick(8)
        choice.record(t, 5.0 if t == 8 else 1.0)
    assert [choice.pick(8) for _ in range(3)] == [1, 1, 1]
