"""Validation cases of the rigid-body side against analytic results (reference/analytic_references.md).

Each ``case_<name>(device, quick) -> dict`` returns its figures (errors are fractions) and the
acceptance bound it is held to. ``quick`` is a coarse/short run for CI (tens of seconds on a
2-core CPU); the default resolution is the one the acceptance figures refer to.
"""

from __future__ import annotations

import math

import numpy as np

from ..sim.rigid.bodies import quat_to_matrix_np
from ..sim.scenes import load_scene
from ..sim.world import World
from .surface import half_density_level, top_particle_level

G = 9.81


def _run(world: World, duration: float, frame_dt: float | None = None, every=None) -> None:
    frame_dt = frame_dt or world.model.config.frame_dt
    for k in range(max(1, round(duration / frame_dt))):
        world.step_frame(frame_dt)
        if every is not None:
            every(world)


def _body(world: World, name: str) -> int:
    return world.body_names().index(name)


# -- Archimedes ------------------------------------------------------------------------------------
def floating_draft(device: str, quick: bool, coupling: str, duration: float | None = None,
                   overrides: dict | None = None) -> dict:
    """Settle the floating_box scene and measure the box's mean draft over the last 40 %, to the
    SPH half-density surface (``draft``) and to the top particle's cell (``draft_top_particle``;
    see :mod:`.surface`)."""
    scene = load_scene("floating_box", {"spacing": 0.02 if quick else 0.01, "coupling": coupling,
                                        **(overrides or {})})
    world = World(scene.finalize(device))
    spacing = world.model.config.spacing
    spec = scene.bodies[0]
    w_box, _, h_box = spec.size
    s = spec.density / scene.config.rest_density
    duration = duration or (2.0 if quick else 2.5)
    frames = max(1, round(duration / scene.config.frame_dt))
    drafts, tilts, tops, lift = [], [], [], []
    k_box = _body(world, "box")
    weight = float(world.rigid.pack().mass[0]) * float(np.linalg.norm(scene.config.gravity))
    for f in range(frames):
        world.step_frame()
        lift.append(world.body_hydro_wrenches()[0][k_box][2] / weight)  # fluid force up / the box's weight
        if f >= 0.6 * frames and (f - frames) % 3 == 0:
            names, pos, quat = world.body_poses()
            c = pos[k_box]
            half = 0.5 * w_box + world.model.h
            x = world.positions().astype(np.float64)
            level = half_density_level(x, spacing, world.model.h, world.model.particle_mass,
                                       world.model.rest_density, c[:2] - half, c[:2] + half)
            bottom = c[2] - 0.5 * h_box
            drafts.append(level - bottom)
            tops.append(top_particle_level(x, spacing, c[:2] - half, c[:2] + half) - bottom)
            r = quat_to_matrix_np(quat[k_box:k_box + 1])[0]
            tilts.append(math.degrees(math.acos(min(1.0, abs(r[2, 2])))))
    draft, draft_top = float(np.mean(drafts)), float(np.mean(tops))
    target = s * h_box
    settled = lift[int(0.6 * frames):]
    early = lift[:max(1, int(round(0.1 / scene.config.frame_dt)))]
    return {"draft": draft, "draft_target": target, "draft_error": abs(draft - target) / target,
            # the reported wrench (~/bodies/wrenches) at rest carries the weight; while falling in, it does not
            "wrench_weight_error": abs(float(np.mean(settled)) - 1.0),
            "wrench_weight_error_first_0_1_s": abs(float(np.mean(early)) - 1.0),
            "draft_top_particle": draft_top, "draft_error_top_particle": abs(draft_top - target) / target,
            "draft_std": float(np.std(drafts)), "max_tilt_deg": float(max(tilts)), "spacing": spacing,
            "surface_minus_top_layer": draft - draft_top, "coupling": coupling,
            "fluid_particles": world.model.fluid_count}


FLOATING_SERIES = {True: (0.02,), False: (0.02, 0.01, 0.005)}  # quick (CPU) / default (GPU: 0.005 is 221k particles)


def case_floating_box(device: str, quick: bool, overrides: dict | None = None) -> dict:
    """Box W = 2H, s = 0.5: draft vs s*H with the boundary coupling (bound 3 % at every
    resolution, both surface definitions reported) and with 'dem' (reported: it sinks)."""
    series = []
    for dx in FLOATING_SERIES[bool(quick)]:
        series.append(floating_draft(device, quick, "boundary", overrides={**(overrides or {}), "spacing": dx}))
    b = series[-1]
    d = floating_draft(device, quick, "dem", overrides=overrides)
    worst = max(r["draft_error"] for r in series)
    return {"draft_error": b["draft_error"], "draft_error_top_particle": b["draft_error_top_particle"],
            "draft_error_max_over_series": worst, "draft_error_dem": d["draft_error"], "draft": b["draft"],
            "wrench_weight_error": b["wrench_weight_error"], "wrench_weight_error_dem": d["wrench_weight_error"],
            "bound_wrench_weight_error": 0.03,
            "draft_dem": d["draft"], "draft_target": b["draft_target"], "draft_std": b["draft_std"],
            "max_tilt_deg": b["max_tilt_deg"], "spacing": b["spacing"], "fluid_particles": b["fluid_particles"],
            "series": [{k: r[k] for k in ("spacing", "fluid_particles", "draft", "draft_error", "draft_top_particle",
                                          "draft_error_top_particle", "draft_std", "max_tilt_deg")} for r in series],
            "bound_draft_error": 0.03, "passed": worst < 0.03 and b["wrench_weight_error"] < 0.03}


# -- DEM restitution --------------------------------------------------------------------------------
def bounce_once(device: str, v0: float, steps_per_contact: float | None) -> dict:
    """Ball at v0 [m/s] onto the static floor, no gravity; frames of t_c/steps_per_contact
    (None: the solver's own contact time step). Returns measured and analytic e and t_c."""
    from dataclasses import replace

    scene = load_scene("bounce", {"gravity": [0.0, 0.0, 0.0]})
    ball = next(b for b in scene.bodies if b.name == "ball")
    floor = next(b for b in scene.bodies if b.name == "floor")
    contact_z = floor.position[2] + 0.5 * floor.size[2] + ball.sphere_radius  # floor sphere top + ball radius
    scene.bodies[scene.bodies.index(ball)] = replace(
        ball, position=(ball.position[0], ball.position[1], contact_z + 0.002), linear_velocity=(0, 0, -v0))
    world = World(scene.finalize(device))
    k_ball = _body(world, "ball")
    arrays = world.rigid.pack()
    m = arrays.mass[arrays.index["ball"]]
    cfg = world.model.config
    e = ball.restitution
    zeta = -math.log(e) / math.sqrt(math.pi**2 + math.log(e) ** 2)
    omega_d = math.sqrt(cfg.contact_stiffness / m) * math.sqrt(1 - zeta * zeta)
    t_c = math.pi / omega_d
    if steps_per_contact is None:  # the solver's limit: t_c/contact_steps of the lightest possible pair (m/2)
        omega_min = math.sqrt(cfg.contact_stiffness / (0.5 * m)) * math.sqrt(1 - zeta * zeta)
        frame_dt = math.pi / omega_min / cfg.contact_steps
    else:
        frame_dt = t_c / steps_per_contact
    samples = []
    for _ in range(int((0.002 / v0 + 2.0 * t_c) / frame_dt)):
        world.step_frame(frame_dt)
        com = world.body_centers_of_mass()[k_ball]
        samples.append((world.time, com[2], world.body_velocities()[0][k_ball][2]))
    t, z, vz = (np.array(c) for c in zip(*samples))
    inside = z < contact_z
    first, last = np.argmax(inside), len(inside) - 1 - np.argmax(inside[::-1])
    # contact begins/ends where z crosses contact_z: interpolate between frames
    t_in = np.interp(contact_z, [z[first], z[first - 1]], [t[first], t[first - 1]]) if first > 0 else t[first]
    t_out = np.interp(contact_z, [z[last], z[last + 1]], [t[last], t[last + 1]])
    e_meas = float(vz[last + 1:].mean()) / v0
    tc_meas = float(t_out - t_in)
    return {"e": e_meas, "e_target": e, "t_c": tc_meas, "t_c_target": t_c,
            "substeps_per_contact": t_c / world.last_frame_info()["dt"]}


BODY_SIZE = 0.1  # [m] box edge and teapot scale of the body restitution cases (sphere r = 1 cm: 125 / 368 spheres)
_EDGE_DOWN = (math.sin(math.pi / 8), 0.0, 0.0, math.cos(math.pi / 8))  # 45 deg about x: an edge under the COM
_TILT = math.atan(math.sqrt(2.0))  # about (1, -1, 0)/sqrt(2): the body diagonal (-1,-1,-1) turns to -z
_CORNER_DOWN = (math.sin(_TILT / 2) / math.sqrt(2), -math.sin(_TILT / 2) / math.sqrt(2), 0.0, math.cos(_TILT / 2))
_TEAPOT_UPRIGHT = (math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4))  # the file's +y up turned to +z
BODY_LANDINGS = {"box_flat": ("box", (0.0, 0.0, 0.0, 1.0)), "box_edge": ("box", _EDGE_DOWN),
                 "box_corner": ("box", _CORNER_DOWN), "teapot": ("mesh", _TEAPOT_UPRIGHT)}
BODY_SPEEDS = (1.0, 5.0, 10.0)
QUICK_LANDINGS = (("box_flat", 10.0), ("box_edge", 5.0), ("box_corner", 1.0), ("teapot", 10.0))


def _landing_spec(landing: str, v0: float, e: float, position=(0.0, 0.0, 0.0)):
    from importlib import resources

    from ..sim.rigid.spec import BodySpec

    shape, q = BODY_LANDINGS[landing]
    mesh = str(resources.files("hetfluid_ros.sim.scenes").joinpath("meshes", "teapot.obj")) if shape == "mesh" else None
    return BodySpec("body", shape, (BODY_SIZE,) * 3, position=position, orientation=q, mesh_path=mesh,
                    linear_velocity=(0.0, 0.0, -v0), density=500.0, restitution=e, friction=0.0)


def body_bounce(device: str, landing: str, v0: float, e: float = 0.5) -> dict:
    """A body of many spheres (``landing`` in BODY_LANDINGS) hits a floor plane at v0 [m/s], no
    gravity, no friction; the body's e = v_n after / v_n before of its contact
    point (the centroid of the spheres that touched), taken when the last sphere leaves the floor.
    The boxes land with their face, edge or corner straight under the COM (no spin: e is also
    v_com after / v0); the teapot's COM is off its base's centre (spout, handle), so it spins off."""
    from ..sim.config import SolverConfig
    from ..sim.contact import static_overlap_depth
    from ..sim.model import ModelBuilder

    import warp as wp

    cfg = SolverConfig.from_mapping({"spacing": 0.02, "sleep_time": 0.0, "gravity": [0.0, 0.0, 0.0]})
    builder = ModelBuilder(cfg)
    builder.add_plane([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0], name="floor")
    world = World(builder.finalize(device))
    world.add_body(_landing_spec(landing, v0, e))
    r = float(world.rigid.pack().radius[0])
    lowest = float(world.rigid_sphere_positions()[:, 2].min())
    world.add_body(_landing_spec(landing, v0, e, (0.0, 0.0, r + 0.0005 - lowest)))  # 0.5 mm above the sample tops
    rigid = world.rigid
    depth = wp.zeros(int(rigid.pack().sphere_count[0]), dtype=float, device=device)

    def touching() -> np.ndarray:
        x = wp.array(world.rigid_sphere_positions(), dtype=wp.vec3, device=device)
        wp.launch(static_overlap_depth, len(x), [rigid.static_hash.id, rigid.static_x, rigid.static_r,
                                                 rigid.static_reach, *rigid.solids, x, r, depth], device=device)
        return depth.numpy() > 0.0

    frame_dt, touched, contact_time = 1e-3 / v0, None, 0.0
    for _ in range(int(0.05 / frame_dt)):
        world.step_frame(frame_dt)
        now = touching()
        if now.any():
            touched, contact_time = (now if touched is None else touched | now), contact_time + frame_dt
        elif touched is not None:
            break
    a = rigid.arrays
    lever = world.rigid_sphere_positions().astype(np.float64)[touched].mean(axis=0) - a.x[0]  # contact centroid
    v_point = a.v[0] + np.cross(a.w[0], lever)
    return {"e": float(v_point[2]) / v0, "e_com": float(a.v[0, 2]) / v0, "spin_after": float(np.linalg.norm(a.w[0])),
            "contact_time": contact_time, "spheres": int(a.sphere_count[0]), "spheres_touched": int(touched.sum()),
            "separated": touched is not None and not touching().any()}


def case_restitution(device: str, quick: bool) -> dict:
    """Restitution e = 0.5, two parts:

    - one-sphere ball onto a static floor of spheres at 1 m/s, no gravity: e and t_c vs the
      linear spring-dashpot (bounds 3 % and 10 %), at t_c/100 (quick) or t_c/200 substeps, and
      at the solver's default contact step;
    - bodies of many spheres (:func:`body_bounce`: a 0.1 m box flat, on an edge, on a corner,
      and a teapot upright) onto the floor lattice at 1, 5 and 10 m/s, the solver's own substeps:
      every e within 5 % (quick: one speed per body, :data:`QUICK_LANDINGS`).
    """
    fine = bounce_once(device, 1.0, 100 if quick else 200)
    default = bounce_once(device, 1.0, None)
    e_err = abs(fine["e"] - fine["e_target"]) / fine["e_target"]
    tc_err = abs(fine["t_c"] - fine["t_c_target"]) / fine["t_c_target"]
    runs = QUICK_LANDINGS if quick else [(name, v) for name in BODY_LANDINGS for v in BODY_SPEEDS]
    bodies = {f"{name}_{v:g}": body_bounce(device, name, v, fine["e_target"]) for name, v in runs}
    body_e = {key: b["e"] for key, b in bodies.items()}
    body_err = max(abs(x - fine["e_target"]) / fine["e_target"] for x in body_e.values())
    separated = all(b["separated"] for b in bodies.values())
    return {"restitution_measured": fine["e"], "restitution_target": fine["e_target"], "restitution_error": e_err,
            "contact_time": fine["t_c"], "contact_time_target": fine["t_c_target"], "contact_time_error": tc_err,
            "substeps_per_contact": fine["substeps_per_contact"],
            "restitution_at_default_dt": default["e"],
            "restitution_error_at_default_dt": abs(default["e"] - default["e_target"]) / default["e_target"],
            "contact_time_error_at_default_dt": abs(default["t_c"] - default["t_c_target"]) / default["t_c_target"],
            "substeps_per_contact_default": default["substeps_per_contact"],
            "body_restitution": body_e, "body_restitution_max_error": body_err,
            "body_spin_after": max(b["spin_after"] for b in bodies.values()),
            "bound_restitution_error": 0.03, "bound_contact_time_error": 0.10, "bound_body_restitution_error": 0.05,
            "passed": e_err < 0.03 and tc_err < 0.10 and body_err < 0.05 and separated}


# -- momentum ----------------------------------------------------------------------------------------
def total_momentum(world: World) -> np.ndarray:
    """Fluid plus body momentum [kg m/s], float64, shape (3,)."""
    p = world.model.particle_mass * world.velocities().astype(np.float64).sum(axis=0)
    a = world.rigid.arrays
    return p + (a.mass[:, None] * a.v).sum(axis=0)


def case_momentum(device: str, quick: bool, coupling: str = "boundary", overrides: dict | None = None) -> dict:
    """Zero gravity, no walls, fluid blob + bodies colliding: |P(t) - P(0)| / sum |m v| (bound 1e-5)."""
    scene = load_scene("momentum", {"coupling": coupling, **(overrides or {})})
    world = World(scene.finalize(device))
    a = world.rigid.pack()
    scale = float(world.model.particle_mass * np.linalg.norm(world.velocities(), axis=1).sum()
                  + (a.mass * np.linalg.norm(a.v, axis=1)).sum())
    p0 = total_momentum(world)
    v0 = a.v.copy()
    target_steps = 600 if quick else 2000
    drift, contacts = 0.0, 0
    while world.substeps_total < target_steps:
        world.step_frame()
        info = world.last_frame_info()
        contacts = max(contacts, info["active_bodies"])
        drift = max(drift, float(np.linalg.norm(total_momentum(world) - p0)) / scale)
    dv = np.linalg.norm(world.rigid.arrays.v - v0, axis=1)  # proof that the bodies were hit
    return {"momentum_drift": drift, "steps": world.substeps_total, "simulated_time": world.time,
            "momentum_scale": scale, "max_active_bodies": contacts,
            "body_speed_change": [float(x) for x in dv], "bound": 1e-5, "passed": drift < 1e-5}


# -- stacking ----------------------------------------------------------------------------------------
def case_stack(device: str, quick: bool, duration: float | None = None) -> dict:
    """Five boxes on the floor, sleeping off, over 10 s (quick: 3 s; aligned stacks 1 s):

    - the ``stack`` scene, each box nested in the lattice hollows of the one below: largest tilt
      (bound 2 deg);
    - aligned (:func:`aligned_stack`, sphere on sphere, so only friction holds it): friction 0.5
      holds within 2 deg, and friction 0 must slide (lateral drift > 2 mm: the negative control).
    """
    duration = duration or (3.0 if quick else 10.0)
    scene = load_scene("stack", {"sleep_time": 0.0})
    world = World(scene.finalize(device))
    tilt, drift = run_measuring_tilt_and_drift(world, duration)
    z = world.body_poses()[1][:, 2]
    aligned_duration = 1.0 if quick else duration
    held = aligned_stack(device, 0.5, aligned_duration)
    free = aligned_stack(device, 0.0, aligned_duration)
    passed = tilt < 2.0 and held["max_tilt_deg"] < 2.0 and free["max_lateral_drift"] > ALIGNED_SLIDE
    return {"max_tilt_deg": tilt, "max_lateral_drift": drift, "duration": duration,
            "top_height": float(z.max()), "aligned_max_tilt_deg": held["max_tilt_deg"],
            "aligned_max_lateral_drift": held["max_lateral_drift"],
            "aligned_mu0_max_tilt_deg": free["max_tilt_deg"],
            "aligned_mu0_max_lateral_drift": free["max_lateral_drift"],
            "aligned_duration": aligned_duration, "bound_tilt_deg": 2.0, "bound_aligned_mu0_min_drift": ALIGNED_SLIDE,
            "passed": passed}


def run_measuring_tilt_and_drift(world: World, duration: float) -> tuple[float, float]:
    """Run ``duration`` [s]; the largest tilt of any body's z axis from vertical [deg] and the largest
    horizontal drift of any body from where it started [m], over every frame."""
    tilt = drift = 0.0
    x0 = world.body_poses()[1].copy()

    def measure(w):
        nonlocal tilt, drift
        _, pos, quat = w.body_poses()
        r = quat_to_matrix_np(quat)
        tilt = max(tilt, float(np.degrees(np.arccos(np.clip(np.abs(r[:, 2, 2]), 0, 1))).max()))
        drift = max(drift, float(np.linalg.norm(pos[:, :2] - x0[:, :2], axis=1).max()))

    _run(world, duration, every=measure)
    return tilt, drift


ALIGNED_SLIDE = 0.002  # [m] the frictionless aligned stack must slide at least this far (negative control)


# -- friction: incline and aligned stack ----------------------------------------------------------------
def _plane_world(device: str, normal, size, **params) -> World:
    from ..sim.config import SolverConfig
    from ..sim.model import ModelBuilder

    builder = ModelBuilder(SolverConfig.from_mapping({"spacing": 0.02, "sleep_time": 0.0, **params}))
    builder.add_plane([0.0, 0.0, 0.0], normal, size, name="floor")
    return World(builder.finalize(device))


def slide_on_incline(device: str, theta_deg: float, mu: float, duration: float) -> dict:
    """A 0.1 m box (0.5 kg, 125 spheres) released at rest on a plane inclined by theta [deg] with
    friction mu: its displacement down the slope (in all, and ``creep`` after the first 0.1 s, once
    the tangential springs carry the load), and its acceleration (least-squares parabola after
    the first 0.1 s) against g (sin theta - mu cos theta) when that is positive."""
    from ..sim.rigid.spec import BodySpec

    theta = math.radians(theta_deg)
    normal = np.array([-math.sin(theta), 0.0, math.cos(theta)])
    down = np.array([-math.cos(theta), 0.0, -math.sin(theta)])
    world = _plane_world(device, normal, [0.4, 2.5])  # (across, along the slope)
    q = (0.0, -math.sin(0.5 * theta), 0.0, math.cos(0.5 * theta))  # turned onto the slope
    start = 0.05 * normal - 1.0 * down  # sphere centres r above the plane, 1 m up the slope
    world.add_body(BodySpec("box", "box", (0.1, 0.1, 0.1), position=tuple(start), orientation=q, friction=mu,
                            density=500.0))
    x0 = float(world.body_centers_of_mass()[0] @ down)
    ts, xs = [], []
    def record(w):
        ts.append(w.time)
        xs.append(float(w.body_centers_of_mass()[0] @ down) - x0)

    _run(world, duration, every=record)
    ts, xs = np.array(ts), np.array(xs)
    late = ts > 0.1
    expected = G * (math.sin(theta) - mu * math.cos(theta))
    accel = 2.0 * float(np.polyfit(ts[late], xs[late], 2)[0])
    creep = float(xs[-1] - xs[late][0])  # after the springs have taken the load
    out = {"theta_deg": theta_deg, "mu": mu, "displacement": float(xs[-1]), "creep": creep, "acceleration": accel,
           "acceleration_expected": max(expected, 0.0), "sticks_expected": expected <= 0.0}
    out["acceleration_error"] = abs(accel - expected) / expected if expected > 0.0 else None
    return out


INCLINE_RUNS = ((20.0, 0.5), (25.0, 0.5), (30.0, 0.3), (40.0, 0.5), (20.0, 0.0))
QUICK_INCLINE_RUNS = ((20.0, 0.5), (30.0, 0.3))
STICK_BOUND = 1e-5  # [m] a box with tan theta < mu creeps less than this after settling (1 um/s over 1 s)
SLIDE_BOUND = 0.03  # acceleration error above the friction angle


def case_incline(device: str, quick: bool) -> dict:
    """Box on an incline (:func:`slide_on_incline`): below the friction angle (tan theta < mu) it
    must stick (creep < 10 um after the first 0.1 s; the springs taking the load move it ~0.1 mm
    before), above it slide at g (sin theta - mu cos theta)
    within 3 % (mu = 0: g sin theta). 1 s each (quick: 0.5 s, two runs)."""
    runs = QUICK_INCLINE_RUNS if quick else INCLINE_RUNS
    duration = 0.5 if quick else 1.0
    out = [slide_on_incline(device, theta, mu, duration) for theta, mu in runs]
    stick = [abs(r["creep"]) for r in out if r["sticks_expected"]]
    slide = [r["acceleration_error"] for r in out if not r["sticks_expected"]]
    return {"runs": out, "max_stick_creep": max(stick), "max_slide_acceleration_error": max(slide),
            "max_stick_displacement": max(abs(r["displacement"]) for r in out if r["sticks_expected"]),
            "duration": duration, "bound_stick_creep": STICK_BOUND, "bound_slide_acceleration_error": SLIDE_BOUND,
            "passed": max(stick) < STICK_BOUND and max(slide) < SLIDE_BOUND}


def aligned_stack(device: str, mu: float, duration: float, boxes: int = 5, offset: float = 0.0005,
                  size: float = 0.1) -> dict:
    """``boxes`` boxes (edge ``size`` [m], a multiple of the 2 cm sphere pitch) stacked sphere on sphere (each lattice straight above the one below,
    not in its hollows), every other box ``offset`` [m] off the axis so that no sphere sits exactly
    on top of another (balanced only by friction), on a floor plane, friction mu: the largest tilt
    [deg] and lateral drift [m] over ``duration`` [s]."""
    from ..sim.rigid.spec import BodySpec

    world = _plane_world(device, [0.0, 0.0, 1.0], [1.0, 1.0])
    for k in range(boxes):
        off = offset * (k % 2)
        world.add_body(BodySpec(f"box{k}", "box", (size,) * 3, position=(off, off, size * (0.5 + k)), friction=mu,
                                density=500.0))
    tilt, drift = run_measuring_tilt_and_drift(world, duration)
    return {"mu": mu, "max_tilt_deg": tilt, "max_lateral_drift": drift,
            "top_height": float(world.body_poses()[1][:, 2].max())}


CASES = {"floating_box": case_floating_box, "restitution": case_restitution, "momentum": case_momentum,
         "stack": case_stack, "incline": case_incline}
