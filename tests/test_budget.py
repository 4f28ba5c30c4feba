"""Request budgets (sim/budget.py): lattice counts match the samplers, and World refuses a request
over budget before allocating, leaving the world as it was."""

import math
import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hetfluid_ros.sim import budget as B
from hetfluid_ros.sim import sampling
from hetfluid_ros.sim.rigid.spec import BodySpec
from hetfluid_ros.sim.scenes import parse_scene
from hetfluid_ros.sim.world import World

TINY = {"parameters": {"spacing": 0.03, "viscosity": 0.5},
        "fluid": [{"box": {"lo": [0.0, 0.0, 0.0], "hi": [0.12, 0.12, 0.12]}}],
        "static": [{"tank": {"name": "tank", "lo": [0.0, 0.0, 0.0], "hi": [0.4, 0.3, 0.4]}}]}
FAST = settings(max_examples=60, deadline=None, database=None)

coord = st.floats(-1.0, 1.0)
extent = st.floats(0.001, 0.3)
spacing = st.sampled_from([0.01, 0.02, 0.03, 0.0457])


# -- counts mirror the samplers ---------------------------------------------------------------------
@FAST
@given(lo=st.tuples(coord, coord, coord), size=st.tuples(extent, extent, extent), dx=spacing)
def test_fluid_box_count_is_the_sampled_count(lo, size, dx):
    lo = np.array(lo)
    hi = lo + np.array(size)
    assert B.fluid_box_count(lo, hi, dx) == len(sampling.fluid_box(lo, hi, dx))


@FAST
@given(size=st.tuples(extent, extent, extent), dx=spacing, thickness=st.floats(0.005, 0.08), open_top=st.booleans())
def test_static_counts_match_the_samplers(size, dx, thickness, open_top):
    lo, hi = np.zeros(3), np.array(size)
    built, kept = B.tank_counts(lo, hi, dx, thickness, open_top)
    assert kept == len(sampling.tank_walls(lo, hi, dx, thickness, open_top)) and built >= kept
    assert B.box_counts(lo, hi, dx)[1] >= len(sampling.solid_box_shell(lo, hi, dx, thickness))
    plane = sampling.plane_patch(np.zeros(3), np.array([0.0, 0.0, 1.0]), size[:2], dx, thickness)
    assert B.plane_counts(size[:2], dx, thickness) == (len(plane), len(plane))


def test_mesh_count_bounds_the_surface_samples():
    vertices = np.array([[0, 0, 0], [0.3, 0, 0], [0, 0.2, 0], [0, 0, 0.25]], float)
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    built, kept = B.mesh_counts(vertices, faces, 0.02)
    assert kept >= len(sampling.mesh_surface(vertices, faces, 0.02)) > 0
    assert B.mesh_counts(vertices * 1e200, faces, 0.02)[0] > 10**20  # absurd scales: huge, no overflow


def test_absurd_boxes_count_without_overflow():
    assert B.fluid_box_count([0, 0, 0], [1000, 1000, 1000], 0.02) == 50_000**3
    assert B.fluid_box_count([-1e308] * 3, [1e308] * 3, 1e-4) >= 10**300


# -- the budget's checks -------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs", [dict(max_particles=0), dict(max_bodies=-1), dict(max_particles=2.5),
                                    dict(max_bodies=True), dict(memory_headroom_mib=-1.0),
                                    dict(memory_headroom_mib=math.nan)])
def test_bad_limits_are_refused(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        B.Budget(**kwargs)


def test_reasons_give_the_numbers_and_the_way_out():
    b = B.Budget(max_particles=1000, max_bodies=3)
    with pytest.raises(B.BudgetError) as exc:
        b.check_particles("fluid box", 900, present=200)
    text = str(exc.value)
    assert "900 particles" in text and "200 present" in text and "max_particles=1,000" in text
    assert "budget.max_particles" in text and "--max-particles" in text
    with pytest.raises(B.BudgetError, match=r"4 bodies.*max_bodies=3.*budget\.max_bodies"):
        b.check_bodies("body 'x'", 4)
    b.check_bodies("body 'x'", 3)


def test_memory_headroom():
    free = B.available_host_bytes()
    assert free is not None and free > 0
    B.Budget(memory_headroom_mib=0).check_memory("small", 1 << 20, 1 << 20)
    with pytest.raises(B.BudgetError, match=r"MiB of host RAM.*must stay free.*memory_headroom_mib"):
        B.Budget(memory_headroom_mib=0).check_memory("huge", free, free)
    with pytest.raises(B.BudgetError, match="memory_headroom_mib"):
        B.Budget(memory_headroom_mib=free / B.MIB + 1).check_memory("anything", 1, 0)


# -- World --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def world():
    return World(parse_scene(TINY, "tiny.yaml").finalize("cpu"))


def _snapshot(w):
    return w.state.count, w.positions().copy(), w.body_names()


@pytest.mark.parametrize("side", [20.0, 1000.0])
def test_world_refuses_a_huge_fluid_box_before_allocating(world, side):
    count, x, bodies = _snapshot(world)
    tracemalloc.start()
    with pytest.raises(B.BudgetError) as exc:
        world.add_fluid_box([0.0, 0.0, 0.0], [side] * 3)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 1 << 20  # refused from the count, not after sampling
    requested = B.fluid_box_count([0, 0, 0], [side] * 3, world.model.config.spacing)
    assert f"{requested:,}" in str(exc.value) or f"{float(requested):.3g}" in str(exc.value)
    assert "max_particles=5,000,000" in str(exc.value)
    assert world.state.count == count and np.array_equal(world.positions(), x) and world.body_names() == bodies


def test_world_particle_limit_counts_fluid_and_boundary(world):
    present = world.state.count + world.model.boundary_count
    w = World(world.model, budget=B.Budget(max_particles=present + 8))
    box = ([1.0, 1.0, 1.0], [1.06, 1.06, 1.06])  # 2 x 2 x 2 lattice points at 3 cm
    assert w.add_fluid_box(*box) == 8
    with pytest.raises(B.BudgetError, match=f"8 particles on top of the {present + 8:,} present"):
        w.add_fluid_box(*box)
    assert w.state.count == world.state.count + 8


def test_world_memory_headroom_refuses_fluid(world):
    w = World(world.model, budget=B.Budget(memory_headroom_mib=1e9))
    with pytest.raises(B.BudgetError, match="host RAM"):
        w.add_fluid_box([1.0, 1.0, 1.0], [1.06, 1.06, 1.06])
    assert w.state.count == world.state.count


def test_world_body_limit(world):
    w = World(world.model, budget=B.Budget(max_bodies=2), max_spheres_per_body=500)
    ball = dict(shape="sphere", size=(0.03,), position=(0.2, 0.15, 0.3))
    w.add_body(BodySpec(name="a", **ball))
    w.add_body(BodySpec(name="b", **ball))
    with pytest.raises(B.BudgetError, match=r"body 'c' would make 3 bodies, more than max_bodies=2"):
        w.add_body(BodySpec(name="c", **ball))
    w.add_body(BodySpec(name="a", **dict(ball, position=(0.1, 0.15, 0.3))))  # a replacement adds none
    assert w.body_names() == ["a", "b"]


def test_on_cuda_device_bytes_are_checked_against_the_device(monkeypatch):
    monkeypatch.setattr(B, "device_free_bytes", lambda device: 100 * B.MIB)
    b = B.Budget(memory_headroom_mib=10)
    b.check_memory("fits", 1, 80 * B.MIB, "cuda:0")  # the device bytes do not count against host RAM
    with pytest.raises(B.BudgetError, match=r"about 95 MiB of cuda:0 memory, but only 100 MiB is free"):
        b.check_memory("too big", 1, 95 * B.MIB, "cuda:0")


def test_a_box_beyond_the_float_range_is_refused_with_a_count():
    """1e300 m extents make a particle count past 1e308: the message must still say it (fuzzing
    found an OverflowError here)."""
    from hetfluid_ros.sim.budget import Budget, BudgetError

    with pytest.raises(BudgetError, match="about 1e3"):
        Budget().check_fluid_box("box", (0.0, 0.0, 0.0), (0.25, 2e4, 1e300), 0.01)
