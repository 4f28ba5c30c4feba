"""World rigid-body API: add/replace/remove while running, queries, rejection of bad specs,
heterogeneous vs gpu_all trajectories, rollback on non-finite bodies, scene 'bodies' section."""

import math

import numpy as np
import pytest

from hetfluid_ros.sim.broadphase_kernels import core_count
from hetfluid_ros.sim.config import SolverConfig
from hetfluid_ros.sim.model import ModelBuilder
from hetfluid_ros.sim.rigid import MeshError
from hetfluid_ros.sim.rigid.spec import BodySpec
from hetfluid_ros.sim.scenes import SceneError, load_scene, parse_scene
from hetfluid_ros.sim.world import World


def fluid_world(mode="heterogeneous", **params):
    cfg = SolverConfig.from_mapping({"spacing": 0.02, "broad_phase": mode, "sleep_time": 0.0, **params})
    b = ModelBuilder(cfg)
    b.add_tank([0, 0, 0], [0.3, 0.3, 0.4])
    b.add_fluid_box([0, 0, 0], [0.3, 0.3, 0.08])
    return World(b.finalize("cpu"))


def add_three(w):
    w.add_body(BodySpec("box", "box", (0.1, 0.1, 0.04), position=(0.15, 0.15, 0.2), density=500,
                        angular_velocity=(1.0, 2.0, 3.0)))
    w.add_body(BodySpec("ball", "sphere", (0.03,), position=(0.08, 0.08, 0.45), density=800,
                        angular_velocity=(3.0, 0.0, 1.0)))
    w.add_body(BodySpec("far", "cylinder", (0.03, 0.1), position=(3.0, 0.0, 2.0), density=800,
                        angular_velocity=(3.0, 0.5, 1.0), linear_velocity=(1.0, 0.0, 3.0)))


def test_heterogeneous_and_gpu_all_give_identical_trajectories():
    runs = []
    for mode in ("heterogeneous", "gpu_all"):
        w = fluid_world(mode)
        add_three(w)
        poses, active = [], []
        for _ in range(10):
            w.step_frame()
            _, p, q = w.body_poses()
            poses.append(np.concatenate([p.ravel(), q.ravel()]))
            active.append(w.last_frame_info()["active_bodies"])
        runs.append((np.array(poses), w.positions(), active))
    (pa, fa, act_a), (pb, fb, act_b) = runs
    assert np.array_equal(pa, pb) and np.array_equal(fa, fb)
    assert max(act_a) < 3 and min(act_b) == 3  # the heterogeneous run really left bodies to the CPU
    assert min(act_a) < max(act_a) or max(act_a) >= 1


def test_add_replace_remove_while_running():
    w = fluid_world()
    add_three(w)
    w.step_frame()
    assert w.body_names() == ["box", "ball", "far"]
    w.add_body(BodySpec("ball", "box", (0.05, 0.05, 0.05), position=(0.2, 0.2, 0.3)))  # replace keeps the slot
    assert w.body_names() == ["box", "ball", "far"]
    assert w.body_specs()[1].shape == "box"
    names, pos, quat = w.body_poses()
    np.testing.assert_allclose(pos[1], (0.2, 0.2, 0.3))
    w.add_body(BodySpec("wall", "box", (0.3, 0.02, 0.1), position=(0.15, 0.29, 0.2), static=True))
    x_box = w.body_poses()[1][0].copy()
    w.step_frame()
    assert not np.array_equal(w.body_poses()[1][0], x_box)
    assert w.remove_body("far") and not w.remove_body("far")
    assert w.body_names() == ["box", "ball", "wall"]
    w.step_frame()
    assert w.clear_bodies() == 2
    assert w.body_names() == ["wall"]
    w.step_frame()
    names, pos, quat = w.body_poses()
    assert pos.shape == (1, 3) and quat.shape == (1, 4) and pos.dtype == np.float64
    lin, ang = w.body_velocities()
    assert lin.shape == (1, 3) and not lin.any()
    spheres = w.rigid_sphere_positions()
    assert spheres.dtype == np.float32 and spheres.shape[1] == 3 and len(spheres) > 0
    assert w.remove_body("wall") and w.body_names() == []
    w.step_frame()
    assert w.solver.boundary.count == w.model.boundary_count  # static body samples are gone again


def test_pose_is_the_spec_origin_not_the_com():
    w = fluid_world()
    q = (0.0, 0.0, math.sin(0.3), math.cos(0.3))
    w.add_body(BodySpec("half", "cylinder", (0.04, 0.1), position=(1.0, 2.0, 3.0), orientation=q))
    names, pos, quat = w.body_poses()
    np.testing.assert_allclose(pos[0], (1.0, 2.0, 3.0), atol=1e-12)
    np.testing.assert_allclose(quat[0], q, atol=1e-12)
    info_keys = {"active_bodies", "broad_phase_ms", "dt", "substeps"}
    w.step_frame()
    assert info_keys <= set(w.last_frame_info())


def test_bad_specs_are_rejected_with_value_error(tmp_path):
    w = fluid_world()
    with pytest.raises(ValueError, match="BodySpec"):
        w.add_body({"name": "x"})
    with pytest.raises(MeshError):
        w.add_body(BodySpec("m", "mesh", (1, 1, 1), mesh_path=str(tmp_path / "missing.obj")))
    bad = tmp_path / "flat.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(ValueError):
        w.add_body(BodySpec("flat", "mesh", (1, 1, 1), mesh_path=str(bad)))
    w.max_spheres_per_body = 100
    with pytest.raises(ValueError, match="max_spheres"):
        w.add_body(BodySpec("big", "box", (0.5, 0.5, 0.5)))
    with pytest.raises(ValueError):
        BodySpec("n", "box", (0.1, 0.1, float("nan")))
    assert w.body_names() == []


def test_non_finite_body_triggers_rollback_and_retry(monkeypatch):
    w = fluid_world()
    w.add_body(BodySpec("b", "box", (0.05, 0.05, 0.05), position=(0.15, 0.15, 0.3)))
    w.add_body(BodySpec("free", "box", (0.05, 0.05, 0.05), position=(2.0, 0.15, 0.3)))
    w.step_frame()
    before = w.body_poses()[1].copy()
    sub0 = w.last_frame_info()["substeps"]
    # the first attempt of the next frame produces a NaN in the free flight: roll back, halve dt
    real = w.rigid.integrate_free
    calls = []

    def poisoned(substeps, dt):
        if not calls:
            x = w.rigid.bx.numpy()
            x[w.rigid.body_count, 0] = np.nan  # the first free body, behind the active ones
            w.rigid.bx.assign(x)
        real(substeps, dt)
        calls.append(substeps)

    monkeypatch.setattr(w.rigid, "integrate_free", poisoned)
    stats = w.step_frame()
    assert stats.retries == 1 and w.dt_scale == 0.5
    assert stats.substeps >= 2 * sub0 - 1  # the retry ran with half the time step
    names, pos, quat = w.body_poses()
    assert np.isfinite(pos).all() and np.isfinite(quat).all()
    assert pos[1, 2] < before[1, 2]  # the retried frame really advanced the free body


def test_scene_bodies_section_is_validated():
    base = {"parameters": {"spacing": 0.02}}
    scene = parse_scene({**base, "bodies": [{"name": "b", "shape": "box", "size": [0.1, 0.1, 0.1],
                                             "position": [0, 0, 1], "rotation_rpy_deg": [0, 0, 90],
                                             "grid": {"count": [2, 1, 1], "spacing": [0.2, 0, 0]}}]})
    assert [b.name for b in scene.bodies] == ["b_0000", "b_0001"]
    np.testing.assert_allclose(scene.bodies[1].position, (0.2, 0, 1))
    np.testing.assert_allclose(scene.bodies[0].orientation, (0, 0, math.sqrt(0.5), math.sqrt(0.5)), atol=1e-12)
    for body, field in [({"shape": "box", "size": [1, 1], "position": [0, 0, 0]}, "size"),
                        ({"shape": "cone", "size": [1], "position": [0, 0, 0]}, "shape"),
                        ({"shape": "box", "size": [1, 1, 1], "position": [0, 0, 0], "colour": 1}, "colour"),
                        ({"shape": "box", "size": [1, 1, 1], "position": [0, 0, 0], "restitution": 2}, "restitution"),
                        ({"shape": "mesh", "size": 1, "mesh": "nope.obj", "position": [0, 0, 0]}, "mesh")]:
        with pytest.raises(SceneError, match=rf"bodies\[0\]\.{field}"):
            parse_scene({**base, "bodies": [{"name": "b", **body}]})


def test_builtin_rigid_scenes_load():
    rain = load_scene("teapot_rain")
    assert len(rain.bodies) == 200 and sum(1 for f in rain.fluid) == 1
    w = World(load_scene("teapot_rain", {"coupling": "dem"}).finalize("cpu"))
    a = w.rigid.pack()
    assert a.n == 200 and 60 <= a.sphere_count[0] <= 90
    assert w.model.fluid_count == 4096
    z = w.rigid_sphere_positions()[: a.sphere_count[0], 2]
    assert np.ptp(z) < 0.11  # turned z up: the teapot is ~0.09 m tall, 0.18 m long


def test_resting_body_falls_asleep_and_wakes_when_touched():
    cfg = SolverConfig.from_mapping({"spacing": 0.02, "sleep_time": 0.3})
    b = ModelBuilder(cfg)
    b.add_plane([0, 0, 0], [0, 0, 1], [1.0, 1.0], name="floor")
    w = World(b.finalize("cpu"))
    w.add_body(BodySpec("low", "box", (0.1, 0.1, 0.1), position=(0.0, 0.0, 0.046)))
    asleep_at = None
    for k in range(60):
        w.step_frame()
        if w.last_frame_info()["sleeping_bodies"] == 1:
            asleep_at = k
            break
    assert asleep_at is not None
    pose = w.body_poses()[1][0].copy()
    w.step_frame()
    assert np.array_equal(w.body_poses()[1][0], pose) and w.last_frame_info()["active_bodies"] == 0
    w.add_body(BodySpec("top", "box", (0.1, 0.1, 0.1), position=(0.01, 0.01, 0.25)))
    woke = False
    for _ in range(30):
        w.step_frame()
        woke |= not w.rigid.arrays.asleep[0]
    assert woke
    assert w.body_poses()[1][1, 2] > 0.12  # the top box rests on the bottom one


def test_broad_phase_threads_come_from_the_config():
    assert fluid_world(broad_phase_threads=1).rigid.broad.threads == 1
    assert fluid_world().rigid.broad.threads == core_count()  # 0: every core
