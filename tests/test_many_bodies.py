"""The many_bodies scene: sizes, a sane layout (in the tank, no spawn overlap, flyers that never meet
in flight), and at 64 bodies on the CPU device heterogeneous against gpu_all: bit-identical, with
the bed asleep and the flyers off the narrow phase."""

import dataclasses

import numpy as np
import pytest

from hetfluid_ros.bench import many_bodies_bench
from hetfluid_ros.sim.broadphase import body_pairs
from hetfluid_ros.sim.rigid.bodies import body_shape
from hetfluid_ros.sim.scenes import many_bodies

G = 9.81


def test_sizes_are_16_s_squared():
    data = many_bodies.scene_data()
    assert sum(np.prod(b["grid"]["count"]) for b in data["bodies"]) == 10_000 == many_bodies.DEFAULT_BODIES
    assert many_bodies.bed_count(10_000) == 2_500 and many_bodies.side_of(64) == 2
    spec = many_bodies.scene(64).bodies[0]
    assert body_shape(spec, spec.sphere_radius, 0.02, 0.04, 100, False).spheres.sphere_count == 8
    for bad in (0, 100, 10_001, 64.5, True):
        with pytest.raises(ValueError, match=r"16 s\^2"):
            many_bodies.side_of(bad)


def boxes_at(specs, t: float):
    """Corners of the (unrotated) box bodies after ``t`` s of free flight."""
    x = np.array([s.position for s in specs]) + t * np.array([s.linear_velocity for s in specs])
    x[:, 2] -= 0.5 * G * t * t
    half = 0.5 * np.array([s.size for s in specs])
    return x - half, x + half


def first_meeting(specs, times):
    """The first of ``times`` [s] at which two airborne bodies' boxes touch (None: never)."""
    for t in times:
        lo, hi = boxes_at(specs, t)
        airborne = np.flatnonzero(lo[:, 2] > 0.0)
        if len(body_pairs(lo[airborne], hi[airborne])):
            return t
    return None


def test_layout_is_inside_the_tank_apart_and_never_meets_in_flight():
    scene = many_bodies.scene(576)
    tank = next(s for s in scene.static if s["name"] == "tank")
    lo, hi = boxes_at(scene.bodies, 0.0)
    assert np.all(lo[:, :2] >= tank["lo"][:2] + 0.05) and np.all(hi[:, :2] <= tank["hi"][:2] - 0.05)
    assert len(body_pairs(lo, hi)) == 0  # no spawn overlap (touching boxes would count)
    bed = many_bodies.bed_count(576)
    assert np.allclose(lo[:bed, 2], 0.0) and np.all(lo[bed:, 2] > 0.16)  # bed on the floor, flyers above the walls
    times = np.linspace(0.0, 0.9, 46)  # 20 ms apart: boxes 4 cm tall pass each other in > 20 ms below 4 m/s
    assert first_meeting(scene.bodies[bed:], times) is None
    # negative control: a flyer thrown down faster onto the one below it meets it
    a, b = scene.bodies[bed], scene.bodies[bed + 4 * 36]  # layers 0 and 4: one spot, 10 cm apart
    assert a.position[:2] == b.position[:2] and b.position[2] - a.position[2] == pytest.approx(0.1)
    faster = dataclasses.replace(b, linear_velocity=(0.0, 0.0, -2.0))
    assert first_meeting([a, faster], times) is not None
    # the flyers land over 0.2-0.95 s (bottoms at the floor)
    v0, z0 = np.array([s.linear_velocity[2] for s in scene.bodies[bed:]]), lo[bed:, 2]
    landing = (v0 + np.sqrt(v0 * v0 + 2 * G * z0)) / G
    assert 0.2 < landing.min() < 0.25 and 0.85 < landing.max() < 0.95


def test_heterogeneous_equals_gpu_all_with_most_bodies_off_the_narrow_phase():
    # 1/240 s frames and sleep_time 5 ms: the bed is asleep within 3 frames (the scene's 0.2 s would take 13
    # 1/60 s frames, 6 s here)
    r = many_bodies_bench.run("cpu", bodies=64, frames=1, reps=1, max_warmup=3,
                              parameters={"sleep_time": 0.005, "frame_dt": 1 / 240}, progress=lambda s: None)
    assert r["bit_identical"] and r["max_pose_difference"] == 0.0
    assert r["warmup_frames"] <= 3  # the bed fell asleep
    het, gpu = r["modes"]["heterogeneous"], r["modes"]["gpu_all"]
    assert het["sleeping_fraction"] == gpu["sleeping_fraction"] == 0.25
    assert gpu["active_fraction"] == 0.75 and gpu["free_fraction"] == 0.0  # every awake body, every substep
    assert het["active_fraction"] < 0.1 and het["free_fraction"] > 0.65  # the flyers fly free
    assert het["ips"] > 0 and gpu["ips"] > 0 and r["speedup_het_over_gpu_all"] > 0


def test_static_solids_enter_the_broad_phase_as_their_own_boxes():
    from hetfluid_ros.sim.broadphase import static_overlaps
    from hetfluid_ros.sim.rigid.solver import RigidSolver

    model = many_bodies.scene(64).finalize("cpu")
    rigid = RigidSolver(model)
    rigid._rebuild_static()
    assert len(rigid.static_lo) == 7  # open tank: floor and 4 walls; the pool's 2 walls (no cubes of samples)
    # a box resting on the floor touches it, one 1 mm above it does not (the solids are exact)
    resting = np.array([[1.2, 0.7, 0.0], [1.2, 0.7, 0.001]]) - model.origin  # inside the 1.37 x 0.94 m tank
    flags = static_overlaps(resting, resting + 0.04, rigid.static_lo, rigid.static_hi)
    assert flags.tolist() == [True, False]
