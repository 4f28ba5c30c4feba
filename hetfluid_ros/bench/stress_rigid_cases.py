"""Rigid-body stress cases (issue 7 item 5): fast impacts, spawns inside walls and bodies, a pile.

Each ``case_<name>(device="cpu", **size) -> dict`` builds its scene, runs it and returns at least
``nan_count``, ``max_speed`` [m/s], ``energy_drift`` (fraction, see each case), ``escaped``
(bodies or spheres that ended where they must not be), ``max_penetration`` [m] (deepest overlap of
a body sphere with a static contact point, sampled every contact substep), ``outcome``
('stable' | 'recovered' (finished after dt-cut retries) | 'error') and ``wall_s``, plus the
case's own figures. Defaults are the issue's sizes; the tests run smaller ones.
"""

from __future__ import annotations

import time

import numpy as np
import warp as wp

from ..sim.config import SolverConfig
from ..sim.contact import static_overlap_depth
from ..sim.model import ModelBuilder
from ..sim.rigid.bodies import quat_to_matrix_np
from ..sim.rigid.spec import BodySpec
from ..sim.world import SimulationDiverged, World

SPACING = 0.02  # fluid spacing [m]; body spheres get radius SPACING / 2
CORNER_DOWN = tuple(np.array([0.28, 0.36, 0.0, 0.89]) / np.linalg.norm([0.28, 0.36, 0.0, 0.89]))  # xyzw


def _world(device: str, gravity=(0.0, 0.0, -9.81), tank=None, wall=None, sleep_time=0.0, **params) -> World:
    """A world with a 2 m floor at z = 0, optionally an open tank (inner lo, hi) and a wall box."""
    cfg = SolverConfig.from_mapping({"spacing": SPACING, "sleep_time": sleep_time, "gravity": list(gravity),
                                     **params})
    b = ModelBuilder(cfg)
    if tank is not None:
        b.add_tank(*tank, name="tank")
    else:
        b.add_plane([0, 0, 0], [0, 0, 1], [2.0, 2.0], name="floor")
    if wall is not None:
        b.add_box(*wall, name="wall")
    return World(b.finalize(device))


class PenetrationProbe:
    """Records the deepest sphere-static overlap [m] at every contact substep of a world."""

    def __init__(self, world: World):
        self.max_depth = 0.0
        # it reads the depth on the host at every contact substep, which a captured substep would only record
        world.model.config.graph_capture = "off"
        rigid = world.rigid
        original = rigid.post_fluid

        def probed(fluid, state, dt):
            if rigid.sphere_total:
                out = wp.zeros(rigid.sphere_total, dtype=float, device=rigid.device)
                wp.launch(static_overlap_depth, rigid.sphere_total,
                          [rigid.static_hash.id, rigid.static_x, rigid.static_r, rigid.static_reach, *rigid.solids,
                           rigid.sx, float(rigid.arrays.radius.max()), out], device=rigid.device)
                self.max_depth = max(self.max_depth, float(out.numpy().max()))
            original(fluid, state, dt)

        rigid.post_fluid = probed


def body_energy(world: World) -> tuple[float, float]:
    """(kinetic, potential relative to z = 0) energy [J] of the dynamic bodies."""
    a = world.rigid.pack()
    if a.n == 0:
        return 0.0, 0.0
    r = quat_to_matrix_np(a.q)
    iw = np.einsum("nij,njk,nlk->nil", r, a.inertia, r)
    kinetic = 0.5 * float((a.mass * (a.v * a.v).sum(axis=1)).sum() + np.einsum("ni,nij,nj->", a.w, iw, a.w))
    g = -np.asarray(world.model.config.gravity, np.float64)
    return kinetic, float((a.mass * (a.x @ g)).sum())


def _run(world: World, duration: float, frame_dt: float | None = None, every=None) -> dict:
    """Step ``duration`` [s]; returns nan_count, max_speed, retries, outcome, error, wall_s."""
    frame_dt = frame_dt or world.model.config.frame_dt
    t0 = time.perf_counter()
    max_speed, retries, error = 0.0, 0, None
    try:
        for _ in range(max(1, round(duration / frame_dt))):
            retries += world.step_frame(frame_dt).retries
            lin, _ = world.body_velocities()
            max_speed = max(max_speed, float(np.linalg.norm(lin, axis=1).max(initial=0.0)))
            if every is not None:
                every(world)
    except (SimulationDiverged, ValueError) as exc:
        error = f"{type(exc).__name__}: {exc}"
    _, pos, quat = world.body_poses()
    nan_count = int((~np.isfinite(pos)).any(axis=1).sum() + (~np.isfinite(quat)).any(axis=1).sum())
    outcome = "error" if error or nan_count else ("recovered" if retries else "stable")
    return {"nan_count": nan_count, "max_speed": max_speed, "retries": retries, "outcome": outcome,
            "error": error, "wall_s": time.perf_counter() - t0}


def _result(run: dict, **figures) -> dict:
    out = dict(run)
    out.update(figures)
    if out["outcome"] == "stable" and out.get("escaped", 0):
        out["outcome"] = "error"
    return out


# -- cases ----------------------------------------------------------------------------------------
def case_floor_impact(device: str = "cpu", speed: float = 30.0, size: float = 0.1, duration: float = 0.3,
                      orientation=(0.0, 0.0, 0.0, 1.0)) -> dict:
    """A 0.1 m box (500 kg/m^3, 125 spheres) hits the floor at ``speed`` [m/s], flat (default) or
    turned by ``orientation`` (xyzw; e.g. CORNER_DOWN lands on one corner).

    escaped: spheres whose centre ended below the floor's first sample layer (z < -r);
    energy_drift: (E_end - E_0) / E_0 of the body, E = kinetic + potential (<= 0: no gain);
    final_lowest_z [m]: lowest sphere centre at the end (rests near +0.004 m, in the floor's hollows).
    """
    world = _world(device)
    r = 0.5 * SPACING
    world.add_body(BodySpec("box", "box", (size,) * 3, position=(0.0, 0.0, size + 2 * r), orientation=orientation,
                            linear_velocity=(0.0, 0.0, -speed), density=500.0))
    probe = PenetrationProbe(world)
    e0 = sum(body_energy(world))
    run = _run(world, duration)
    z = world.rigid_sphere_positions()[:, 2]
    e1 = sum(body_energy(world))
    return _result(run, escaped=int((z < -r).sum()), max_penetration=probe.max_depth,
                   max_penetration_radii=probe.max_depth / r, energy_drift=(e1 - e0) / e0,
                   final_lowest_z=float(z.min()), speed=speed)


def case_wall_impact(device: str = "cpu", speed: float = 50.0, duration: float = 0.1) -> dict:
    """A 3 cm ball (800 kg/m^3) hits a 4 cm thick wall (x in [0.30, 0.34]) at ``speed`` [m/s], no gravity.

    escaped: 1 if the ball's centre ended at or beyond the wall's front face (x >= 0.30).
    """
    world = _world(device, gravity=(0.0, 0.0, 0.0), wall=([0.30, -0.5, 0.0], [0.34, 0.5, 1.0]))
    world.add_body(BodySpec("ball", "sphere", (0.03,), position=(0.15, 0.0, 0.5), linear_velocity=(speed, 0.0, 0.0),
                            density=800.0))
    probe = PenetrationProbe(world)
    e0 = body_energy(world)[0]
    run = _run(world, duration)
    x = float(world.body_centers_of_mass()[0, 0])
    return _result(run, escaped=int(x >= 0.30), max_penetration=probe.max_depth,
                   max_penetration_radii=probe.max_depth / (0.5 * SPACING),
                   energy_drift=(body_energy(world)[0] - e0) / e0, final_x=x, speed=speed)


def case_spawn_in_floor(device: str = "cpu", depth: float = 0.03, duration: float = 0.5) -> dict:
    """A 0.1 m box spawned with its bottom ``depth`` [m] below the floor surface.

    escaped: spheres still below the floor surface's first sample layer at the end;
    spawn_shift [m]: how far the spawn moved it; energy_drift: peak kinetic energy over the
    potential energy of a ``depth`` drop (the push-out must not launch it).
    """
    world = _world(device)
    size = 0.1
    world.add_body(BodySpec("box", "box", (size,) * 3, position=(0.0, 0.0, 0.5 * size - depth), density=500.0))
    shift = float(world.body_poses()[1][0, 2] - (0.5 * size - depth))
    peak = [0.0]
    probe = PenetrationProbe(world)
    run = _run(world, duration, every=lambda w: peak.__setitem__(0, max(peak[0], body_energy(w)[0])))
    z = world.rigid_sphere_positions()[:, 2]
    mg = float(world.rigid.arrays.mass[0]) * 9.81
    return _result(run, escaped=int((z < -0.5 * SPACING).sum()), max_penetration=probe.max_depth,
                   energy_drift=peak[0] / (mg * depth), spawn_shift=shift, final_lowest_z=float(z.min()))


def case_overlapping_spawn(device: str = "cpu", count: int = 10, spread: float = 0.05, duration: float = 0.5,
                           seed: int = 0, size: float = 0.1) -> dict:
    """``count`` boxes (``size`` [m]) spawned at rest within ``spread`` [m] of one point, randomly turned, no gravity.

    cap [m/s]: max_separation_speed; max_speed must stay <= cap; energy_drift: peak kinetic
    energy over the cap's allowance sum(M cap^2 / 2) (<= 1: no energy beyond the cap);
    escaped: bodies still overlapping another at the end (separating flag set).
    """
    world = _world(device, gravity=(0.0, 0.0, 0.0))
    rng = np.random.default_rng(seed)
    for i in range(count):
        q = rng.normal(size=4)
        world.add_body(BodySpec(f"b{i}", "box", (size,) * 3, orientation=tuple(q / np.linalg.norm(q)),
                                position=tuple(rng.uniform(-spread, spread, 3) + (0.0, 0.0, 1.0))))
    a = world.rigid.pack()
    flagged = int(a.separating.sum())
    cap = world.model.config.max_separation_speed
    allowance = 0.5 * float((a.mass * cap * cap).sum())
    peak = [0.0]
    run = _run(world, duration, every=lambda w: peak.__setitem__(0, max(peak[0], body_energy(w)[0])))
    return _result(run, escaped=int(world.rigid.arrays.separating.sum()), max_penetration=0.0,
                   energy_drift=peak[0] / allowance, peak_kinetic_energy=peak[0], cap=cap, flagged=flagged)


def case_pile(device: str = "cpu", side: int = 7, box: float = 0.06, duration: float = 2.5, seed: int = 0) -> dict:
    """side^3 boxes (default 7^3 = 343, 0.06 m, 27 spheres each) dropped into an open tank.

    asleep_at [s]: first time every box is asleep (None: never); creep_after_sleep [m]: largest
    body displacement between then and the end (0: stays still); escaped: boxes outside the
    tank at the end; energy_drift: (E_end - E_0) / E_0 (kinetic + potential; < 0).
    """
    pitch = box + 0.02
    inner = side * pitch + 0.02
    world = _world(device, tank=([0.0, 0.0, 0.0], [inner, inner, 2.0]), sleep_time=0.5)
    rng = np.random.default_rng(seed)
    for k, (iz, iy, ix) in enumerate(np.ndindex(side, side, side)):  # a loose grid, slightly turned
        q = np.array([*rng.normal(scale=0.05, size=3), 1.0])
        pos = np.array([0.02 + (ix + 0.5) * pitch, 0.02 + (iy + 0.5) * pitch, 0.5 * box + 0.02 + iz * pitch])
        world.add_body(BodySpec(f"box{k:03d}", "box", (box,) * 3, position=tuple(pos + rng.uniform(-0.005, 0.005, 3)),
                                orientation=tuple(q / np.linalg.norm(q)), density=500.0))
    e0 = sum(body_energy(world))
    probe = PenetrationProbe(world)
    state = {"asleep_at": None, "pose": None, "creep": 0.0}

    def watch(w):
        a = w.rigid.arrays
        if state["asleep_at"] is None and a.asleep.all():
            state["asleep_at"], state["pose"] = w.time, a.x.copy()
        elif state["pose"] is not None:
            state["creep"] = max(state["creep"], float(np.linalg.norm(a.x - state["pose"], axis=1).max()))

    run = _run(world, duration, every=watch)
    x = world.body_centers_of_mass()
    outside = ~np.all((x[:, :2] > 0.0) & (x[:, :2] < inner), axis=1) | (x[:, 2] < 0.0)
    return _result(run, escaped=int(outside.sum()), max_penetration=probe.max_depth,
                   energy_drift=(sum(body_energy(world)) - e0) / abs(e0), asleep_at=state["asleep_at"],
                   creep_after_sleep=state["creep"], sleeping=int(world.rigid.arrays.asleep.sum()), bodies=side**3)


CASES = {"floor_impact_30": lambda device="cpu": case_floor_impact(device, 30.0),
         "floor_impact_50": lambda device="cpu": case_floor_impact(device, 50.0),
         "corner_impact_50": lambda device="cpu": case_floor_impact(device, 50.0, orientation=CORNER_DOWN),
         "wall_impact_50": case_wall_impact, "spawn_in_floor": case_spawn_in_floor,
         "overlapping_spawn": case_overlapping_spawn, "pile_343": case_pile}


def run_case(name: str, device: str = "cpu") -> dict:
    """Run one case of :data:`CASES` by name (e.g. 'pile_343') on ``device``."""
    return CASES[name](device=device)


if __name__ == "__main__":  # python -m hetfluid_ros.bench.stress_rigid_cases [name ...]
    import sys

    for case in sys.argv[1:] or list(CASES):
        print(case, {k: v for k, v in run_case(case).items()})
