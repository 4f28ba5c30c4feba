"""Numerical stability of the fluid step: rest is rest, retries restore the state they cut."""

import numpy as np
import pytest

from hetfluid_ros.bench.validate import count_escaped
from hetfluid_ros.sim.config import SolverConfig
from hetfluid_ros.sim.model import ModelBuilder
from hetfluid_ros.sim.rigid.spec import BodySpec
from hetfluid_ros.sim.scenes import load_scene
from hetfluid_ros.sim.world import SimulationDiverged, World


def mechanical_energy(world: World) -> float:
    """Kinetic plus potential energy of the fluid [J] (z up, |g| from the config)."""
    m = world.model
    x, v = world.positions().astype(np.float64), world.velocities().astype(np.float64)
    g = float(np.linalg.norm(m.config.gravity))
    return m.particle_mass * (0.5 * (v * v).sum() + g * x[:, 2].sum())


@pytest.mark.parametrize("viscosity", [0.0, 0.1])
def test_resting_tank_never_gains_energy_nor_spills(viscosity):
    """The column starts on the lattice at rest: with no driving, KE + PE may only fall
    (it was +1.5 J within 0.7 s at viscosity 0.1 with Müller's poly6/spiky pair)."""
    scene = load_scene("hydrostatic", {"viscosity": viscosity, "spacing": 0.0125})
    world = World(scene.finalize("cpu"))
    e0 = mechanical_energy(world)
    energies = []
    while world.time < 1.5:  # the old kernel pair had gained energy within 0.3 s
        world.step_frame()
        energies.append(mechanical_energy(world))
    energies = np.array(energies)
    assert energies.max() <= e0 + 1e-4 * abs(e0)
    # settled: the kinetic energy left is a small fraction of the potential energy released
    x_v = world.velocities().astype(np.float64)
    kinetic = 0.5 * world.model.particle_mass * (x_v * x_v).sum()
    assert kinetic < 0.05 * (e0 - energies.min())
    assert count_escaped(world, scene.static[0]) == 0


def test_retry_in_a_carving_frame_keeps_the_fluid(monkeypatch):
    """A dt cut in the frame that carves fluid out of a new body restores the carved state."""
    b = ModelBuilder(SolverConfig(spacing=0.02, viscosity=0.5))
    b.add_tank((0, 0, 0), (0.3, 0.3, 0.4))
    b.add_fluid_box((0, 0, 0), (0.3, 0.3, 0.1))
    world = World(b.finalize("cpu"))
    world.step_frame()
    n_before = world.state.count
    world.add_body(BodySpec("box", "box", (0.1, 0.1, 0.06), position=(0.15, 0.15, 0.05), density=500))
    real = world.solver.integrate
    poisoned = []

    def integrate_once_bad(state, dt):  # the first substep of the frame reports a runaway
        real(state, dt)
        if not poisoned:
            poisoned.append(True)
            world.solver.bad_count.fill_(1)

    monkeypatch.setattr(world.solver, "integrate", integrate_once_bad)
    stats = world.step_frame()
    assert stats.retries == 1
    x = world.positions()
    assert world.state.count < n_before  # fluid inside the box was carved
    assert np.isfinite(x).all()
    # nothing collapsed to the origin: every particle is still inside the tank's fluid region
    assert (np.linalg.norm(x, axis=1) > 0.005).all()
    assert x[:, 2].min() > 0.0 and x[:, :2].min() > 0.0 and x[:, :2].max() < 0.3


def test_free_fall_and_a_fast_throw_are_not_runaways():
    """Fast but physical flows: a 4 cm slab dropped 2 m, a block thrown at 20 m/s (both failed
    at the old limit, the sound speed of the fluid's own height)."""
    b = ModelBuilder(SolverConfig(spacing=0.02, viscosity=0.1))
    b.add_tank((0, 0, 0), (0.2, 0.2, 0.3))
    b.add_fluid_box((0.0, 0.0, 2.0), (0.2, 0.2, 2.04))
    b.add_fluid_box((3.0, 0.0, 0.5), (3.1, 0.1, 0.6), velocity=(20.0, 0.0, 0.0))
    world = World(b.finalize("cpu"))
    assert world.sound_speed >= 20.0 / world.model.config.max_mach  # chosen for the throw
    while world.time < 0.7:  # the slab has hit the floor (free fall takes 0.63 s)
        stats = world.step_frame()
        assert stats.retries == 0
    x = world.positions()
    slab = x[:, 0] < 1.0
    assert x[slab, 2].min() > 0.0  # landed (and splashed), none through the floor
    assert x[slab, 2].mean() < 0.3


def test_a_real_blow_up_fails_fast_and_names_the_particles(monkeypatch):
    b = ModelBuilder(SolverConfig(spacing=0.02, viscosity=0.1))
    b.add_tank((0, 0, 0), (0.2, 0.2, 0.3))
    b.add_fluid_box((0, 0, 0), (0.2, 0.2, 0.1))
    world = World(b.finalize("cpu"))
    real = world.solver.integrate
    ran = []

    def blowing_up(state, dt):  # particle 7 gains 1e4 m/s every substep, at every dt
        real(state, dt)
        v = state.v.numpy()
        v[7] = (0.0, 0.0, 1e4)
        state.v.assign(v)
        ran.append(dt)

    world.step_frame()
    normal = world.last_frame_info()["substeps"]
    monkeypatch.setattr(world.solver, "integrate", blowing_up)
    with pytest.raises(SimulationDiverged) as err:
        world.step_frame()
    msg = str(err.value)
    assert "1 fluid particles" in msg and "around" in msg and "cfl" in msg
    assert np.abs(world.velocities()).max() < 100.0  # the world is left at its last good frame
    # 4 cuts, each retry stopped at its first check: far less work than 1+2+4+8+16 full frames
    assert len(ran) <= normal + 4 * World.retry_check_every


def particles_through_walls(x: np.ndarray, lo, hi) -> int:
    """Fluid below the floor or beside the side walls of a tank [lo, hi] (tall: nothing spills)."""
    return int(((x < np.asarray(lo)) | (x[:, :2] > np.asarray(hi)[:2]).any(axis=1)[:, None]).any(axis=1).sum())


@pytest.mark.parametrize("case", ["mueller_k3", "impact_mach_0.5"])
def test_walls_hold_soft_fluid_and_fast_impacts(case):
    """Müller k = 3 lost 57% of a column through the floor in 0.2 s; an impact at half the sound
    speed lost 10-12%. The hard wall constraint holds both."""
    lo, hi = (0.0, 0.0, 0.0), (0.2, 0.2, 3.0)
    if case == "mueller_k3":
        b = ModelBuilder(SolverConfig(spacing=0.02, viscosity=0.1, eos="mueller", mueller_stiffness=3.0))
        b.add_fluid_box(lo, (0.2, 0.2, 0.2))
    else:
        b = ModelBuilder(SolverConfig(spacing=0.02, viscosity=0.1, max_mach=1.0))
        b.add_fluid_box((0.04, 0.04, 0.02), (0.16, 0.16, 0.14), velocity=(0.0, 0.0, -5.0))
    b.add_tank(lo, hi)
    world = World(b.finalize("cpu"))
    if case != "mueller_k3":
        assert 5.0 >= 0.45 * world.sound_speed  # the impact really is near Mach 0.5
    worst = 0
    while world.time < 0.5:
        world.step_frame()
        worst = max(worst, particles_through_walls(world.positions(), lo, hi))
    assert worst == 0
    assert world.positions()[:, 2].min() >= 0.2 * world.model.config.spacing  # the margin, a quarter spacing


@pytest.mark.parametrize("step_factor", [None, 1.0])
def test_explicit_euler_is_guarded_against_energy_gain(monkeypatch, step_factor):
    """The paper's explicit Euler doubled a dam break's energy. It runs at a quarter of the CFL
    step, and a frame that ends 1% above the energy after the last edit is retried. Negative
    control: at the full symplectic step the guard has to retry, and still holds the energy."""
    import hetfluid_ros.sim.world as world_module

    if step_factor is not None:
        monkeypatch.setattr(world_module, "EXPLICIT_EULER_STEP", step_factor)
    scene = load_scene("dam_break", {"integrator": "explicit_euler", "spacing": 0.02})
    world = World(scene.finalize("cpu"))
    e0 = world.mechanical_energy()
    retried = 0
    while world.time < 0.3:
        retried += world.step_frame().retries
        assert world.mechanical_energy() <= e0 * (1 + World.energy_gain_tolerance)
    assert (retried > 0) == (step_factor is not None)
    assert count_escaped(world, scene.static[0]) == 0


def test_a_scene_far_from_the_origin_behaves_like_one_at_it():
    """At 1e5 m float32 spacing is 8 mm (0.5 dx here): the scene runs in a local frame, so the
    dam-break front and the energy match the same scene at the origin; bodies round-trip."""
    from hetfluid_ros.bench.validate import surge_front

    def run(offset):
        o = np.array([offset, 0.0, 0.0])
        b = ModelBuilder(SolverConfig(spacing=0.0146, viscosity=0.5))
        b.add_fluid_box(o, o + (0.146, 0.0487, 0.292))
        b.add_tank(o, o + (0.584, 0.0487, 0.438))
        world = World(b.finalize("cpu"))
        world.add_body(BodySpec("ball", "sphere", (0.02,), position=tuple(o + (0.4, 0.025, 0.3)), density=500))
        while world.time < 0.2:
            world.step_frame()
        return world, surge_front(world.positions().astype(np.float64) - o), world.mechanical_energy()

    near, front0, energy0 = run(0.0)
    far, front, energy = run(1e5)
    assert not near.model.origin.any() and far.model.origin[0] == pytest.approx(1e5, abs=1.0)
    assert abs(front - front0) < far.model.config.spacing
    assert energy == pytest.approx(energy0, rel=0.01)
    assert far.body_poses()[1][0] - near.body_poses()[1][0] == pytest.approx((1e5, 0.0, 0.0), abs=1e-3)
    assert far.body_specs()[0].position == pytest.approx((1e5 + 0.4, 0.025, 0.3))


def test_wall_constraint_keeps_particles_in_a_corner_distinct():
    """Fluid pushed into a tank corner leaves the three walls mirrored, not projected: projecting
    put all 125 particles of the corner onto one point, whose Tait pressure then shot them apart."""
    import warp as wp

    from hetfluid_ros.sim.boundary import WALL_MARGIN, enforce_walls

    dx = 0.02
    b = ModelBuilder(SolverConfig(spacing=dx, viscosity=0.5))
    b.add_tank((0, 0, 0), (0.3, 0.3, 0.3))
    b.add_fluid_box((0, 0, 0), (0.1, 0.1, 0.1))
    world = World(b.finalize("cpu"))
    n = world.state.count
    x = np.random.default_rng(0).uniform(-0.05 * dx, 0.2 * dx, (n, 3)).astype(np.float32)
    v = np.full((n, 3), -0.5, np.float32)  # into the corner
    xs, vs = wp.array(x, dtype=wp.vec3, device="cpu"), wp.array(v, dtype=wp.vec3, device="cpu")
    bnd = world.solver.boundary
    wp.launch(enforce_walls, n, [bnd.table.id, bnd.cells, bnd.positions, bnd.sample_solid, bnd.solid_center,
                                 bnd.solid_axes, bnd.solid_half, WALL_MARGIN * dx, world.model.h, xs, vs],
              device="cpu")
    y = xs.numpy()
    assert (y >= WALL_MARGIN * dx * (1 - 1e-4)).all()  # out of all three walls' margins
    assert (vs.numpy() >= 0).all()  # velocity into each wall removed

    def closest_pair(p):
        return (np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(n)).min()

    assert closest_pair(y) >= 0.99 * closest_pair(x)
