"""Static description of a simulation: parameters, fluid layout, static boundary samples.

:class:`ModelBuilder` collects the scene on the host; :meth:`ModelBuilder.finalize` makes an
immutable :class:`Model` on a device (the Newton builder/model split). Time-varying data lives
in :class:`~hetfluid_ros.sim.state.State`, made by :meth:`Model.state`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from . import sampling
from .boundary import akinci_psi, wall_self_density
from .config import SolverConfig
from .hashing import SpatialHash
from .kernels import density_scale, lattice_spiky_moment
from .probes import HeightGauge, PressureProbe
from .state import State

EOS_TAIT = 0
EOS_MUELLER = 1
STANDARD_GRAVITY = 9.81  # [m/s^2]
# a scene whose centre is farther than this from the world origin is simulated in a local frame
# centred on it: float32 spacing at 1e5 m is 8 mm, so far scenes would lose their lattice
FAR_FROM_ORIGIN = 1000.0  # [m]
TANK_FACES = ("floor", "lid", "walls_x", "walls_y")  # faces a tank's friction may name


@dataclass
class StaticObject:
    """One static geometry item, kept for diagnostics (e.g. the floor force) and visualisation."""

    name: str
    kind: str
    params: dict
    first: int = 0  # index range of its samples in the boundary arrays
    count: int = 0


@dataclass
class ModelBuilder:
    """Host-side scene assembly. All positions in metres, world frame, z up."""

    config: SolverConfig = field(default_factory=SolverConfig)
    fluid_positions: list = field(default_factory=list)
    fluid_velocities: list = field(default_factory=list)
    _static_points: list = field(default_factory=list)
    _static_friction: list = field(default_factory=list)
    _static_lattice: list = field(default_factory=list)  # True: lattice wall (psi = m); False: Akinci
    _static_solids: list = field(default_factory=list)  # oriented boxes the lattice walls fill (sampling.Solid)
    _static_solid_of: list = field(default_factory=list)  # per item: solid index of each sample (-1: none)
    statics: list = field(default_factory=list)
    bodies: dict = field(default_factory=dict)  # name -> rigid.BodySpec, added to the World at start
    probes: list = field(default_factory=list)  # probes.PressureProbe
    gauges: list = field(default_factory=list)  # probes.HeightGauge
    domain: tuple | None = None  # (lo, hi) [m]: fluid leaving this box is removed (see set_domain)

    def set_domain(self, lo, hi) -> None:
        """Fluid particles that leave the box [lo, hi] (world frame [m]) are removed at the end of
        the frame they leave it in, and set no time step limit meanwhile (World.fluid_removed counts them)."""
        lo, hi = _vec3(lo, "domain lo"), _vec3(hi, "domain hi")
        if np.any(hi <= lo):
            raise ValueError(f"domain: hi {hi.tolist()} must exceed lo {lo.tolist()} on every axis")
        self.domain = (lo, hi)

    # -- fluid --------------------------------------------------------------------------------
    def add_fluid_box(self, lo, hi, velocity=(0.0, 0.0, 0.0)) -> int:
        lo, hi = _vec3(lo, "lo"), _vec3(hi, "hi")
        if np.any(hi <= lo):
            raise ValueError(f"fluid box: hi {hi.tolist()} must exceed lo {lo.tolist()} on every axis")
        pts = sampling.fluid_box(lo, hi, self.config.spacing)
        self.fluid_positions.append(pts)
        self.fluid_velocities.append(np.broadcast_to(_vec3(velocity, "velocity"), pts.shape).copy())
        return len(pts)

    # -- static geometry ----------------------------------------------------------------------
    def _add_static(self, name, kind, params, points, friction, lattice, solids=()):
        """``solids``: the oriented boxes (sampling.Solid) the item's samples fill, for the hard wall
        constraint (fluid never closer than a quarter spacing to them); empty: no constraint."""
        if len(points) == 0:
            raise ValueError(f"static '{name}': sampling produced no boundary particles (too small?)")
        first = sum(len(p) for p in self._static_points)
        points = np.asarray(points, np.float64)
        index = sampling.solid_of_samples(points, list(solids)) if solids else np.full(len(points), -1)
        self._static_solid_of.append(np.where(index >= 0, index + len(self._static_solids), -1))
        self._static_solids.extend(solids)
        self._static_points.append(points)
        self._static_friction.append(np.broadcast_to(np.asarray(friction, float), (len(points),)).copy())
        self._static_lattice.append(np.full(len(points), lattice))
        self.statics.append(StaticObject(name, kind, params, first, len(points)))

    def add_tank(self, lo, hi, name="tank", open_top=True, thickness=None, friction=1.0):
        """A container whose inner (fluid) volume is [lo, hi]; walls ``thickness`` (default h) thick.

        ``friction``: one number for every wall, or a mapping with any of ``floor``, ``lid``,
        ``walls_x`` (the two walls facing +-x) and ``walls_y`` (missing ones: 1.0), e.g. a slab
        between free-slip side walls for a 2D comparison. Edge and corner samples belong to
        the floor, then the lid, then the x walls.
        """
        lo, hi = _vec3(lo, "lo"), _vec3(hi, "hi")
        if np.any(hi <= lo):
            raise ValueError(f"tank '{name}': hi must exceed lo on every axis")
        t = self._thickness(thickness)
        pts = sampling.tank_walls(lo, hi, self.config.spacing, t, open_top)
        solids = sampling.tank_solids(lo, hi, t, open_top)
        if isinstance(friction, dict):
            unknown = set(friction) - set(TANK_FACES)
            if unknown:
                raise ValueError(f"tank '{name}': friction: unknown face {sorted(unknown)[0]!r} "
                                 f"(faces: {', '.join(TANK_FACES)})")
            faces = ["floor"] + ([] if open_top else ["lid"]) + ["walls_x"] * 2 + ["walls_y"] * 2
            per_solid = np.array([float(friction.get(f, 1.0)) for f in faces])
            friction = per_solid[sampling.solid_of_samples(pts, solids)]
        self._add_static(name, "tank", {"lo": lo, "hi": hi, "open_top": open_top, "thickness": t},
                         pts, friction, True, solids)

    def add_box(self, lo, hi, name="box", friction=1.0):
        """A solid box obstacle occupying [lo, hi]."""
        lo, hi = _vec3(lo, "lo"), _vec3(hi, "hi")
        if np.any(hi <= lo):
            raise ValueError(f"box '{name}': hi must exceed lo on every axis")
        t = self._thickness(None)
        pts = sampling.solid_box_shell(lo, hi, self.config.spacing, t)
        self._add_static(name, "box", {"lo": lo, "hi": hi}, pts, friction, True, [sampling.box_solid(lo, hi)])

    def add_plane(self, point, normal, size, name="plane", friction=1.0):
        """A finite plane patch of ``size`` (su, sv) [m], solid behind its ``normal``."""
        point, normal = _vec3(point, "point"), _vec3(normal, "normal")
        if np.linalg.norm(normal) == 0:
            raise ValueError(f"plane '{name}': normal must be non-zero")
        size = np.asarray(size, float)
        if size.shape != (2,) or np.any(~np.isfinite(size)) or np.any(size <= 0):
            raise ValueError(f"plane '{name}': size must be two positive numbers, got {size.tolist()}")
        t = self._thickness(None)
        pts = sampling.plane_patch(point, normal, size, self.config.spacing, t)
        self._add_static(name, "plane", {"point": point, "normal": normal / np.linalg.norm(normal),
                                         "size": size}, pts, friction, True, [sampling.plane_solid(point, normal, size, t)])

    def add_mesh(self, vertices, faces, name="mesh", friction=1.0):
        """A static triangle mesh (already in world coordinates), sampled as one surface layer."""
        vertices = np.asarray(vertices, float)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or not np.all(np.isfinite(vertices)):
            raise ValueError(f"mesh '{name}': vertices must be finite (n,3)")
        pts = sampling.mesh_surface(vertices, np.asarray(faces, int), self.config.spacing)
        self._add_static(name, "mesh", {"vertex_count": len(vertices)}, pts, friction, False)

    def _thickness(self, thickness):
        return self.config.kernel_radius if thickness is None else float(thickness)

    # -- rigid bodies -------------------------------------------------------------------------
    def add_body(self, spec) -> None:
        """A rigid body (``rigid.BodySpec``) the World adds at construction and on reset."""
        from .rigid.spec import BodySpec

        if not isinstance(spec, BodySpec):
            raise ValueError(f"add_body: expected a BodySpec, got {type(spec).__name__}")
        self.bodies.pop(spec.name, None)  # a replaced body moves to the end, as the World adds them
        self.bodies[spec.name] = spec

    # -- sensors ------------------------------------------------------------------------------
    def add_pressure_probe(self, name, position, radius=None) -> None:
        """A pressure probe at ``position`` [m] (a point on a wall face) weighting the fluid within
        ``radius`` [m] (default: the kernel radius); see :mod:`.probes`."""
        radius = self.config.kernel_radius if radius is None else float(radius)
        if not (math.isfinite(radius) and radius > 0):
            raise ValueError(f"probe {name!r}: radius must be positive, got {radius!r}")
        self._check_sensor_name(name)
        self.probes.append(PressureProbe(str(name), tuple(_vec3(position, f"probe {name!r}: position")), radius))

    def add_height_gauge(self, name, x, y) -> None:
        """A free-surface height gauge on the vertical line (x, y) [m]; see :mod:`.probes`."""
        xy = _vec3((x, y, 0.0), f"gauge {name!r}: x, y")
        self._check_sensor_name(name)
        self.gauges.append(HeightGauge(str(name), float(xy[0]), float(xy[1])))

    def _check_sensor_name(self, name) -> None:
        if name in [s.name for s in self.probes + self.gauges]:
            raise ValueError(f"probe {name!r}: duplicate probe or gauge name")

    # -- finalize -----------------------------------------------------------------------------
    def finalize(self, device="cpu") -> "Model":
        return Model(self, device)


class Model:
    """Immutable simulation description on one device (see :class:`ModelBuilder`)."""

    def __init__(self, builder: ModelBuilder, device):
        cfg = builder.config
        self.config = cfg
        self.device = wp.get_device(device)
        self.h = cfg.kernel_radius
        self.rest_density = cfg.rest_density
        # physical mass: the fluid weighs rho0 times the volume it fills; density_scale makes a full
        # lattice of such particles read exactly rho0 through the spiky density kernel
        self.particle_mass = cfg.rest_density * cfg.spacing**3
        self.density_scale = density_scale(cfg.spacing, self.h)
        # renormalise the spiky gradient so a linear pressure field has the exact gradient on the lattice
        self.gradient_correction = 1.0 / lattice_spiky_moment(cfg.spacing, self.h)
        self.gravity = wp.vec3(*cfg.gravity)

        fluid = np.concatenate(builder.fluid_positions) if builder.fluid_positions else np.zeros((0, 3))
        vel = np.concatenate(builder.fluid_velocities) if builder.fluid_velocities else np.zeros((0, 3))
        pts = np.concatenate(builder._static_points) if builder._static_points else np.zeros((0, 3))
        # device data lives in a frame at `origin` (float64, world frame [m]); the World converts at its API
        body_positions = np.array([b.position for b in builder.bodies.values()]).reshape(-1, 3)
        self.origin = scene_origin([fluid, pts, body_positions], cfg.spacing)
        fluid, pts = fluid - self.origin, pts - self.origin
        # local frame, float32 as the device positions are compared against it
        self.domain = None if builder.domain is None else tuple(np.float32(v - self.origin) for v in builder.domain)
        self.initial_fluid_positions = fluid  # local frame
        self.initial_fluid_velocities = vel
        self.fluid_height = float(fluid[:, 2].max() - fluid[:, 2].min() + cfg.spacing) if len(fluid) else 0.0

        # weak or zero gravity still needs a stiff EOS: scale by at least standard gravity
        g = max(float(np.linalg.norm(cfg.gravity)), STANDARD_GRAVITY)
        # "up" is against gravity (z without gravity); heights along it are measured from the scene's
        # lowest fluid or static point, for free-fall speeds and positive, comparable potential energies
        g_norm = float(np.linalg.norm(cfg.gravity))
        self.up = -np.asarray(cfg.gravity, float) / g_norm if g_norm > 0 else np.array([0.0, 0.0, 1.0])
        heights = np.concatenate([fluid @ self.up, pts @ self.up])
        self._has_floor = len(heights) > 0  # nothing to fall onto: no free-fall term
        self.lowest_height = float(heights.min()) if self._has_floor else 0.0
        self.expected_speed = max([self.expected_speed_of(fluid, vel)] +
                                  [self.expected_speed_of(np.array([b.position]) - self.origin,
                                                          np.array([b.linear_velocity]))
                                   for b in builder.bodies.values()])
        self.eos = EOS_TAIT if cfg.eos == "tait" else EOS_MUELLER
        if self.eos == EOS_MUELLER:
            self.sound_speed = math.sqrt(cfg.mueller_stiffness)  # the user's k fixes it
        else:
            self.sound_speed = max(cfg.sound_speed,
                                   cfg.sound_speed_factor * math.sqrt(g * max(self.fluid_height, cfg.spacing)),
                                   self.expected_speed / cfg.max_mach)
        self.max_speed = cfg.max_speed  # fixed runaway limit [m/s]; 0 = automatic (World.runaway_speed)

        self.statics = list(builder.statics)
        self.probes, self.gauges = tuple(builder.probes), tuple(builder.gauges)
        self.initial_bodies = tuple(builder.bodies.values())  # world frame
        self.boundary_positions_host = pts  # local frame
        self.boundary_count = len(pts)
        with wp.ScopedDevice(self.device):
            self.boundary_positions = wp.array(pts.astype(np.float32), dtype=wp.vec3)
            friction = np.concatenate(builder._static_friction) if len(pts) else np.zeros(0)
            self.boundary_friction = wp.array(friction.astype(np.float32), dtype=float)
            # the static table is built once, at scene load
            self.static_hash = SpatialHash(self.h, self.device)
            self.static_hash.build(self.boundary_positions)
            lattice = np.concatenate(builder._static_lattice) if len(pts) else np.zeros(0, bool)
            psi = akinci_psi(self.static_hash, self.boundary_positions, self.rest_density, self.h, self.density_scale)
            psi = np.where(lattice, self.particle_mass, psi.numpy())
            self.boundary_psi = wp.array(psi.astype(np.float32), dtype=float)
            # host (nb,): the samples that carry a wall pressure (on a lattice, psi = m; wall_pressure 'lattice')
            self.boundary_lattice = lattice.astype(bool) & (cfg.wall_pressure == "lattice")
            self.boundary_self_density = wall_self_density(self.static_hash, self.boundary_positions,
                                                           self.boundary_psi,
                                                           wp.array(self.boundary_lattice.astype(np.int32), dtype=int),
                                                           self.h, self.density_scale)
            solids = builder._static_solids
            self.sample_solid = wp.array(_stack(builder._static_solid_of, (0,)).astype(np.int32), dtype=int)
            self.solid_center = wp.array(np.array([c - self.origin for c, _, _ in solids], np.float32).reshape(-1, 3),
                                         dtype=wp.vec3)
            self.solid_axes = wp.array(np.array([a for _, a, _ in solids], np.float32).reshape(-1, 3, 3), dtype=wp.mat33)
            self.solid_half = wp.array(np.array([hh for _, _, hh in solids], np.float32).reshape(-1, 3), dtype=wp.vec3)

    def expected_speed_of(self, points: np.ndarray, velocities: np.ndarray) -> float:
        """Fastest speed [m/s] that matter at ``points`` (n,3, local frame) with ``velocities`` (n,3)
        can reach undriven: its fastest speed plus free fall from its top to the scene's lowest point."""
        if len(points) == 0:
            return 0.0
        v0 = float(np.linalg.norm(velocities, axis=1).max())
        drop = max(float((points @ self.up).max()) - self.lowest_height, 0.0) if self._has_floor else 0.0
        return v0 + math.sqrt(2.0 * float(np.linalg.norm(self.config.gravity)) * drop)

    @property
    def fluid_count(self) -> int:
        return len(self.initial_fluid_positions)

    def state(self) -> State:
        return State.from_numpy(self.initial_fluid_positions, self.initial_fluid_velocities, self.device)

    def static_samples(self, name: str) -> slice:
        for s in self.statics:
            if s.name == name:
                return slice(s.first, s.first + s.count)
        raise KeyError(f"no static object named {name!r}")


def scene_origin(point_sets: list, spacing: float) -> np.ndarray:
    """Origin [m] of the local frame: zero for scenes near the world origin (so they run exactly
    as before), else the centre of everything in the scene, on the fluid lattice."""
    pts = np.concatenate([p for p in point_sets if len(p)] or [np.zeros((1, 3))])
    center = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    if np.abs(center).max() <= FAR_FROM_ORIGIN:
        return np.zeros(3)
    return np.round(center / spacing) * spacing


def _stack(parts: list, empty_shape: tuple) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(empty_shape)


def tait_stiffness(cfg: SolverConfig, sound_speed: float) -> float:
    """Tait B = rho0 c0^2 / gamma [Pa]."""
    return cfg.rest_density * sound_speed**2 / cfg.tait_gamma


def _vec3(value, label) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{label}: expected 3 finite numbers, got {value!r}")
    return arr
