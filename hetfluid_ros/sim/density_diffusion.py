"""Continuity density with delta-SPH diffusion (Molteni & Colagrossi 2009, Antuono et al. 2010).

Selected by ``density_diffusion`` = delta > 0 (WCSPH only). The density is then a state variable
integrated in time instead of the kernel sum of the positions:

    d rho_i/dt = s sum_j m (v_i - v_j) . grad_i W_ij + s sum_b psi_b (v_i - v_b) . grad_i W_ib
                 + delta h c0 sum_j psi_ij . grad_i W_ij V_j,
    psi_ij = 2 (rho_j - rho_i) (x_j - x_i) / |x_j - x_i|^2 - (<grad rho>_i^L + <grad rho>_j^L),

with s the lattice density scale (the first two sums are exactly the time derivative of the
summation density, so without diffusion both agree wherever the kernel is full), V_j = m / rho_j,
c0 the current sound speed, and <grad rho>^L the renormalised density gradient
L_i sum_j (rho_j - rho_i) grad_i W_ij V_j, L_i = (sum_j grad_i W_ij (x) (x_j - x_i) V_j)^-1 (Antuono's
correction: psi_ij . grad W_ij vanishes for a linear density field, so the hydrostatic density
gradient is not diffused away). A particle whose kernel is not full (free surface, splash: kernel
sum below 97% of rho0) takes <grad rho>_i^L = 0, Molteni's form on its side of each pair.

The diffusion acts between fluid particles only (walls carry no density), like DualSPHysics' DDT
between fluid pairs, and not on particles that have a wall sample within h: the single-sided
wall pressure term (boundary.boundary_pair_force) holds a particle off the wall only while the
first fluid layer is denser than the next, and diffusing that step away drained it (a resting
column compacted toward its floor, 9% of its height in 1 s, measured at dx = 0.02 m). Lattice walls
with a pressure of their own (``wall_pressure: lattice``) would allow it, but letting it reach them
moved the H/15 impact figures both ways (docs/pressure.md), so those pairs stay out either way.

The diffusion damps the high-frequency density (so pressure) noise of weakly compressible SPH.
The continuity density also keeps free-surface particles at rest density: the kernel sum is short
of rho0 there, which the p >= 0 clamp hides and negative pressure would not.

A fresh state (scene load, a fluid box added, a body carving fluid) starts from the kernel sum,
raised to rho0 where it is short of it (free surfaces: a surface particle is at rest density).
"""

from __future__ import annotations

import warp as wp

from .kernels import spiky, spiky_grad
from .neighbors import NeighborRows, neighbor

SINGULAR_DET = 0.05  # det of the renormalisation matrix (identity in a full neighbourhood) below which it is singular
FULL_SUPPORT = 0.97  # kernel-sum density / rho0 above which a neighbourhood counts as full


@wp.kernel
def continuity_fields(fluid_grid: wp.uint64, x: wp.array(dtype=wp.vec3), rho: wp.array(dtype=float),
                      nbrs: NeighborRows, xb: wp.array(dtype=wp.vec3), psi: wp.array(dtype=float),
                      mass: float, h: float, density_scale: float, rho0: float,
                      kernel_rho: wp.array(dtype=float), grad_rho: wp.array(dtype=wp.vec3),
                      near_wall: wp.array(dtype=int)):
    """Per fluid particle: the kernel-sum density [kg/m^3] (who has neighbours, and the fresh-state
    start) and the renormalised density gradient [kg/m^4]."""
    tid = wp.tid()
    i = wp.hash_grid_point_id(fluid_grid, tid)
    xi = x[i]
    rhoi = rho[i]
    s = float(0.0)
    grad = wp.vec3(0.0)
    m = wp.mat33(0.0)
    nf = nbrs.fluid_count[tid]
    for k in range(nf):
        j = neighbor(nbrs, tid, k)
        r = xi - x[j]
        r2 = wp.length_sq(r)
        s += mass * spiky(r2, h)
        if j != i:
            g = spiky_grad(r, wp.sqrt(r2), h) * (mass / rho[j])
            grad += (rho[j] - rhoi) * g
            m += wp.outer(g, -r)
    wall = int(0)
    for k in range(nf, nbrs.total_count[tid]):
        b = neighbor(nbrs, tid, k)
        w = spiky(wp.length_sq(xi - xb[b]), h)
        s += psi[b] * w
        if w > 0.0:
            wall = 1
    kernel_rho[i] = density_scale * s
    near_wall[i] = wall
    # renormalise only a full neighbourhood: in a splash sheet or at a free surface L_i is near
    # singular, and an inverse that passes a determinant test there still amplifies the gradient
    # along the thin direction (an H/30 dam break blew up in a splash at t = 0.74 s, measured)
    if density_scale * s >= wp.static(FULL_SUPPORT) * rho0 and wp.abs(wp.determinant(m)) > wp.static(SINGULAR_DET):
        grad = wp.inverse(m) * grad
    else:
        grad = wp.vec3(0.0)
    grad_rho[i] = grad


@wp.kernel
def continuity_rate(fluid_grid: wp.uint64, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                    rho: wp.array(dtype=float), grad_rho: wp.array(dtype=wp.vec3), near_wall: wp.array(dtype=int),
                    nbrs: NeighborRows, xb: wp.array(dtype=wp.vec3), psi: wp.array(dtype=float),
                    mass: float, h: float, density_scale: float, diffusion: float,
                    drho: wp.array(dtype=float)):
    """Add d rho / dt [kg/m^3/s] of fluid and static walls to ``drho``; ``diffusion`` = delta h c0 [m^2/s].

    ``v``: the velocities of the coming position update (symplectic Euler: after this substep's
    acceleration); with the old ones the density lags the positions by half a step, which pumps the
    acoustic mode (a resting tank blew up within 0.1 s, measured)."""
    tid = wp.tid()
    i = wp.hash_grid_point_id(fluid_grid, tid)
    xi = x[i]
    vi = v[i]
    rhoi = rho[i]
    gi = grad_rho[i]
    flux = float(0.0)
    diff = float(0.0)
    nf = nbrs.fluid_count[tid]
    for k in range(nf):
        j = neighbor(nbrs, tid, k)
        if j != i:
            r = xi - x[j]
            r2 = wp.length_sq(r)
            if r2 > 0.0:
                g = spiky_grad(r, wp.sqrt(r2), h)
                flux += mass * wp.dot(vi - v[j], g)
                if near_wall[i] == 0 and near_wall[j] == 0:
                    psi_ij = (2.0 * (rho[j] - rhoi) / r2) * (-r) - (gi + grad_rho[j])
                    diff += (mass / rho[j]) * wp.dot(psi_ij, g)
    for k in range(nf, nbrs.total_count[tid]):
        b = neighbor(nbrs, tid, k)
        r = xi - xb[b]
        flux += psi[b] * wp.dot(vi, spiky_grad(r, wp.length(r), h))
    drho[i] = drho[i] + density_scale * flux + diffusion * diff


@wp.kernel
def add_sample_density_rate(fluid_grid: wp.uint64, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                            sample_grid: wp.uint64, sample_x: wp.array(dtype=wp.vec3),
                            sample_v: wp.array(dtype=wp.vec3), sample_psi: wp.array(dtype=float), h: float,
                            density_scale: float, drho: wp.array(dtype=float)):
    """Moving boundary samples (bodies) in d rho / dt: the continuity twin of coupling.add_sample_density."""
    tid = wp.tid()
    i = wp.hash_grid_point_id(fluid_grid, tid)
    xi = x[i]
    vi = v[i]
    flux = float(0.0)
    q = wp.hash_grid_query(sample_grid, xi, h)
    b = int(0)
    while wp.hash_grid_query_next(q, b):
        r = xi - sample_x[b]
        flux += sample_psi[b] * wp.dot(vi - sample_v[b], spiky_grad(r, wp.length(r), h))
    drho[i] = drho[i] + density_scale * flux


@wp.kernel
def start_density(kernel_rho: wp.array(dtype=float), rho0: float, rho: wp.array(dtype=float)):
    i = wp.tid()
    rho[i] = wp.max(kernel_rho[i], rho0)


@wp.kernel
def predict_velocity(v: wp.array(dtype=wp.vec3), a: wp.array(dtype=wp.vec3), dt: float,
                     out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    out[i] = v[i] + a[i] * dt


@wp.kernel
def integrate_density(rho: wp.array(dtype=float), drho: wp.array(dtype=float), dt: float, floor: float):
    """rho += d rho/dt dt, not below ``floor`` [kg/m^3] (rho0 while pressure is clamped at 0: below
    rho0 the EOS carries no pressure, so a density debt would let particles run into each other
    before they push back; an H/30 dam break blew up where its splash fell back, t = 0.74 s)."""
    i = wp.tid()
    rho[i] = wp.max(rho[i] + drho[i] * dt, floor)
