"""Weakly compressible SPH after Müller et al. 2003, with Akinci 2012 static boundaries.

Stages per substep: hash the fluid, density + EOS, forces (pressure: the gradient of the same
spiky kernel that gives the density, so the pressure force conserves energy; viscosity: kernel
Laplacian, optional colour-field surface tension, gravity), integrate. All kernels gather
over neighbours (no float atomics), so a run repeats bit-for-bit on one device.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .boundary import WALL_CONTACT_RANGE, WALL_MARGIN, BoundarySet, boundary_pair_force, enforce_walls, wall_contact_gains
from .hashing import SpatialHash
from .kernels import SPIKY_FACTOR, poly6_grad, poly6_laplacian, spiky, spiky_grad, viscosity_laplacian
from .model import EOS_TAIT, Model, tait_stiffness
from .state import State

INTEGRATOR_SYMPLECTIC = 0
INTEGRATOR_EXPLICIT = 1


@wp.func
def equation_of_state(rho: float, rho0: float, eos: int, stiffness: float, gamma: float):
    """Pressure [Pa], clamped at zero to avoid tensile clumping at the free surface."""
    p = float(0.0)
    if eos == EOS_TAIT:
        p = stiffness * (wp.pow(rho / rho0, gamma) - 1.0)
    else:
        p = stiffness * (rho - rho0)
    return wp.max(p, 0.0)


@wp.kernel
def compute_density(fluid_grid: wp.uint64, x: wp.array(dtype=wp.vec3),
                    static_grid: wp.uint64, xb: wp.array(dtype=wp.vec3), psi: wp.array(dtype=float),
                    has_static: int, mass: float, h: float, density_scale: float, rho0: float, eos: int,
                    stiffness: float, gamma: float, rho_out: wp.array(dtype=float), p_out: wp.array(dtype=float)):
    tid = wp.tid()
    i = wp.hash_grid_point_id(fluid_grid, tid)
    xi = x[i]
    rho = float(0.0)
    q = wp.hash_grid_query(fluid_grid, xi, h)
    j = int(0)
    while wp.hash_grid_query_next(q, j):
        rho += mass * spiky(wp.length_sq(xi - x[j]), h)
    if has_static:
        qb = wp.hash_grid_query(static_grid, xi, h)
        b = int(0)
        while wp.hash_grid_query_next(qb, b):
            rho += psi[b] * spiky(wp.length_sq(xi - xb[b]), h)
    rho *= density_scale
    rho_out[i] = rho
    p_out[i] = equation_of_state(rho, rho0, eos, stiffness, gamma)


@wp.kernel
def compute_forces(fluid_grid: wp.uint64, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                   rho: wp.array(dtype=float), p: wp.array(dtype=float),
                   static_grid: wp.uint64, xb: wp.array(dtype=wp.vec3), psi: wp.array(dtype=float),
                   friction: wp.array(dtype=float), has_static: int,
                   mass: float, h: float, grad_correction: float, mu: float, sigma: float,
                   surface_threshold: float, contact_range: float, contact_k: float, contact_c: float,
                   gravity: wp.vec3, a_out: wp.array(dtype=wp.vec3)):
    tid = wp.tid()
    i = wp.hash_grid_point_id(fluid_grid, tid)
    xi = x[i]
    vi = v[i]
    rhoi = rho[i]
    p_i = p[i]
    f_pressure = wp.vec3(0.0)
    f_visc = wp.vec3(0.0)
    f_wall = wp.vec3(0.0)  # force [N] from static boundary samples
    normal = wp.vec3(0.0)  # colour-field gradient
    curvature_sum = float(0.0)  # colour-field Laplacian
    q = wp.hash_grid_query(fluid_grid, xi, h)
    j = int(0)
    while wp.hash_grid_query_next(q, j):
        if j != i:
            r = xi - x[j]
            r2 = wp.length_sq(r)
            if r2 < h * h:
                dist = wp.sqrt(r2)
                rhoj = rho[j]
                # symmetric pressure term (momentum conserving; Müller's (p_i+p_j)/2 form yields
                # only half of grad p on a full neighbourhood, doubling hydrostatic compression)
                f_pressure -= (mass * rhoi * (p_i / (rhoi * rhoi) + p[j] / (rhoj * rhoj))) * spiky_grad(r, dist, h)
                f_visc += (mass * viscosity_laplacian(dist, h) / rhoj) * (v[j] - vi)
                if sigma > 0.0:
                    normal += (mass / rhoj) * poly6_grad(r, r2, h)
                    curvature_sum += (mass / rhoj) * poly6_laplacian(r2, h)
    if has_static:
        qb = wp.hash_grid_query(static_grid, xi, h)
        b = int(0)
        while wp.hash_grid_query_next(qb, b):
            r = xi - xb[b]
            f_wall += boundary_pair_force(r, wp.length(r), rhoi, p_i, vi, psi[b], friction[b], mass, mu, h,
                                          grad_correction, contact_range, contact_k, contact_c)
    f = grad_correction * f_pressure + mu * f_visc
    if sigma > 0.0:
        n_len = wp.length(normal)
        if n_len > surface_threshold:
            f -= (sigma * curvature_sum / n_len) * normal
    a_out[i] = f / rhoi + f_wall / mass + gravity


@wp.kernel
def integrate_particles(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), a: wp.array(dtype=wp.vec3),
                        rho: wp.array(dtype=float), isolated_density: float,
                        dt: float, integrator: int, speed_limit: float,
                        max_speed: wp.array(dtype=float),
                        max_accel: wp.array(dtype=float), bad_count: wp.array(dtype=int),
                        runaway: wp.array(dtype=int)):
    i = wp.tid()
    ai = a[i]
    v_old = v[i]
    v_new = v_old + ai * dt
    if integrator == INTEGRATOR_SYMPLECTIC:
        x[i] = x[i] + v_new * dt
    else:
        x[i] = x[i] + v_old * dt
    v[i] = v_new
    speed = wp.length(v_new)
    accel = wp.length(ai)
    finite = wp.isfinite(speed) and wp.isfinite(x[i][0] + x[i][1] + x[i][2])
    # a particle with nothing in its kernel, fluid or wall (a splash drop in free fall), feels
    # gravity alone and moves exactly: it can neither limit dt nor diverge, however long it falls;
    # non-finite values always count
    if rho[i] > isolated_density or not finite:
        # max is order-independent, so these atomics keep runs reproducible
        wp.atomic_max(max_speed, 0, speed)
        wp.atomic_max(max_accel, 0, accel)
        if not finite or speed > speed_limit:
            runaway[i] = 1
            wp.atomic_add(bad_count, 0, 1)


@wp.kernel
def particle_energy(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), mass: float, gravity: wp.vec3,
                    reference: wp.vec3, out: wp.array(dtype=float)):
    """Kinetic plus potential energy [J] of each particle, potential measured from ``reference``."""
    i = wp.tid()
    vi = v[i]
    out[i] = mass * (0.5 * wp.dot(vi, vi) - wp.dot(gravity, x[i] - reference))


class FluidSolver:
    """Weakly compressible SPH substep on one model (Tait or Müller EOS).

    Monitors, per frame (:meth:`reset_monitors`): ``max_speed`` and ``max_accel`` over particles
    with neighbours (the CFL limits), ``bad_count``
    (particle-substeps non-finite or above the speed limit) and ``runaway`` (per particle: 1 if it
    ever was, so a failure can name the particles and where they are).
    """

    def __init__(self, model: Model):
        self.model = model
        self.fluid_hash = SpatialHash(model.h, model.device)
        cfg = model.config
        self.integrator = INTEGRATOR_SYMPLECTIC if cfg.integrator == "symplectic_euler" else INTEGRATOR_EXPLICIT
        self.contact_range = WALL_CONTACT_RANGE * cfg.spacing
        self.set_sound_speed(model.sound_speed)
        self.speed_limit = float("inf")  # [m/s] set per frame by the World
        # the density of a particle alone (its own kernel only), with a margin for float rounding
        self.isolated_density = 1.001 * model.density_scale * model.particle_mass * SPIKY_FACTOR / model.h**3
        self.boundary = BoundarySet.from_model(model)  # World swaps it when static bodies change
        with wp.ScopedDevice(model.device):
            self.max_speed = wp.zeros(1, dtype=float)
            self.max_accel = wp.zeros(1, dtype=float)
            self.bad_count = wp.zeros(1, dtype=int)
            self.runaway = wp.zeros(0, dtype=int)
            self._energy = wp.zeros(0, dtype=float)

    def set_sound_speed(self, sound_speed: float) -> None:
        """Use sound speed c [m/s]: the Tait stiffness and the wall contact gains follow it (the
        Müller EOS keeps the user's k)."""
        m = self.model
        self.sound_speed = float(sound_speed)
        self.stiffness = tait_stiffness(m.config, self.sound_speed) if m.eos == EOS_TAIT else m.config.mueller_stiffness
        self.contact_k, self.contact_c = wall_contact_gains(self.sound_speed, m.h)

    def reset_monitors(self) -> None:
        self.max_speed.zero_()
        self.max_accel.zero_()
        self.bad_count.zero_()
        self.runaway.zero_()

    def mechanical_energy(self, state: State) -> float:
        """Kinetic plus potential energy [J] of the fluid, potential from the scene's lowest point."""
        m, n = self.model, state.count
        if n == 0:
            return 0.0
        if self._energy.shape[0] != n:
            self._energy = wp.zeros(n, dtype=float, device=m.device)
        reference = wp.vec3(*(m.lowest_height * m.up))
        wp.launch(particle_energy, n, [state.x, state.v, m.particle_mass, m.gravity, reference, self._energy],
                  device=m.device)
        return float(wp.utils.array_sum(self._energy))

    def frame_info(self) -> dict:
        """Solver figures for the World's frame info (WCSPH has none; DFSPH reports its iterations)."""
        return {}

    def runaway_particles(self) -> np.ndarray:
        """Indices of the particles flagged non-finite or too fast since :meth:`reset_monitors`."""
        return np.flatnonzero(self.runaway.numpy())

    def evaluate(self, state: State, hooks=None) -> None:
        """Hash, density, pressure and accelerations for the current positions.

        ``hooks`` (optional, e.g. the rigid-body solver) gets ``fluid_density(solver, state)``
        after the density pass and ``fluid_accel(solver, state)`` after the force pass, to add
        moving-boundary or DEM contributions.
        """
        m, n = self.model, state.count
        if n == 0:
            return
        cfg = m.config
        bnd = self.boundary
        self.fluid_hash.build(state.x)
        static_id = bnd.table.id if bnd.count else self.fluid_hash.id
        has_static = 1 if bnd.count else 0
        wp.launch(compute_density, n, [self.fluid_hash.id, state.x, static_id, bnd.positions,
                                       bnd.psi, has_static, m.particle_mass, m.h, m.density_scale, m.rest_density,
                                       m.eos, self.stiffness, cfg.tait_gamma, state.rho, state.p],
                  device=m.device)
        if hooks is not None:
            hooks.fluid_density(self, state)
        wp.launch(compute_forces, n, [self.fluid_hash.id, state.x, state.v, state.rho, state.p, static_id,
                                      bnd.positions, bnd.psi, bnd.friction, has_static,
                                      m.particle_mass, m.h, m.gradient_correction, cfg.viscosity, cfg.surface_tension,
                                      cfg.surface_threshold, self.contact_range, self.contact_k, self.contact_c,
                                      m.gravity, state.a], device=m.device)
        if hooks is not None:
            hooks.fluid_accel(self, state)

    def integrate(self, state: State, dt: float) -> None:
        """Advance the fluid by dt [s] with the accelerations of the last :meth:`evaluate`."""
        n = state.count
        if n == 0:
            return
        if self.runaway.shape[0] != n:
            self.runaway = wp.zeros(n, dtype=int, device=self.model.device)
        wp.launch(integrate_particles, n, [state.x, state.v, state.a, state.rho, self.isolated_density, dt,
                                           self.integrator, self.speed_limit, self.max_speed,
                                           self.max_accel, self.bad_count, self.runaway],
                  device=self.model.device)
        bnd, m = self.boundary, self.model
        if bnd.count:
            wp.launch(enforce_walls, n, [bnd.table.id, bnd.positions, bnd.sample_solid, bnd.solid_center,
                                         bnd.solid_axes, bnd.solid_half, WALL_MARGIN * m.config.spacing, m.h,
                                         state.x, state.v],
                      device=m.device)

    def substep(self, state: State, dt: float) -> None:
        if state.count == 0:
            return
        self.evaluate(state)
        self.integrate(state, dt)
