"""Issue 7 item 5 on the CPU device: bodies never tunnel, spawns inside walls or bodies resolve
gently, piles fall asleep and stay still, friction holds on a slope. Small scenes; the full-size
cases are hetfluid_ros.bench.stress_rigid_cases."""

import math

import numpy as np
import pytest

from hetfluid_ros.bench import stress_rigid_cases as cases
from hetfluid_ros.sim.config import SolverConfig
from hetfluid_ros.sim.model import ModelBuilder
from hetfluid_ros.sim.rigid.sleep import contact_islands, islands_to_sleep, wake_islands
from hetfluid_ros.sim.rigid.spec import BodySpec
from hetfluid_ros.sim.world import World

R = 0.5 * cases.SPACING  # body sphere radius [m]
PENETRATION_BOUND = 0.25 * R  # deepest sphere-wall overlap allowed during an impact [m]


@pytest.mark.parametrize("speed", [30.0, 50.0])
def test_box_hitting_the_floor_fast_does_not_tunnel(speed):
    r = cases.case_floor_impact("cpu", speed=speed, duration=0.02)
    assert r["outcome"] == "stable" and r["nan_count"] == 0
    assert r["max_penetration"] < PENETRATION_BOUND  # sampled at every contact substep
    assert r["escaped"] == 0  # no sphere centre below the floor's first sample layer
    assert r["final_lowest_z"] > 0.0  # it bounced off, every sphere above the floor
    assert r["energy_drift"] < 0.0  # the impact lost energy


def test_box_landing_on_a_corner_at_50_m_s_does_not_tunnel():
    r = cases.case_floor_impact("cpu", speed=50.0, duration=0.02, orientation=cases.CORNER_DOWN)
    assert r["outcome"] == "stable" and r["escaped"] == 0 and r["final_lowest_z"] > 0.0
    assert r["max_penetration"] < 0.6 * R  # one sphere takes the hit: deeper than a face, far from through


def test_ball_hitting_a_4cm_wall_at_50_m_s_stays_in_front_of_it():
    r = cases.case_wall_impact("cpu", speed=50.0, duration=0.02)
    assert r["outcome"] == "stable"
    assert r["escaped"] == 0 and r["final_x"] < 0.30
    assert r["max_penetration"] < PENETRATION_BOUND
    assert r["energy_drift"] < 0.0


def floor_world(**params):
    cfg = SolverConfig.from_mapping({"spacing": cases.SPACING, "sleep_time": 0.0, **params})
    b = ModelBuilder(cfg)
    b.add_plane([0, 0, 0], [0, 0, 1], [1.0, 1.0], name="floor")
    b.add_box([0.3, -0.5, 0.0], [1.3, 0.5, 1.0], name="block")  # a 1 m solid block
    return World(b.finalize("cpu"))


def test_body_spawned_30mm_into_the_floor_is_pushed_out_upwards():
    w = floor_world()
    w.add_body(BodySpec("b", "box", (0.1, 0.1, 0.1), position=(0.0, 0.0, 0.05 - 0.03)))
    x0 = w.body_poses()[1][0].copy()
    np.testing.assert_allclose(x0[:2], 0.0, atol=1e-9)  # the shortest way out of a floor is up
    assert 0.02 < x0[2] - 0.02 < 0.03  # raised by at most the depth: it rests in the floor's hollows
    for _ in range(3):
        w.step_frame()
    assert w.rigid_sphere_positions()[:, 2].min() > 0.004 - 1e-4  # touching, not inside
    assert np.linalg.norm(w.body_velocities()[0][0]) < 0.05  # and not launched


def test_body_spawned_in_a_side_wall_leaves_by_the_nearer_face():
    w = floor_world()
    w.add_body(BodySpec("b", "box", (0.06, 0.06, 0.06), position=(0.31, 0.0, 0.2)))  # 4 cm into the block
    x = w.body_poses()[1][0]
    # out along -x: its face at most 0.3 dx into the block surface (x = 0.3), in the hollows of its samples
    assert 0.3 - 0.03 < x[0] < 0.3 - 0.03 + 0.006 and abs(x[1]) < 1e-9 and abs(x[2] - 0.2) < 1e-9


def test_body_spawned_deep_inside_a_solid_is_rejected_with_the_reason():
    w = floor_world()
    w.add_body(BodySpec("ok", "box", (0.05, 0.05, 0.05), position=(0.0, 0.0, 0.3)))
    with pytest.raises(ValueError, match=r"'deep'.*inside static geometry"):
        w.add_body(BodySpec("deep", "box", (0.04, 0.04, 0.04), position=(0.8, 0.0, 0.5)))
    assert w.body_names() == ["ok"]


def test_overlapping_spawns_separate_no_faster_than_the_cap_and_gain_no_energy():
    # the stress case's 10 boxes of 0.1 m within 5 cm: all apart within 0.1 s (before, two boxes
    # whose lattices interlocked at an edge stayed 0.53 r deep for good)
    r = cases.case_overlapping_spawn("cpu", count=10, spread=0.05, size=0.1, duration=0.15)
    assert r["outcome"] == "stable" and r["flagged"] == 10
    assert r["max_speed"] <= r["cap"]
    assert r["energy_drift"] <= 1.0  # peak kinetic energy within sum(M cap^2 / 2)
    assert r["escaped"] == 0  # all apart by the end


def test_impact_rebound_is_not_capped():
    # a one-sphere ball at 5 m/s onto a one-sphere-layer static floor rebounds with e = 0.5, far above the 2 m/s cap
    cfg = SolverConfig.from_mapping({"spacing": 0.02, "sleep_time": 0.0, "gravity": [0.0, 0.0, 0.0]})
    b = ModelBuilder(cfg)
    b.add_body(BodySpec("floor", "box", (0.2, 0.2, 0.05), position=(0, 0, -0.025), static=True, sphere_radius=0.025,
                        friction=0.0))
    b.add_body(BodySpec("ball", "sphere", (0.025,), sphere_radius=0.025, position=(0.025, 0.025, 0.03),
                        linear_velocity=(0.0, 0.0, -5.0), density=800.0, restitution=0.5, friction=0.0))
    w = World(b.finalize("cpu"))
    for _ in range(3):
        w.step_frame()
    assert w.body_velocities()[0][1, 2] == pytest.approx(2.5, rel=0.03)


def test_pile_falls_asleep_and_stays_still():
    r = cases.case_pile("cpu", side=2, box=0.04, duration=1.5)  # asleep at 1.22 s on the CPU device (flat floor)
    assert r["outcome"] == "stable" and r["escaped"] == 0
    assert r["asleep_at"] is not None and r["asleep_at"] < 1.4
    assert r["sleeping"] == r["bodies"] == 8
    assert r["creep_after_sleep"] == 0.0


def test_box_on_a_slope_below_the_friction_angle_sticks():
    slope = math.radians(15.0)  # tan 15 deg = 0.27 < mu = 0.5
    cfg = SolverConfig.from_mapping({"spacing": 0.02, "sleep_time": 0.0})
    b = ModelBuilder(cfg)
    normal = (-math.sin(slope), 0.0, math.cos(slope))
    b.add_plane([0, 0, 0], normal, [1.0, 1.0], name="slope")
    w = World(b.finalize("cpu"))
    q = (0.0, -math.sin(0.5 * slope), 0.0, math.cos(0.5 * slope))  # turned onto the slope
    w.add_body(BodySpec("b", "box", (0.06, 0.06, 0.06), position=tuple(0.034 * np.array(normal)), orientation=q,
                        friction=0.5))
    for _ in range(12):
        w.step_frame()  # settle
    x0 = w.body_poses()[1][0].copy()
    for _ in range(15):
        w.step_frame()
    # viscous friction alone creeps at F_t / sum(c_t) ~ 0.6 mm/s here: 150 um in these 0.25 s
    assert np.linalg.norm(w.body_poses()[1][0] - x0) < 2e-5


def test_islands_sleep_together_and_wake_together():
    pairs = np.array([[0, 1], [1, 2], [3, 4]])
    np.testing.assert_array_equal(contact_islands(6, pairs), [0, 0, 0, 3, 3, 5])
    rest = np.array([0.6, 0.7, 0.1, 0.6, 0.6, 0.6])
    fall, _ = islands_to_sleep(rest, np.ones(6, bool), pairs, 0.5)
    np.testing.assert_array_equal(fall, [False, False, False, True, True, True])  # body 2 holds its island awake
    asleep = np.array([True, True, True, False, False, False])
    island = np.array([7, 7, 7, -1, -1, -1])
    woken = wake_islands(asleep, island, np.array([False, True, False, False, False, False]))
    np.testing.assert_array_equal(woken, [True, True, True, False, False, False])
