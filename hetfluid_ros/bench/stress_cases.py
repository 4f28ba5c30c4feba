"""Stress cases: how each one is built and measured (the table of cases and bounds is in :mod:`.stress`).

Every case takes a :class:`Settings` (device, quick, progress) and returns a dict of figures.
The bodies-at-speed cases are the rigid engineer's (:mod:`.stress_rigid_cases`, through
:func:`case_rigid`); the others run a :class:`Probe`, which steps a world frame by frame and keeps
the common figures:

- ``nan_count``: fluid particles and bodies with a non-finite position or velocity (end of run)
- ``max_speed``: fastest finite fluid particle or body centre of mass over the run [m/s]
- ``energy_*``: mechanical energy E = sum 0.5 m v^2 + m g h (fluid particles of mass
  ``model.particle_mass``; bodies: translation, rotation and height of the centre of mass), heights
  above the lowest static top face or content bottom at the start. ``energy_drift_J`` = E(end) - E(0);
  ``energy_growth_J`` = max_t E(t) - E(0), the figure held to "must not grow" (an EOS stores
  compression energy outside E, so E never exceeds E(0) without a numerical source); ``*_rel``
  divide by E(0).
- ``escaped``: most fluid particles outside every tank at once, over the run (outside the outer
  wall faces by default; the inner faces, as ``validate.count_escaped`` counts, where a case says so)
- ``removed``: fluid particles that are no longer there (carved out by a new body)
- ``penetration_m``: deepest overlap of a body sphere with static geometry over the run, r + depth of
  its centre inside the solid (tank walls and plane patches count as solid all the way behind their
  face, so a body that went through shows its full depth); resting on a lattice wall reads ~0.6 r
- ``retries``: dt-cut retries of the world (a runaway or non-finite frame rolled back)
- ``error``: set when the world or a request raised; ``clear`` says whether it was a clear error
  (ValueError or SimulationDiverged with a message) rather than a crash
"""

from __future__ import annotations

import functools
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..sim.config import SolverConfig
from ..sim.model import ModelBuilder
from ..sim.rigid.bodies import quat_to_matrix_np
from ..sim.rigid.spec import BodySpec
from ..sim.scenes import load_scene, many_bodies
from ..sim.world import SimulationDiverged, World
from .progress import Progress
from .validate import DAM_A, surge_front

FAR = 1e9  # [m] how far tank walls and plane patches count as solid behind their faces
ENERGY_TOLERANCE = 0.01  # "must not grow": at most 1 % of the initial mechanical energy
# [s] frame of the fast-flow and far cases: a frame that keeps failing redoes 511 frames' substeps in its 8 dt cuts
SHORT_FRAME = 1.0 / 120.0


@dataclass(frozen=True)
class Settings:
    device: str = "cpu"
    quick: bool = False
    progress: bool = False
    label: str = ""


# -- measurements ---------------------------------------------------------------------------------
def rejection(exc: Exception) -> dict:
    """Figures of a raised error: its text, and whether it is a clear, intended refusal."""
    clear = isinstance(exc, (ValueError, SimulationDiverged)) and bool(str(exc).strip())
    return {"error": f"{type(exc).__name__}: {exc}", "clear": clear}


def body_mass_properties(world: World) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(dynamic mask (n,), masses (n,) [kg], body-frame inertia (n,3,3) [kg m^2]) in body_names order."""
    shapes = [world.rigid.records[name] for name in world.body_names()]
    dynamic = np.array([not spec.static for spec, _ in shapes], bool)
    mass = np.array([shape.spheres.mass for _, shape in shapes], float)
    inertia = np.array([shape.spheres.inertia for _, shape in shapes], float).reshape(-1, 3, 3)
    return dynamic, mass, inertia


def dynamic_spheres(world: World) -> tuple[np.ndarray, np.ndarray]:
    """Centres (m,3) [m] and radii (m,) [m] of the spheres of the dynamic bodies."""
    x = world.rigid_sphere_positions().astype(np.float64)
    keep, radius = [], []
    for spec, shape in (world.rigid.records[name] for name in world.body_names()):
        n = shape.spheres.sphere_count
        keep.append(np.full(n, not spec.static))
        radius.append(np.full(n, shape.spheres.radius))
    if not keep:
        return np.zeros((0, 3)), np.zeros(0)
    keep = np.concatenate(keep)
    return x[keep], np.concatenate(radius)[keep]


def mechanical_energy(world: World, z_ref: float) -> float:
    """Kinetic plus potential energy [J] of fluid and dynamic bodies, heights above ``z_ref``."""
    g = np.asarray(world.model.config.gravity, float)
    ref = np.array([0.0, 0.0, z_ref])
    x, v = world.positions().astype(np.float64), world.velocities().astype(np.float64)
    e = world.model.particle_mass * (0.5 * np.sum(v * v) - np.sum((x - ref) @ g))
    if world.body_names():
        dynamic, mass, inertia = body_mass_properties(world)
        lin, ang = world.body_velocities()
        com = world.body_centers_of_mass()
        r = quat_to_matrix_np(world.body_poses()[2])
        iw = np.einsum("nij,njk,nlk->nil", r, inertia, r)
        per_body = (0.5 * mass * np.sum(lin * lin, axis=1) + 0.5 * np.einsum("ni,nij,nj->n", ang, iw, ang)
                    - mass * ((com - ref) @ g))
        e += float(per_body[dynamic].sum())
    return float(e)


def tanks(world: World) -> list:
    return [s.params for s in world.model.statics if s.kind == "tank"]


def count_outside(x: np.ndarray, containers: list, outer: bool = True) -> int | None:
    """Points outside every tank: beyond its outer wall faces (``outer``) or its inner faces.

    An open-top tank has no lid: points above it are inside. Non-finite points are outside.
    With ``outer=False`` and one open tank this is ``validate.count_escaped``'s rule. None
    when the scene has no tank.
    """
    if not containers:
        return None
    inside = np.zeros(len(x), bool)
    for t in containers:
        margin = t["thickness"] if outer else 0.0
        lo, hi = t["lo"] - margin, t["hi"] + margin
        ok = np.all(x >= lo, axis=1) & np.all(x[:, :2] <= hi[:2], axis=1)
        if not t["open_top"]:
            ok &= x[:, 2] <= hi[2]
        inside |= ok
    return int((~inside).sum())


def solid_boxes(world: World) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Static geometry as oriented boxes (centre, rotation (3,3), half extents) that bodies must not enter."""
    out = []

    def aligned(lo, hi):
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        out.append((0.5 * (lo + hi), np.eye(3), 0.5 * (hi - lo)))

    for s in world.model.statics:
        p = s.params
        if s.kind == "box":
            aligned(p["lo"], p["hi"])
        elif s.kind == "tank":
            lo, hi, t = p["lo"], p["hi"], p["thickness"]
            top = hi[2] + (0.0 if p["open_top"] else t)
            aligned([lo[0] - t, lo[1] - t, -FAR], [hi[0] + t, hi[1] + t, lo[2]])  # floor
            for k in (0, 1):
                j = 1 - k
                a_lo, a_hi = np.array([0.0, 0.0, lo[2] - t]), np.array([0.0, 0.0, top])
                a_lo[j], a_hi[j] = lo[j] - t, hi[j] + t
                a_lo[k], a_hi[k] = -FAR, lo[k]
                aligned(a_lo.copy(), a_hi.copy())
                a_lo[k], a_hi[k] = hi[k], FAR
                aligned(a_lo, a_hi)
            if not p["open_top"]:
                aligned([lo[0] - t, lo[1] - t, hi[2]], [hi[0] + t, hi[1] + t, FAR])
        elif s.kind == "plane":
            n = p["normal"]
            helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
            u = np.cross(n, helper)
            u /= np.linalg.norm(u)
            rot = np.stack([u, np.cross(n, u), n], axis=1)
            out.append((p["point"] - 0.5 * FAR * n, rot, np.array([0.5 * p["size"][0], 0.5 * p["size"][1], 0.5 * FAR])))
    for spec in world.body_specs():
        if spec.static and spec.shape == "box":
            rot = quat_to_matrix_np(np.asarray(spec.orientation, float)[None])[0]
            out.append((np.asarray(spec.position, float), rot, 0.5 * np.asarray(spec.size, float)))
    return out


def penetration(centers: np.ndarray, radius: np.ndarray, boxes: list) -> float:
    """Deepest overlap [m] of spheres with the solid boxes: r + depth of the centre inside (0 if none)."""
    deepest = 0.0
    for center, rot, half in boxes:
        d = half - np.abs((centers - center) @ rot)  # distance inside, per local axis
        inside = np.all(d > 0, axis=1)
        depth = np.where(inside, d.min(axis=1), -np.linalg.norm(np.maximum(-d, 0.0), axis=1))
        if len(depth):
            deepest = max(deepest, float(np.max(radius + depth)))
    return deepest


def non_finite(world: World) -> int:
    x, v = world.positions(), world.velocities()
    n = int((~np.all(np.isfinite(x) & np.isfinite(v), axis=1)).sum()) if len(x) else 0
    if world.body_names():
        lin, ang = world.body_velocities()
        com = world.body_centers_of_mass()
        n += int((~np.all(np.isfinite(np.concatenate([com, lin, ang], axis=1)), axis=1)).sum())
    return n


def max_speed(world: World) -> float:
    speeds = [np.linalg.norm(world.velocities(), axis=1)]
    if world.body_names():
        speeds.append(np.linalg.norm(world.body_velocities()[0], axis=1))
    s = np.concatenate(speeds)
    s = s[np.isfinite(s)]
    return float(s.max(initial=0.0))


class Probe:
    """Steps a world and keeps the common stress figures (see the module docstring)."""

    def __init__(self, world: World, settings: Settings, outer: bool = True, z_ref: float | None = None):
        self.world, self.settings, self.outer = world, settings, outer
        self.boxes = solid_boxes(world)
        self.z_ref = self._floor() if z_ref is None else z_ref
        self.fluid0 = world.state.count
        self.e0 = self.e_max = mechanical_energy(world, self.z_ref)
        self.speed = max_speed(world)
        self.escaped = count_outside(world.positions(), tanks(world), outer)
        self.deepest = self.final_penetration = 0.0
        self.retries = 0
        self.error: dict = {}

    def _floor(self) -> float:
        """Lowest of: the top faces of the static solids (a tank's floor, a plane), the bottoms of the
        fluid particles (z - dx/2) and of the dynamic body spheres."""
        w = self.world
        c, r = dynamic_spheres(w)
        z = [w.positions()[:, 2].astype(np.float64) - 0.5 * w.model.config.spacing, c[:, 2] - r]
        z += [np.array([center[2] + np.abs(rot[2]) @ half]) for center, rot, half in self.boxes]
        z = np.concatenate(z)
        return float(z[np.isfinite(z)].min(initial=0.0))

    def observe(self) -> None:
        w = self.world
        self.e_max = max(self.e_max, mechanical_energy(w, self.z_ref))
        self.speed = max(self.speed, max_speed(w))
        out = count_outside(w.positions(), tanks(w), self.outer)
        if out is not None:
            self.escaped = max(self.escaped, out)
        c, r = dynamic_spheres(w)
        self.final_penetration = penetration(c, r, self.boxes)
        self.deepest = max(self.deepest, self.final_penetration)

    def run(self, duration: float = 0.0, frame_dt: float | None = None, every=None, steps: int = 0) -> "Probe":
        """Advance ``duration`` [s], or with ``steps`` until that many more substeps ran, observing
        after every frame. Stops at the first error (a SimulationDiverged), which the figures report."""
        w = self.world
        frame_dt = frame_dt or w.model.config.frame_dt
        target = w.substeps_total + steps
        frames = max(1, round(duration / frame_dt))
        bar = Progress(self.settings.label or "stress", steps or frames, enabled=self.settings.progress)
        try:
            while (w.substeps_total < target) if steps else (bar.count < frames):
                stats = w.step_frame(frame_dt)
                self.retries += stats.retries
                self.observe()
                if every is not None:
                    every(w)
                if steps:
                    bar.count = min(steps, w.substeps_total - (target - steps)) - 1
                bar.update(f"t={stats.time:.3f}s")
        except SimulationDiverged as exc:
            self.error = rejection(exc)
        finally:
            bar.close()
        return self

    def figures(self) -> dict:
        w = self.world
        e_end = mechanical_energy(w, self.z_ref)
        scale = abs(self.e0) if self.e0 else 1.0
        return {
            "nan_count": non_finite(w),
            "max_speed": self.speed,
            "energy_initial_J": self.e0,
            "energy_drift_J": e_end - self.e0,
            "energy_drift_rel": (e_end - self.e0) / scale,
            "energy_growth_J": self.e_max - self.e0,
            "energy_growth_rel": (self.e_max - self.e0) / scale,
            "escaped": self.escaped,
            "removed": max(0, self.fluid0 - w.state.count),
            "penetration_m": self.deepest,
            "final_penetration_m": self.final_penetration,
            "retries": self.retries,
            "fluid_particles": int(w.state.count),
            "bodies": len(w.body_names()),
            "steps": int(w.substeps_total),
            "sim_time_s": float(w.time),
            **self.error,
        }


# -- builders -------------------------------------------------------------------------------------
def world_from(builder: ModelBuilder, s: Settings) -> World:
    return World(builder.finalize(s.device))


def builder(**params) -> ModelBuilder:
    return ModelBuilder(SolverConfig.from_mapping(params))


def scene_world(name: str, s: Settings, **overrides) -> World:
    return World(load_scene(name, overrides).finalize(s.device))


def floor_builder(**params) -> ModelBuilder:
    b = builder(**{"spacing": 0.02, "sleep_time": 0.0, **params})
    b.add_plane([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0], name="floor")
    return b


def box(name, size, position, velocity=(0.0, 0.0, 0.0), density=1000.0, **kw) -> BodySpec:
    return BodySpec(name, "box", tuple(size), position=tuple(position), linear_velocity=tuple(velocity),
                    density=density, **kw)


def sound_speed(b: ModelBuilder) -> float:
    """The sound speed [m/s] the model of this builder will use."""
    return b.finalize("cpu").sound_speed


# -- 1. resting tank ------------------------------------------------------------------------------
def case_rest_tank(s: Settings, viscosity: float) -> dict:
    world = scene_world("hydrostatic", s, spacing=0.02 if s.quick else 0.01, viscosity=viscosity)
    return Probe(world, s, outer=False).run(1.0 if s.quick else 4.0).figures()


# -- 2. dt-cut retry in a frame that carves fluid -------------------------------------------------
def fail_next_attempt(world: World):
    """Make the next frame's first attempt fail its runaway check (the solver's bad-particle counter
    reads 1 after every substep of that attempt, as if a particle had run away); the world rolls the
    frame back and retries with a cut dt. Returns a function that removes the rigging and says how
    many attempts the frame took."""
    solver = world.solver
    reset, integrate = solver.reset_monitors, solver.integrate
    attempts = []

    def reset_and_count():
        attempts.append(None)
        reset()

    def integrate_and_fail(state, dt):
        integrate(state, dt)
        if len(attempts) == 1:
            solver.bad_count.fill_(1)

    solver.reset_monitors, solver.integrate = reset_and_count, integrate_and_fail

    def undo() -> int:
        solver.reset_monitors, solver.integrate = reset, integrate
        return len(attempts)

    return undo


def case_retry_carve(s: Settings) -> dict:
    spacing = 0.02 if s.quick else 0.01

    def tank_with_new_body() -> World:
        w = scene_world("hydrostatic", s, spacing=spacing)
        w.step_frame()
        w.add_body(box("intruder", (0.04, 0.04, 0.04), (0.05, 0.05, 0.1)))  # inside the fluid: carves it
        return w

    reference, world = tank_with_new_body(), tank_with_new_body()
    reference.step_frame()
    undo = fail_next_attempt(world)
    probe = Probe(world, s, outer=False)
    probe.run(reference.model.config.frame_dt)
    attempts = undo()
    x, x_ref = world.positions(), reference.positions()
    deviation = float(np.abs(x - x_ref).max()) if x.shape == x_ref.shape else math.inf
    probe.run(0.2 if s.quick else 0.5)
    return {**probe.figures(), "attempts_in_carving_frame": attempts,
            "particles_at_origin": int((np.linalg.norm(x, axis=1) < 1e-6).sum()),
            "deviation_from_unforced_dx": deviation / spacing}


# -- 3. fast but physical flows -------------------------------------------------------------------
def case_free_fall_slab(s: Settings) -> dict:
    """A 4 cm slab of water released 2 m above the floor of a closed tank (6.3 m/s at impact)."""
    dx = 0.02 if s.quick else 0.01
    b = builder(spacing=dx)
    b.add_fluid_box([0.02, 0.02, 2.0], [0.18, 0.08, 2.04])
    b.add_tank([0.0, 0.0, 0.0], [0.2, 0.1, 2.1], open_top=False)
    return Probe(world_from(b, s), s).run(0.8 if s.quick else 1.0).figures()


def case_thrown_block(s: Settings, speed: float) -> dict:
    """A 0.1 m cube of water thrown horizontally, flying free (nothing to hit)."""
    b = builder(spacing=0.02 if s.quick else 0.01)
    b.add_fluid_box([0.0, 0.0, 1.0], [0.1, 0.1, 1.1], velocity=(speed, 0.0, 0.0))
    world = world_from(b, s)
    probe = Probe(world, s).run(0.1 if s.quick else 0.2, SHORT_FRAME)
    return {**probe.figures(), "sound_speed": world.model.sound_speed}


# -- 4. walls hold --------------------------------------------------------------------------------
def case_mueller_low_k(s: Settings, k: float) -> dict:
    try:
        world = scene_world("hydrostatic", s, spacing=0.02 if s.quick else 0.01, eos="mueller", mueller_stiffness=k)
    except ValueError as exc:
        return rejection(exc)
    return Probe(world, s).run(1.0 if s.quick else 2.0).figures()


def case_impact_half_c(s: Settings) -> dict:
    """A 0.1 m water cube hits the end wall of a closed tank at half the sound speed."""
    dx = 0.02 if s.quick else 0.01

    def build(velocity) -> ModelBuilder:
        b = builder(spacing=dx)
        b.add_fluid_box([0.02, 0.02, 0.0], [0.12, 0.12, 0.1], velocity=velocity)
        b.add_tank([0.0, 0.0, 0.0], [0.4, 0.14, 0.2], open_top=False)
        return b

    c = sound_speed(build((0.0, 0.0, 0.0)))
    figures = Probe(world_from(build((0.5 * c, 0.0, 0.0)), s), s).run(0.2 if s.quick else 0.4).figures()
    return {**figures, "impact_speed": 0.5 * c}


def case_heavy_body_on_fluid(s: Settings) -> dict:
    """A box of 10x water density laid on the water surface of a closed tank (it sinks and rests)."""
    dx = 0.02 if s.quick else 0.01
    b = builder(spacing=dx)
    b.add_fluid_box([0.0, 0.0, 0.0], [0.2, 0.2, 0.1])
    b.add_tank([0.0, 0.0, 0.0], [0.2, 0.2, 0.3], open_top=False)
    b.add_body(box("heavy", (0.08, 0.08, 0.08), (0.1, 0.1, 0.1 + 0.04 + dx), density=10000.0))
    return Probe(world_from(b, s), s).run(0.5 if s.quick else 2.0).figures()


def case_dam_break_explicit(s: Settings) -> dict:
    world = scene_world("dam_break", s, spacing=DAM_A / (12 if s.quick else 18), integrator="explicit_euler")
    return Probe(world, s).run(0.35 if s.quick else 1.0).figures()


# -- 5. bodies at speed: the rigid engineer's cases (stress_rigid_cases), in this suite's terms --------
def case_rigid(s: Settings, case: str, quick: dict | None = None, **size) -> dict:
    """Run ``stress_rigid_cases.<case>`` (its defaults are the issue's sizes; ``quick`` overrides them)
    and rename its figures: ``max_penetration`` (deepest sphere overlap with a static contact
    point, sampled every contact substep) becomes ``penetration_m``; ``escaped`` keeps that module's
    meaning (bodies or spheres that ended where they must not be); ``energy_drift`` its fraction."""
    from . import stress_rigid_cases

    result = getattr(stress_rigid_cases, case)(s.device, **{**size, **((quick or {}) if s.quick else {})})
    out = {k: v for k, v in result.items() if k not in ("outcome", "wall_s", "error", "max_penetration")}
    out["penetration_m"] = result.get("max_penetration")
    if result.get("error"):
        out["error"] = result["error"]
        out["clear"] = result["error"].startswith(("SimulationDiverged", "ValueError", "BudgetError"))
    return out


# -- 6. far from the origin -----------------------------------------------------------------------
SURGE_END = 3.5  # front Z = x/a up to which the far cases compare (the far wall is at Z = 4; the splash is chaotic)


@functools.lru_cache(maxsize=8)
def dam_break_far(device: str, quick: bool, offset: float) -> dict:
    """Dam break with every coordinate shifted by ``offset`` [m]: front Z(t) and energy E(t) of the surge."""
    scene = load_scene("dam_break", {"spacing": DAM_A / (12 if quick else 18)})
    shift = np.full(3, offset)
    for item in scene.fluid + scene.static:
        item["lo"], item["hi"] = item["lo"] + shift, item["hi"] + shift
    world = World(scene.finalize(device))
    front, energy = [], []

    def sample(w):
        front.append(surge_front(w.positions().astype(np.float64) - shift) / DAM_A)
        energy.append(mechanical_energy(w, offset))

    probe = Probe(world, Settings(device, quick, label=f"dam_break@{offset:g}"), z_ref=offset)
    probe.run(0.25, SHORT_FRAME, every=sample)
    return {**probe.figures(), "front": front, "energy": energy}


def case_far_from_origin(s: Settings, offset: float) -> dict:
    """The shifted dam break against the one at the origin, sample by sample while the surge runs
    (origin front below SURGE_END): largest front difference / origin front, largest energy
    difference / initial energy."""
    home, far = dam_break_far(s.device, s.quick, 0.0), dam_break_far(s.device, s.quick, offset)
    surge = [k for k, z in enumerate(home["front"]) if z < SURGE_END]
    complete = len(far["front"]) > surge[-1]
    front_error = e_error = math.inf
    if complete:
        front_error = max(abs(far["front"][k] - home["front"][k]) / home["front"][k] for k in surge)
        e_error = max(abs(far["energy"][k] - home["energy"][k]) for k in surge) / abs(home["energy_initial_J"])
    figures = {k: v for k, v in far.items() if k not in ("front", "energy")}
    return {**figures, "front_error_vs_origin": front_error, "energy_error_vs_origin": e_error,
            "surge_samples": len(surge), "origin_energy_growth_rel": home["energy_growth_rel"]}


# -- 7. requests ----------------------------------------------------------------------------------
def case_huge_fluid_box(s: Settings, size: float) -> dict:
    world = scene_world("hydrostatic", s, spacing=0.02)
    x0, count0 = world.positions().copy(), world.state.count
    try:
        added = world.add_fluid_box([0.0, 0.0, 0.0], [size, size, size])
        figures = {"added": added}
    except Exception as exc:  # noqa: BLE001 - the case reports any error; rejection() grades it
        figures = rejection(exc)
    x = world.positions()
    changed = world.state.count != count0 or not np.array_equal(x, x0)
    after = Probe(world, s, outer=False).run(world.model.config.frame_dt).figures()  # the world still steps
    return {**{k: after[k] for k in ("nan_count", "max_speed", "escaped", "retries")}, **figures,
            "world_changed": int(changed), "fluid_particles": count0}


# -- 8. extras ------------------------------------------------------------------------------------
CFL_PAIRS = (("tait", "symplectic_euler"), ("tait", "explicit_euler"),
             ("mueller", "symplectic_euler"), ("mueller", "explicit_euler"))


def cfl_run_is_stable(s: Settings, eos: str, integrator: str, cfl: float) -> bool:
    """Small dam break at this CFL (max_dt lifted so the CFL binds): no retry, no NaN, no escape, no growth."""
    params = {"spacing": DAM_A / (6 if s.quick else 12), "eos": eos, "integrator": integrator, "cfl": cfl,
              "max_dt": 1.0}
    if eos == "mueller":
        params["mueller_stiffness"] = 100.0  # the stiffness the Müller validation uses
    world = scene_world("dam_break", s, **params)
    f = Probe(world, s).run(0.2 if s.quick else 0.35).figures()
    return (not f.get("error") and f["retries"] == 0 and f["nan_count"] == 0 and f["escaped"] == 0
            and f["energy_growth_rel"] <= ENERGY_TOLERANCE)


def largest_stable_cfl(s: Settings, eos: str, integrator: str, lo: float = 0.1, hi: float = 1.0) -> float:
    """Bisection over cfl in [lo, hi] (3 halvings quick, 5 default); 0.0 if even ``lo`` is unstable."""
    if cfl_run_is_stable(s, eos, integrator, hi):
        return hi
    best = 0.0
    for _ in range(3 if s.quick else 5):
        mid = 0.5 * (lo + hi)
        if cfl_run_is_stable(s, eos, integrator, mid):
            best, lo = mid, mid
        else:
            hi = mid
    if best == 0.0 and cfl_run_is_stable(s, eos, integrator, lo):
        best = lo
    return best


def case_max_stable_cfl(s: Settings) -> dict:
    found = {f"cfl_{eos}_{integ}": largest_stable_cfl(s, eos, integ) for eos, integ in CFL_PAIRS}
    return {**found, "min_largest_stable_cfl": min(found.values()), "default_cfl": SolverConfig().cfl}


def case_body_into_fluid(s: Settings, speed: float) -> dict:
    """A 0.06 m box (water density) shot down into 0.1 m of water in a closed tank."""
    dx = 0.02 if s.quick else 0.01
    b = builder(spacing=dx)
    b.add_fluid_box([0.0, 0.0, 0.0], [0.2, 0.2, 0.1])
    b.add_tank([0.0, 0.0, 0.0], [0.2, 0.2, 0.3], open_top=False)
    b.add_body(box("shot", (0.06, 0.06, 0.06), (0.1, 0.1, 0.22), (0.0, 0.0, -speed)))
    return Probe(world_from(b, s), s).run(0.1 if s.quick else 0.5, 1e-3).figures()


def case_ball_pile(s: Settings) -> dict:
    """n^3 balls (2 cm, one sphere each) in a grid above the floor of an open tank, dropped to pile up."""
    n, size = 5 if s.quick else 10, 0.02
    gap = 1.5 * size
    width = n * gap + 0.1
    b = builder(spacing=0.02, sleep_time=0.5)
    b.add_tank([0.0, 0.0, 0.0], [width, width, 0.3 + n * gap], open_top=True)
    for i, j, k in np.ndindex(n, n, n):
        pos = (0.05 + (i + 0.5) * gap + 0.1 * size * (k % 2), 0.05 + (j + 0.5) * gap, 0.1 + (k + 0.5) * gap)
        b.add_body(BodySpec(f"b{i}_{j}_{k}", "sphere", (0.5 * size,), position=pos, density=500.0))
    world = world_from(b, s)
    probe = Probe(world, s).run(0.5 if s.quick else 1.0)
    return {**probe.figures(), "bodies_outside": count_outside(world.body_centers_of_mass(), tanks(world))}


def case_soak_slosh(s: Settings) -> dict:
    """A water block pushed at 0.5 m/s sloshing in a closed tank for many substeps."""
    b = builder(spacing=0.02)
    b.add_fluid_box([0.0, 0.0, 0.0], [0.1, 0.1, 0.1], velocity=(0.5, 0.0, 0.0))
    b.add_tank([0.0, 0.0, 0.0], [0.2, 0.1, 0.2], open_top=False)
    steps = 3000 if s.quick else 100_000
    return {**Probe(world_from(b, s), s).run(steps=steps).figures(), "target_steps": steps}


def case_coincident_particles(s: Settings) -> dict:
    """The resting tank plus one particle placed exactly on an interior particle: the pair must part."""
    world = scene_world("hydrostatic", s, spacing=0.02)
    dx = world.model.config.spacing
    x = world.positions().astype(np.float64)
    target = x[np.argmin(np.linalg.norm(x - [0.05, 0.05, 0.1], axis=1))]
    world.add_fluid_box(target - 0.5 * dx, target + 0.5 * dx)
    x = world.positions()
    pair = np.flatnonzero(np.all(x == x[-1], axis=1))  # the new particle and its twin
    figures = Probe(world, s).run(0.5 if s.quick else 2.0).figures()
    x = world.positions()
    return {**figures, "coincident_pairs": len(pair) - 1,
            "max_speed_over_c": figures["max_speed"] / world.model.sound_speed,
            "pair_distance_end_dx": float(np.linalg.norm(x[pair[0]] - x[pair[-1]])) / dx}


def case_mass_ratio(s: Settings, ratio: float) -> dict:
    """A heavy box resting on a light one (density ratio ``ratio``) on a floor; 2x2x2 spheres each,
    the heavy one straight above (sphere on sphere, held by friction) and spawned 2 mm above it.
    (Shifted by a sphere radius into the light box's one hollow, the heavy box put the pair's
    centre of mass over the light box's corner sphere, the edge of its footprint: at 1000:1 the
    pair toppled, gap loss 0.11-0.13 m, while at 1:1 it stood at 2.5 deg.)"""
    b = floor_builder(contact_stiffness=1e4)
    light, heavy, r = 10.0, 10.0 * ratio, 0.025
    b.add_body(box("light", (0.1, 0.1, 0.1), (0.0, 0.0, 0.05), density=light, sphere_radius=r))
    b.add_body(box("heavy", (0.1, 0.1, 0.1), (0.0, 0.0, 0.15 + 0.002), density=heavy, sphere_radius=r))
    world = world_from(b, s)
    gap0 = float(np.diff(world.body_centers_of_mass()[:, 2])[0])
    gaps = []
    probe = Probe(world, s).run(0.15 if s.quick else 2.0,
                                every=lambda w: gaps.append(float(np.diff(w.body_centers_of_mass()[:, 2])[0])))
    return {**probe.figures(), "gap_loss_m": gap0 - min(gaps, default=gap0), "mass_ratio": ratio}


DEGENERATE_CUBE = """# a 0.1 m cube with three zero-area faces: a repeated vertex, a collinear triple, a duplicate point
v -0.05 -0.05 -0.05
v 0.05 -0.05 -0.05
v 0.05 0.05 -0.05
v -0.05 0.05 -0.05
v -0.05 -0.05 0.05
v 0.05 -0.05 0.05
v 0.05 0.05 0.05
v -0.05 0.05 0.05
v 0.0 -0.05 -0.05
v -0.05 -0.05 -0.05
f 1 3 2
f 1 4 3
f 5 6 7
f 5 7 8
f 1 2 6
f 1 6 5
f 2 3 7
f 2 7 6
f 3 4 8
f 3 8 7
f 4 1 5
f 4 5 8
f 1 1 2
f 1 9 2
f 10 1 4
"""


def case_degenerate_mesh(s: Settings) -> dict:
    """A mesh body with zero-area faces dropped on a floor: handled (falls and rests) or refused."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "degenerate_cube.obj"
        path.write_text(DEGENERATE_CUBE)
        world = world_from(floor_builder(), s)
        try:
            world.add_body(BodySpec("mesh", "mesh", (1.0, 1.0, 1.0), mesh_path=str(path), position=(0.0, 0.0, 0.2)))
        except ValueError as exc:
            return rejection(exc)
        return Probe(world, s).run(0.5 if s.quick else 1.5).figures()


# coarser spacings that divide the scenes' fluid blocks and tanks (a block that does not fit the lattice
# overfills by up to half a spacing and starts with a pressure blast); the others have no fluid
QUICK_SPACING = {"hydrostatic": 0.02, "dam_break": DAM_A / 12, "demo": 0.05, "floating_box": 0.04,
                 "teapot_rain": 0.04, "momentum": 0.04, "impact_pressure": 0.02}
# the impact scene samples its probes every millisecond; the rest case needs no probes
QUICK_FRAME_DT = {"impact_pressure": 1 / 60}
# [s] where 1 s is slow on 2 cores: 200 teapots (1 s takes 1.5 min), stiff DEM stacks and collisions
QUICK_DURATION = {"teapot_rain": 0.3, "stack": 0.5, "momentum": 0.5, "many_bodies": 0.05}
# scenes whose 10 s would take a GPU for too long: their own duration (many_bodies: every flyer landed)
DURATION = {"many_bodies": 1.5}
# sized scenes (hetfluid_ros.sim.scenes.many_bodies): quick on 64 bodies at the scene's spacing (its
# 10 cm pool needs it), whose 0.05 s sees the bed on the floor and the flyers rise (2 s on 2 cores);
# the default size is the scene's 10,000
QUICK_BODIES = {"many_bodies": 64}


def case_builtin_rest(s: Settings, name: str) -> dict:
    """A built-in scene with every default, for 10 s (quick: 1 s, coarser fluid)."""
    overrides = {"spacing": QUICK_SPACING[name]} if s.quick and name in QUICK_SPACING else {}
    if s.quick and name in QUICK_FRAME_DT:
        overrides["frame_dt"] = QUICK_FRAME_DT[name]
    if s.quick and name in QUICK_BODIES:
        world = World(many_bodies.scene(QUICK_BODIES[name], **overrides).finalize(s.device))
    else:
        world = scene_world(name, s, **overrides)
    return Probe(world, s).run(QUICK_DURATION.get(name, 1.0) if s.quick else DURATION.get(name, 10.0)).figures()
