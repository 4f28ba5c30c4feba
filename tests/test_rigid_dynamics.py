"""Rigid-body dynamics: mass properties of integrated bodies, free flight, torque-free rotation,
and the numpy (CPU free flight) and Warp (GPU) integrators agreeing bit for bit."""

import numpy as np
import pytest
import warp as wp

from hetfluid_ros.sim.config import SolverConfig
from hetfluid_ros.sim.model import ModelBuilder
from hetfluid_ros.sim.rigid.bodies import (INTEGRATOR_EXPLICIT, INTEGRATOR_SYMPLECTIC, integrate_bodies,
                                           integrate_np, quat_to_matrix_np, shell_points)
from hetfluid_ros.sim.rigid.spec import BodySpec
from hetfluid_ros.sim.world import World


def empty_world(**params):
    cfg = SolverConfig.from_mapping({"spacing": 0.02, "sleep_time": 0.0, **params})
    return World(ModelBuilder(cfg).finalize("cpu"))


def test_box_and_sphere_inertia_match_analytic():
    w = empty_world()
    w.add_body(BodySpec("box", "box", (0.2, 0.1, 0.06), density=700.0))
    w.add_body(BodySpec("ball", "sphere", (0.1,), density=300.0, sphere_radius=0.005))
    a = w.rigid.pack()
    m = 700.0 * 0.2 * 0.1 * 0.06
    assert a.mass[0] == pytest.approx(m, rel=1e-12)
    exact = m / 12.0 * np.diag([0.1**2 + 0.06**2, 0.2**2 + 0.06**2, 0.2**2 + 0.1**2])
    np.testing.assert_allclose(a.inertia[0], exact, rtol=1e-9, atol=1e-15)
    r = 0.1
    m_ball = 300.0 * 4.0 / 3.0 * np.pi * r**3
    assert a.mass[1] == pytest.approx(m_ball, rel=0.03)  # lattice of 2r = 1 cm cubes
    np.testing.assert_allclose(np.diag(a.inertia[1]), 0.4 * m_ball * r * r, rtol=0.05)


def test_free_flight_is_a_parabola():
    w = empty_world(max_dt=1e-3)
    v0 = np.array([1.0, -0.5, 4.0])
    w.add_body(BodySpec("b", "box", (0.1, 0.1, 0.1), position=(0.0, 0.0, 1.0), linear_velocity=tuple(v0)))
    t = 0.0
    for _ in range(30):
        t = w.step_frame().time
    dt = w.last_frame_info()["dt"]
    x = w.body_poses()[1][0]
    g = np.array([0.0, 0.0, -9.81])
    exact = np.array([0.0, 0.0, 1.0]) + v0 * t + 0.5 * g * t * t
    # symplectic Euler: x_n = exact + g t dt / 2 exactly (first-order drift)
    np.testing.assert_allclose(x, exact + 0.5 * g * t * dt, atol=1e-9)
    np.testing.assert_allclose(w.body_velocities()[0][0], v0 + g * t, atol=1e-9)
    assert w.last_frame_info()["cpu_bodies"] == 1 and w.last_frame_info()["active_bodies"] == 0


@pytest.mark.parametrize("mode", ["heterogeneous", "gpu_all"])
def test_torque_free_rotation_conserves_angular_momentum(mode):
    w = empty_world(gravity=[0.0, 0.0, 0.0], max_dt=5e-4, broad_phase=mode)
    w0 = np.array([0.3, 0.2, 6.0])  # near the major axis: stable, but precessing
    w.add_body(BodySpec("b", "box", (0.2, 0.1, 0.06), angular_velocity=tuple(w0), density=600.0))
    a = w.rigid.pack()

    def ang_mom():
        r = quat_to_matrix_np(a.q)[0]
        return r @ a.inertia[0] @ r.T @ a.w[0]

    def energy():
        r = quat_to_matrix_np(a.q)[0]
        return 0.5 * a.w[0] @ (r @ a.inertia[0] @ r.T) @ a.w[0]

    l0, e0 = ang_mom(), energy()
    for _ in range(60):  # 1 s
        w.step_frame()
        a = w.rigid.arrays
    assert np.linalg.norm(ang_mom() - l0) / np.linalg.norm(l0) < 2e-3
    assert abs(energy() - e0) / e0 < 5e-3
    # the body really precesses: w itself changes direction by more than the tolerance
    assert np.linalg.norm(a.w[0] - w0) / np.linalg.norm(w0) > 1e-2
    np.testing.assert_allclose(np.linalg.norm(a.q[0]), 1.0, atol=1e-12)


@pytest.mark.parametrize("integrator", [INTEGRATOR_SYMPLECTIC, INTEGRATOR_EXPLICIT])
def test_numpy_and_warp_integrators_are_bit_identical(integrator):
    rng = np.random.default_rng(3)
    n = 64
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    x, v, w = (rng.standard_normal((n, 3)) for _ in range(3))
    f, t = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    a = rng.standard_normal((n, 3, 3))
    inertia = a @ a.transpose(0, 2, 1) + np.eye(3)
    inv_i = np.linalg.inv(inertia)
    inv_m = rng.uniform(0.5, 2.0, n)
    g = np.array([0.1, -0.2, -9.81])
    arrs = [wp.array(x, dtype=wp.vec3d), wp.array(q, dtype=wp.quatd), wp.array(v, dtype=wp.vec3d),
            wp.array(w, dtype=wp.vec3d)]
    bad = wp.zeros(1, dtype=int)
    for _ in range(5):
        wp.launch(integrate_bodies, n, arrs + [wp.array(f, dtype=wp.vec3d), wp.array(t, dtype=wp.vec3d),
                                               wp.array(inv_m, dtype=wp.float64), wp.array(inertia, dtype=wp.mat33d),
                                               wp.array(inv_i, dtype=wp.mat33d), wp.vec3d(*g), wp.float64(1e-3),
                                               integrator, wp.float64(1e3), bad])
        integrate_np(x, q, v, w, f, t, inv_m, inertia, inv_i, g, 1e-3, integrator)
    for dev, host in zip(arrs, (x, q, v, w)):
        assert np.array_equal(dev.numpy(), host)
    assert bad.numpy()[0] == 0


def test_explicit_euler_differs_from_symplectic():
    out = []
    for integrator in ("symplectic_euler", "explicit_euler"):
        w = empty_world(integrator=integrator)
        w.add_body(BodySpec("b", "box", (0.1, 0.1, 0.1), position=(0.0, 0.0, 1.0)))
        for _ in range(10):
            t = w.step_frame().time
        out.append(w.body_poses()[1][0, 2])
    dt = w.last_frame_info()["dt"]
    # the two first-order schemes err by -/+ g t dt / 2
    assert out[1] - out[0] == pytest.approx(9.81 * t * dt, rel=1e-6)


def test_shell_points_keep_only_the_outer_kernel_radius():
    ax = (np.arange(10) + 0.5) * 0.01
    pts = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3)
    shell = shell_points(pts, 0.01, 0.02)
    depth = np.minimum(shell, 0.1 - shell).min(axis=1)
    assert depth.max() < 0.03 and len(shell) < len(pts)
    kept = np.minimum(pts, 0.1 - pts).min(axis=1) < 0.025
    assert len(shell) == kept.sum()
