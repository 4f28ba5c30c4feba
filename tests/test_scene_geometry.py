"""Scene geometry that means what it says: fluid lattices inside their box, per-face tank friction,
and the optional `domain` box whose leavers are removed and counted."""

import json

import numpy as np
import pytest

from hetfluid_ros.sim import budget, sampling
from hetfluid_ros.sim.scenes import SceneError, load_scene, parse_scene
from hetfluid_ros.sim.world import World


@pytest.mark.parametrize("lo, hi, dx", [
    ((0.0, 0.0, 0.0), (0.25, 0.3, 0.4), 0.02),       # 12.5 spacings along x: 12 particles, centred
    ((-0.1, 0.2, 0.0), (0.0, 0.2487, 0.0999), 0.0081),
    ((0.0, 0.0, 0.0), (0.1, 0.1, 0.2), 0.1 / 15),    # whole spacings despite float rounding
    ((0.0, 0.0, 0.0), (0.146, 0.0487, 0.292), 0.0121667),  # a/12 written to 7 digits: still 12 x 4 x 24
])
def test_fluid_lattice_fits_inside_its_box_with_half_a_spacing_to_each_face(lo, hi, dx):
    lo, hi = np.array(lo), np.array(hi)
    x = sampling.fluid_box(lo, hi, dx)
    counts = np.floor((hi - lo) / dx + 1e-3).astype(int)
    assert len(x) == np.prod(counts) == budget.fluid_box_count(lo, hi, dx)
    gap_lo, gap_hi = x.min(axis=0) - lo, hi - x.max(axis=0)
    assert np.all(gap_lo >= 0.4995 * dx) and np.all(gap_hi >= 0.4995 * dx)
    assert np.allclose(gap_lo, gap_hi)  # centred
    assert np.allclose(np.diff(np.unique(np.round(x[:, 0], 9))), dx)  # the spacing itself, never stretched


def test_the_old_rule_overhung_the_box():
    """Negative control: round(L/dx) particles from lo put the last cell past hi (0.25 / 0.02)."""
    lo, hi, dx = 0.0, 0.25, 0.02
    n_old = int(np.round((hi - lo) / dx + 0.01))  # 13 (12.5 rounded up)
    assert lo + n_old * dx > hi
    assert sampling.fluid_axis_count(lo, hi, dx) * dx <= hi - lo


def test_a_fluid_block_thinner_than_a_spacing_is_a_named_error():
    data = {"parameters": {"spacing": 0.02}, "fluid": [{"box": {"lo": [0, 0, 0], "hi": [0.1, 0.015, 0.1]}}]}
    with pytest.raises(SceneError, match=r"fluid\[0\]\.box: 0.015 m along y is thinner than one particle spacing"):
        parse_scene(data)


def test_dam_break_side_and_end_walls_are_free_slip_the_floor_is_not():
    model = load_scene("dam_break", {"spacing": 0.146 / 12}).finalize("cpu")
    xb, friction = model.boundary_positions_host, model.boundary_friction.numpy()
    side = (xb[:, 1] < 0.0) | (xb[:, 1] > 0.0487)
    side &= (xb[:, 2] > 0.0) & (xb[:, 0] > 0.0) & (xb[:, 0] < 0.584)  # not the floor or end walls' edges
    floor = (xb[:, 2] < 0.0) & (xb[:, 1] > 0.0) & (xb[:, 1] < 0.0487)
    ends = (xb[:, 0] < 0.0) & (xb[:, 2] > 0.0) & (xb[:, 1] > 0.0) & (xb[:, 1] < 0.0487)
    assert side.any() and np.all(friction[side] == 0.0)
    assert ends.any() and np.all(friction[ends] == 0.0)  # docs/dam_break.md: no resolved wall layer
    assert np.all(friction[floor] == 1.0)


def test_tank_friction_faces_are_checked():
    data = {"static": [{"tank": {"lo": [0, 0, 0], "hi": [0.1, 0.1, 0.1], "friction": {"sides": 0.0}}}]}
    with pytest.raises(SceneError, match=r"static\[0\]\.tank\.friction\.sides: unknown key"):
        parse_scene(data)
    data["static"][0]["tank"]["friction"] = {"walls_y": -1}
    with pytest.raises(SceneError, match=r"friction\.walls_y: must be >= 0"):
        parse_scene(data)


DOMAIN_SCENE = {
    "parameters": {"spacing": 0.02, "viscosity": 0.5},
    "fluid": [{"box": {"lo": [0, 0, 0], "hi": [0.1, 0.1, 0.06]}},
              {"box": {"lo": [0.3, 0.0, 0.0], "hi": [0.34, 0.04, 0.04]}}],  # a clump beside the tank
    "static": [{"tank": {"lo": [0, 0, 0], "hi": [0.1, 0.1, 0.2]}}],
    "domain": {"lo": [-0.1, -0.1, -0.05], "hi": [0.4, 0.2, 0.4]},
}


def thrown_clump(scene: dict) -> World:
    """The scene's world with the 8-particle clump thrown down at 20 m/s (set after loading, so
    the scene's sound speed does not know about it)."""
    world = World(parse_scene(scene).finalize("cpu"))
    v = world.velocities()
    v[world.positions()[:, 0] > 0.2] = (0.0, 0.0, -20.0)
    world.state.v.assign(v)
    return world


def test_fluid_leaving_the_domain_is_removed_counted_and_never_sets_dt():
    """The thrown clump leaves the domain in the first frame: removed at its end, counted, and
    the next frame's dt is the resting tank's."""
    world = thrown_clump(DOMAIN_SCENE)
    n0 = world.state.count
    world.step_frame()
    info = world.last_frame_info()
    assert info["fluid_removed_frame"] == 8 and world.fluid_removed == 8
    assert world.state.count == n0 - 8 and world.positions()[:, 0].max() < 0.1
    assert world._last_speed < 2.0  # the fastest particle left: the 20 m/s clump was never counted
    stats = world.step_frame()
    assert world.last_frame_info()["fluid_removed_frame"] == 0 and world.fluid_removed == 8
    assert stats.retries == 0


def test_without_a_domain_the_clump_stays_and_sets_dt():
    """Negative control: the same scene without a domain keeps the clump and its speed."""
    world = thrown_clump({k: v for k, v in DOMAIN_SCENE.items() if k != "domain"})
    world.step_frame()
    assert world.fluid_removed == 0 and world.state.count == world.model.fluid_count
    assert world._last_speed > 15.0


def test_fluid_must_start_inside_the_domain():
    data = dict(DOMAIN_SCENE, domain={"lo": [0, 0, 0], "hi": [0.2, 0.2, 0.4]})
    with pytest.raises(SceneError, match=r"fluid\[1\]\.box: reaches outside the domain"):
        parse_scene(data)


def test_the_run_summary_counts_the_removed_fluid(tmp_path, capsys):
    import yaml

    from hetfluid_ros.cli.sim import main

    scene, out = tmp_path / "domain.yaml", tmp_path / "run.json"
    scene.write_text(yaml.safe_dump(DOMAIN_SCENE))
    # the clump falls out of the domain (0.05 m below the floor) within 8 frames
    assert main(["--scene", str(scene), "--device", "cpu", "--steps", "10", "--quiet", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["fluid_removed_outside_domain"] == 8


def test_dem_coupling_with_floating_bodies_warns_at_load():
    """'dem' gives bodies no part in the fluid density (no buoyancy): the scene says so; the
    same scene under 'boundary' coupling, or 'dem' without fluid, does not."""
    dem = load_scene("floating_box", {"coupling": "dem", "spacing": 0.04})
    assert any("coupling: 'dem'" in w and "buoyancy" in w for w in dem.warnings)
    assert not load_scene("floating_box", {"spacing": 0.04}).warnings
    assert not any("coupling" in w for w in load_scene("bounce", {"coupling": "dem"}).warnings)


def test_status_counts_the_removed_fluid():
    """The node's 'hetfluid: simulation' status carries the same count as the World."""
    from hetfluid_ros.io import convert
    from hetfluid_ros.ros.runner import SimRunner, sim_status

    runner = SimRunner(thrown_clump(DOMAIN_SCENE))
    runner.step()
    values = convert.diagnostic_values(sim_status(runner, {}, "ok", "running"))
    assert values["fluid_removed_outside_domain"] == "8"
