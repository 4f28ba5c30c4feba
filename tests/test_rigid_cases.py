"""Validation cases at coarse resolution, with the acceptance bounds where the coarse run meets
them and stated looser bounds where it does not; plus tunnelling and overlapping spawns."""

import numpy as np
import pytest

from hetfluid_ros.bench import validate_rigid as vr
from hetfluid_ros.sim.config import SolverConfig
from hetfluid_ros.sim.model import ModelBuilder
from hetfluid_ros.sim.rigid.spec import BodySpec
from hetfluid_ros.sim.world import World


def test_restitution_and_contact_time():
    r = vr.case_restitution("cpu", quick=True)
    assert r["restitution_error"] < 0.03
    assert r["contact_time_error"] < 0.10
    # bodies of 125 and 368 spheres, flat, edge, corner, teapot: the body's e, not the sphere pair's
    assert set(r["body_restitution"]) == {f"{n}_{v:g}" for n, v in vr.QUICK_LANDINGS}
    assert r["body_restitution_max_error"] < 0.05


def test_body_restitution_follows_the_requested_e():
    # negative control: the same measurement at e = 0.8 must read 0.8, not the 0.5 of the case
    b = vr.body_bounce("cpu", "box_flat", 5.0, e=0.8)
    assert b["separated"] and b["e"] == pytest.approx(0.8, rel=0.05)


@pytest.mark.parametrize("coupling", ["boundary", "dem"])
def test_momentum_is_conserved_through_collisions(coupling):
    r = vr.case_momentum("cpu", quick=True, coupling=coupling)
    assert min(r["body_speed_change"]) > 0.05  # every body was really hit
    assert r["momentum_drift"] < 1e-5


def test_stack_stays_upright():
    r = vr.case_stack("cpu", quick=True, duration=1.0)
    assert r["max_tilt_deg"] < 2.0
    assert r["max_lateral_drift"] < 0.005
    assert r["top_height"] > 0.42  # nothing sank or collapsed


def test_incline_sticks_below_the_friction_angle_and_slides_at_the_coulomb_rate_above():
    stick = vr.slide_on_incline("cpu", 20.0, 0.5, 0.2)  # tan 20 deg = 0.36 < 0.5
    assert abs(stick["creep"]) < vr.STICK_BOUND and abs(stick["displacement"]) < 2e-4
    slide = vr.slide_on_incline("cpu", 30.0, 0.3, 0.2)  # a = g (sin - mu cos) = 2.36 m/s^2
    assert slide["acceleration_error"] < vr.SLIDE_BOUND
    assert slide["displacement"] > 0.03  # and it did slide (not stuck in a lattice hollow)


def test_aligned_stack_is_held_by_friction_and_slides_without():
    # two 6 cm boxes sphere on sphere, the top one 2 mm off: friction 0.5 holds it, friction 0 lets it slide
    held = vr.aligned_stack("cpu", 0.5, 0.3, boxes=2, offset=0.002, size=0.06)
    free = vr.aligned_stack("cpu", 0.0, 0.3, boxes=2, offset=0.002, size=0.06)
    assert held["max_tilt_deg"] < 2.0 and held["max_lateral_drift"] < 2e-4
    assert free["max_lateral_drift"] > vr.ALIGNED_SLIDE  # the negative control slides


def test_floating_box_draft_coarse():
    # dx = 0.02 m: the box is 4 particles tall; draft measured to the SPH half-density surface
    r = vr.floating_draft("cpu", quick=True, coupling="boundary", duration=1.2)
    assert r["draft_error"] < 0.05
    assert r["max_tilt_deg"] < 5.0
    # at rest the fluid's force on the box (~/bodies/wrenches) is its weight; while it falls in, not
    assert r["wrench_weight_error"] < 0.03, r
    assert r["wrench_weight_error_first_0_1_s"] > 0.1, r


def floor_world(**params):
    cfg = SolverConfig.from_mapping({"spacing": 0.02, "sleep_time": 0.0, **params})
    b = ModelBuilder(cfg)
    b.add_plane([0, 0, 0], [0, 0, 1], [1.0, 1.0], name="floor")
    return World(b.finalize("cpu"))


@pytest.mark.parametrize("shape,size", [("box", (0.1, 0.1, 0.1)), ("sphere", (0.01,))])
def test_no_tunnelling_through_the_floor_at_5_m_s(shape, size):
    w = floor_world()
    w.add_body(BodySpec("b", shape, size, position=(0.0, 0.0, 0.12), linear_velocity=(0.0, 0.0, -5.0),
                        density=1000.0, restitution=0.3))
    lowest, rebound = np.inf, 0.0
    for _ in range(20):
        w.step_frame()
        lowest = min(lowest, float(w.rigid_sphere_positions()[:, 2].min()))
        rebound = max(rebound, float(w.body_velocities()[0][0, 2]))
    assert lowest > -0.01  # sphere centres never reach the wall samples' layer (z = -0.01)
    assert 0.0 < rebound < 5.0  # it bounced, and slower than it came (no energy gain)


def test_bodies_spawned_overlapping_separate_gently():
    w = floor_world(gravity=[0.0, 0.0, 0.0])
    w.add_body(BodySpec("a", "box", (0.1, 0.1, 0.1), position=(0.0, 0.0, 0.3)))
    q = (0.1, 0.2, 0.3, 0.93)  # tilted, so the two sphere lattices do not interlock
    w.add_body(BodySpec("b", "box", (0.1, 0.1, 0.1), position=(0.07, 0.0, 0.3), orientation=q))
    w.add_body(BodySpec("far", "box", (0.05, 0.05, 0.05), position=(3.0, 0.0, 0.3)))  # flies free meanwhile
    w.step_frame()
    assert w.rigid.any_separating and w.last_frame_info()["cpu_bodies"] == 1  # both kinds in one window
    for _ in range(29):
        w.step_frame()
    v = np.linalg.norm(w.body_velocities()[0], axis=1)
    assert v.max() < 2.0 * w.model.config.max_separation_speed
    s = w.rigid_sphere_positions().astype(np.float64)
    n_a = w.rigid.arrays.sphere_count[0]
    gap = np.linalg.norm(s[:n_a, None, :] - s[None, n_a:, :], axis=2).min()
    assert gap > 0.019  # no sphere pair overlaps any more (contact distance 2 r = 0.02 m)
    np.testing.assert_allclose((w.rigid.arrays.mass[:, None] * w.rigid.arrays.v).sum(axis=0), 0.0, atol=1e-9)


def test_body_spawned_in_fluid_displaces_it():
    cfg = SolverConfig.from_mapping({"spacing": 0.02, "sleep_time": 0.0})
    b = ModelBuilder(cfg)
    b.add_tank([0, 0, 0], [0.3, 0.3, 0.3])
    b.add_fluid_box([0, 0, 0], [0.3, 0.3, 0.16])
    w = World(b.finalize("cpu"))
    n0 = w.state.count
    w.step_frame()
    w.add_body(BodySpec("cube", "box", (0.08, 0.08, 0.08), position=(0.15, 0.15, 0.08), density=700.0))
    for _ in range(15):
        w.step_frame()
    assert w.state.count < n0  # the particles inside the cube were removed
    assert np.linalg.norm(w.body_velocities()[0][0]) < 1.0
    assert np.abs(w.velocities()).max() < 2.0
