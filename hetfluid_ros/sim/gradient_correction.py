"""Per-particle kernel gradient correction (Bonet & Lok 1999) for the WCSPH pressure force.

The spiky gradient is exact for a linear pressure field only where sum_j V_j grad W_ij (x) (x_j - x_i)
is the identity. A constant factor (``Model.gradient_correction``, 1/0.956) makes it so on the
cubic lattice particles start on, but a resting fluid does not stay cubic: the hydrostatic column
relaxes into a lattice whose columns are staggered by half a spacing (moment 0.930 instead of
0.956, so its pressure read 2.8% high), and a soft Mueller column compressed 40% along z has a
moment of 1.12 (its ln-density slope read 15% shallow; measured, issue 8). Here every particle
inverts its own moment matrix M_i = sum_j V_j (-dW/dr / r) r_ij r_ij^T (fluid and static wall
samples, V = m/rho resp. psi/rho0); fluid pairs use (L_i + L_j)/2 with L = M^-1, so the pair
force stays equal and opposite. Where the kernel is not full (Shepard sum below SHEPARD_FULL: the
free surface, next to moving bodies) L blends back to the lattice factor, reached at SHEPARD_NONE,
because an inverted moment of half a neighbourhood would amplify surface noise. Wall samples keep
the lattice factor: with L_i their horizontal push gained vertical components, and the side walls
of a resting column carried 4.5% of its weight.

Selected by ``gradient_correction: particle``. It fixes the soft Mueller column (slope error 15%
-> 2.7%, quick CPU) but not the Tait column, whose layer pressures read 7.5% high with it
(2.2% with the lattice factor), highest near the surface; and the pair force is no longer the
gradient of an energy. So the lattice factor stays the default.
"""

from __future__ import annotations

import warp as wp

from .kernels import SPIKY_GRAD_FACTOR, spiky
from .neighbors import NeighborRows, neighbor

SHEPARD_FULL = 0.97  # kernel fill (sum_j V_j W_ij) from which the particle's own moment is used
SHEPARD_NONE = 0.90  # ... and below which the lattice factor alone is


@wp.func
def moment_weight(dist: float, h: float):
    """-dW_spiky/dr / r [1/m^5]: the moment matrix accumulates V * this * r r^T."""
    d = h - dist
    h3 = h * h * h
    return -wp.static(SPIKY_GRAD_FACTOR) / (h3 * h3) * d * d / dist


@wp.kernel
def compute_gradient_correction(fluid_grid: wp.uint64, x: wp.array(dtype=wp.vec3), rho: wp.array(dtype=float),
                                nbrs: NeighborRows, xb: wp.array(dtype=wp.vec3), psi: wp.array(dtype=float),
                                mass: float, h: float, rho0: float, density_scale: float,
                                lattice_factor: float, out: wp.array(dtype=wp.mat33)):
    tid = wp.tid()
    i = wp.hash_grid_point_id(fluid_grid, tid)
    xi = x[i]
    moment = wp.mat33(0.0)
    fill = mass / rho[i] * spiky(0.0, h)
    nf = nbrs.fluid_count[tid]
    for k in range(nf):
        j = neighbor(nbrs, tid, k)
        if j != i:
            r = xi - x[j]
            dist = wp.length(r)
            if dist < h and dist > 0.0:
                vol = mass / rho[j]
                moment += (vol * moment_weight(dist, h)) * wp.outer(r, r)
                fill += vol * spiky(dist * dist, h)
    for k in range(nf, nbrs.total_count[tid]):
        b = neighbor(nbrs, tid, k)
        r = xi - xb[b]
        dist = wp.length(r)
        if dist < h and dist > 0.0:
            vol = psi[b] / rho0
            moment += (vol * moment_weight(dist, h)) * wp.outer(r, r)
            fill += vol * spiky(dist * dist, h)
    fill *= density_scale
    w = wp.clamp((fill - wp.static(SHEPARD_NONE)) / wp.static(SHEPARD_FULL - SHEPARD_NONE), 0.0, 1.0)
    lattice = lattice_factor * wp.identity(n=3, dtype=float)
    if w > 0.0 and wp.determinant(moment) > 0.1 / (lattice_factor * lattice_factor * lattice_factor):
        out[i] = w * wp.inverse(moment) + (1.0 - w) * lattice
    else:
        out[i] = lattice


def gradient_corrections(solver, state, out: wp.array) -> None:
    """Fill ``out`` ((n,) mat33) with every fluid particle's correction L_i (after the density pass)."""
    m, bnd = solver.model, solver.boundary
    wp.launch(compute_gradient_correction, state.count,
              [solver.fluid_hash.id, state.x, state.rho, solver.neighbors.rows, bnd.positions, bnd.psi, m.particle_mass,
               m.h, m.rest_density, m.density_scale, m.gradient_correction, out], device=m.device)
