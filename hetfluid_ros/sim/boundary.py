"""Static boundary handling after Akinci et al. 2012: boundary volumes and fluid->wall forces."""

from __future__ import annotations

import warp as wp

from .hashing import SpatialHash
from .kernels import spiky, spiky_grad, viscosity_laplacian

# Pressure mirroring alone cannot hold an isolated (under-dense, so zero-pressure) particle: it
# would sink through the wall layers. A short-range spring-dashpot keeps it out. It acts only
# closer than WALL_CONTACT_RANGE * dx, i.e. never at rest spacing, so hydrostatics are unchanged.
WALL_CONTACT_RANGE = 0.9  # > sqrt(2)/2: blocks the gaps between samples of one wall layer
WALL_CONTACT_DAMPING = 0.5  # damping ratio of the contact spring


def wall_contact_gains(sound_speed: float, h: float) -> tuple[float, float]:
    """Stiffness [1/s^2] and damping [1/s] per unit mass, stable at the CFL substep (omega*dt ~ 0.3)."""
    omega = 0.7 * sound_speed / h
    return omega * omega, 2.0 * WALL_CONTACT_DAMPING * omega


@wp.func
def wall_contact_accel(r: wp.vec3, dist: float, v_rel: wp.vec3, contact_range: float,
                       stiffness: float, damping: float):
    """Acceleration of a fluid particle at offset r (from the wall sample) with relative velocity v_rel."""
    if dist >= contact_range or dist <= 0.0:
        return wp.vec3(0.0)
    n = r / dist
    vn = wp.dot(v_rel, n)
    return (stiffness * (contact_range - dist) - damping * vn) * n


@wp.func
def boundary_pair_force(r: wp.vec3, dist: float, rho_i: float, p_i: float, v_rel: wp.vec3, psi_b: float,
                        friction_b: float, mass: float, mu: float, h: float, grad_correction: float,
                        contact_range: float, contact_k: float, contact_c: float):
    """Force [N] on fluid particle i from boundary sample b (static or moving); r = x_i - x_b,
    v_rel = v_i - v_b. The sample receives exactly minus this.

    Pressure: Akinci 2012 eq. 10, -m psi_b p_i/rho_i^2 gradW (the "full mirror" 2 p_i/rho_i^2 of a
    frozen-fluid wall grows unstable next to walls; measured); viscosity scaled by the sample's
    friction; the short-range contact spring for isolated particles.
    """
    if dist >= h or dist <= 0.0:
        return wp.vec3(0.0)
    inv_r2 = 1.0 / (rho_i * rho_i)
    f = -(grad_correction * mass * psi_b * p_i * inv_r2) * spiky_grad(r, dist, h)
    f -= (mass * mu * friction_b * psi_b * inv_r2 * viscosity_laplacian(dist, h)) * v_rel
    f += mass * wall_contact_accel(r, dist, v_rel, contact_range, contact_k, contact_c)
    return f


@wp.kernel
def compute_akinci_psi(grid: wp.uint64, xb: wp.array(dtype=wp.vec3), rho0: float, h: float,
                       density_scale: float, psi: wp.array(dtype=float)):
    b = wp.tid()
    x = xb[b]
    delta = float(0.0)
    q = wp.hash_grid_query(grid, x, h)
    k = int(0)
    while wp.hash_grid_query_next(q, k):
        delta += spiky(wp.length_sq(x - xb[k]), h)
    psi[b] = rho0 / (density_scale * delta)  # delta > 0: the sample itself is always a neighbour


def akinci_psi(table: SpatialHash, positions: wp.array, rest_density: float, h: float,
               density_scale: float) -> wp.array:
    """psi_b = rho0 / sum_k W(x_b - x_k) over boundary neighbours (Akinci 2012, eq. 4-5), W the
    scaled density kernel."""
    psi = wp.zeros(positions.shape[0], dtype=float, device=positions.device)
    if positions.shape[0]:
        wp.launch(compute_akinci_psi, positions.shape[0], [table.id, positions, rest_density, h, density_scale, psi],
                  device=positions.device)
    return psi


@wp.kernel
def compute_boundary_forces(fluid_grid: wp.uint64, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                            rho: wp.array(dtype=float), p: wp.array(dtype=float),
                            xb: wp.array(dtype=wp.vec3), psi: wp.array(dtype=float),
                            friction: wp.array(dtype=float), mass: float, mu: float, h: float,
                            grad_correction: float, contact_range: float, contact_k: float, contact_c: float,
                            force: wp.array(dtype=wp.vec3)):
    """Force each boundary sample receives from the fluid: exactly minus what the fluid gets from it."""
    b = wp.tid()
    xb_ = xb[b]
    f = wp.vec3(0.0)
    q = wp.hash_grid_query(fluid_grid, xb_, h)
    i = int(0)
    while wp.hash_grid_query_next(q, i):
        r = x[i] - xb_
        f -= boundary_pair_force(r, wp.length(r), rho[i], p[i], v[i], psi[b], friction[b], mass, mu, h,
                                 grad_correction, contact_range, contact_k, contact_c)
    force[b] = f


WALL_MARGIN = 0.25  # [spacings] fluid never comes closer than this to a wall face (rest: 0.5)


@wp.kernel
def enforce_walls(static_grid: wp.uint64, xb: wp.array(dtype=wp.vec3), wall_point: wp.array(dtype=wp.vec3),
                  wall_normal: wp.array(dtype=wp.vec3), wall_thickness: wp.array(dtype=float),
                  margin: float, h: float, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3)):
    """Hard non-penetration: a particle closer than ``margin`` to the face of a wall sample within
    h is put back on the margin and loses its velocity into the wall (inelastic, frictionless).

    Pressure and the contact spring scale with the sound speed, so a soft EOS, an impact near
    Mach 0.5 or a heavy body could push fluid through a wall only h thick; this constraint holds
    at any speed (a particle moves < 0.4 h per substep). Only particles on the fluid side or less
    than half a wall thickness in are affected, so fluid spilled outside a tank is never pulled in.
    """
    i = wp.tid()
    xi = x[i]
    vi = v[i]
    q = wp.hash_grid_query(static_grid, xi, h)
    b = int(0)
    while wp.hash_grid_query_next(q, b):
        n = wall_normal[b]
        if wp.length_sq(n) > 0.0 and wp.length_sq(xi - xb[b]) < h * h:
            s = wp.dot(xi - wall_point[b], n)
            if s < margin and s > -0.5 * wall_thickness[b]:
                xi = xi + (margin - s) * n
                vn = wp.dot(vi, n)
                if vn < 0.0:
                    vi = vi - vn * n
    x[i] = xi
    v[i] = vi


class BoundarySet:
    """The static boundary samples the fluid sees, with their hash table (built once).

    positions: wp.array vec3 [m], shape (nb,); psi: boundary volumes as masses [kg], shape (nb,);
    friction: viscosity multiplier per sample, shape (nb,); table: static :class:`SpatialHash`;
    wall_point, wall_normal (vec3, (nb,)) and wall_thickness ((nb,) [m]): the face each sample
    belongs to for :func:`enforce_walls` (normal zero: no hard constraint, e.g. mesh samples).
    The model's own samples come first, so ``model.static_samples(name)`` slices stay valid.
    """

    def __init__(self, positions: wp.array, psi: wp.array, friction: wp.array, table: SpatialHash,
                 wall_point: wp.array, wall_normal: wp.array, wall_thickness: wp.array):
        self.positions, self.psi, self.friction, self.table = positions, psi, friction, table
        self.wall_point, self.wall_normal, self.wall_thickness = wall_point, wall_normal, wall_thickness

    @property
    def count(self) -> int:
        return self.positions.shape[0]

    @classmethod
    def from_model(cls, model) -> "BoundarySet":
        return cls(model.boundary_positions, model.boundary_psi, model.boundary_friction, model.static_hash,
                   model.wall_point, model.wall_normal, model.wall_thickness)

    @classmethod
    def extended(cls, model, points, psi, friction) -> "BoundarySet":
        """The model's samples plus extra lattice samples (numpy (k,3) [m], (k,), (k,)); rehashed.
        The extra samples (static bodies) have no hard wall constraint."""
        import numpy as np

        if len(points) == 0:
            return cls.from_model(model)
        device = model.device
        pos = np.concatenate([model.boundary_positions_host, np.asarray(points, np.float64)])
        psi_all = np.concatenate([model.boundary_psi.numpy(), np.asarray(psi, np.float32)])
        fr = np.concatenate([model.boundary_friction.numpy(), np.asarray(friction, np.float32)])
        none = np.zeros((len(points), 3), np.float32)
        with wp.ScopedDevice(device):
            positions = wp.array(pos.astype(np.float32), dtype=wp.vec3)
            table = SpatialHash(model.h, device)
            table.build(positions)
            return cls(positions, wp.array(psi_all.astype(np.float32), dtype=float),
                       wp.array(fr.astype(np.float32), dtype=float), table,
                       wp.array(np.concatenate([model.wall_point.numpy(), none]), dtype=wp.vec3),
                       wp.array(np.concatenate([model.wall_normal.numpy(), none]), dtype=wp.vec3),
                       wp.array(np.concatenate([model.wall_thickness.numpy(), none[:, 0]]), dtype=float))
