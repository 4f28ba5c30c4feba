"""Müller et al. 2003 smoothing kernels (3D), as Warp functions and NumPy twins for tests.

h is the support radius: every kernel is zero for r >= h. Constants are checked against
``reference/mueller2003_sph_parameters.md`` by ``tests/test_kernels.py`` (each W integrates to 1).

Density and pressure use one kernel, spiky, so that the pressure force is exactly minus the
gradient of the fluid's elastic energy: the scheme then conserves energy and a resting tank
cannot gain any. Müller's pair (poly6 density, spiky gradient) is not a gradient field, and
it pumped a resting tank at low viscosity until it spilled (measured, issue 7). Poly6 alone
(density and its own gradient) clumps particles into pairs, as its Fourier transform has negative
lobes; (1 - r/h)^3 is positive definite in 3-D (Askey 1973), so spiky has no pairing instability.
At h = 2 dx the spiky lattice sum is 1.23/dx^3, so densities carry :func:`density_scale`.
"""

import math

import numpy as np
import warp as wp

POLY6_FACTOR = 315.0 / (64.0 * math.pi)      # W_poly6 = POLY6_FACTOR / h^9 (h^2 - r^2)^3
POLY6_GRAD_FACTOR = -945.0 / (32.0 * math.pi)  # grad = POLY6_GRAD_FACTOR / h^9 (h^2-r^2)^2 r_vec
SPIKY_FACTOR = 15.0 / math.pi                 # W_spiky = SPIKY_FACTOR / h^6 (h - r)^3
SPIKY_GRAD_FACTOR = -45.0 / math.pi           # grad = SPIKY_GRAD_FACTOR / h^6 (h - r)^2 r_hat
VISC_LAPLACIAN_FACTOR = 45.0 / math.pi        # lap W_visc = VISC_LAPLACIAN_FACTOR / h^6 (h - r)


@wp.func
def poly6(r2: float, h: float):
    """W_poly6 from the squared distance r2 (cheap: no sqrt)."""
    h2 = h * h
    if r2 >= h2:
        return 0.0
    d = h2 - r2
    return wp.static(POLY6_FACTOR) / (h2 * h2 * h2 * h2 * h) * d * d * d


@wp.func
def poly6_grad(r: wp.vec3, r2: float, h: float):
    h2 = h * h
    if r2 >= h2:
        return wp.vec3(0.0)
    d = h2 - r2
    return (wp.static(POLY6_GRAD_FACTOR) / (h2 * h2 * h2 * h2 * h) * d * d) * r


@wp.func
def poly6_laplacian(r2: float, h: float):
    h2 = h * h
    if r2 >= h2:
        return 0.0
    return wp.static(POLY6_GRAD_FACTOR) / (h2 * h2 * h2 * h2 * h) * (h2 - r2) * (3.0 * h2 - 7.0 * r2)


@wp.func
def spiky(r2: float, h: float):
    """W_spiky from the squared distance r2: the density kernel (times :func:`density_scale`)."""
    if r2 >= h * h:
        return 0.0
    d = h - wp.sqrt(r2)
    h3 = h * h * h
    return wp.static(SPIKY_FACTOR) / (h3 * h3) * d * d * d


@wp.func
def spiky_grad(r: wp.vec3, dist: float, h: float):
    """Gradient of W_spiky with respect to x_i for r = x_i - x_j, dist = |r| > 0."""
    if dist >= h or dist <= 0.0:
        return wp.vec3(0.0)
    d = h - dist
    h3 = h * h * h
    return (wp.static(SPIKY_GRAD_FACTOR) / (h3 * h3) * d * d / dist) * r


@wp.func
def viscosity_laplacian(dist: float, h: float):
    if dist >= h:
        return 0.0
    h3 = h * h * h
    return wp.static(VISC_LAPLACIAN_FACTOR) / (h3 * h3) * (h - dist)


def poly6_np(r: np.ndarray, h: float) -> np.ndarray:
    r = np.asarray(r, dtype=np.float64)
    return np.where(r < h, POLY6_FACTOR / h**9 * (h * h - r * r) ** 3, 0.0)


def spiky_np(r: np.ndarray, h: float) -> np.ndarray:
    r = np.asarray(r, dtype=np.float64)
    return np.where(r < h, SPIKY_FACTOR / h**6 * (h - r) ** 3, 0.0)


def viscosity_np(r: np.ndarray, h: float) -> np.ndarray:
    r = np.asarray(r, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = 15.0 / (2.0 * math.pi * h**3) * (-(r**3) / (2 * h**3) + r**2 / h**2 + h / (2 * r) - 1.0)
    return np.where(r < h, w, 0.0)


def _lattice_offsets(spacing: float, h: float) -> np.ndarray:
    """Distances [m] from one site of a full cubic lattice to every site within h (self included)."""
    n = int(math.ceil(h / spacing))
    ax = np.arange(-n, n + 1) * spacing
    gx, gy, gz = np.meshgrid(ax, ax, ax, indexing="ij")
    r = np.sqrt(gx**2 + gy**2 + gz**2).ravel()
    return r[r < h]


def lattice_neighbor_count(spacing: float, h: float) -> int:
    """Sites of a full cubic lattice within h of one site, itself included (33 at h = 2 dx)."""
    return len(_lattice_offsets(spacing, h))


def lattice_poly6_sum(spacing: float, h: float) -> float:
    """Sum of W_poly6 over a full cubic lattice (self included) [1/m^3]."""
    return float(poly6_np(_lattice_offsets(spacing, h), h).sum())


def lattice_spiky_sum(spacing: float, h: float) -> float:
    """Sum of W_spiky over a full cubic lattice (self included) [1/m^3]; 1.23/dx^3 at h = 2 dx."""
    return float(spiky_np(_lattice_offsets(spacing, h), h).sum())


def density_scale(spacing: float, h: float) -> float:
    """Factor on sum_j m_j W_spiky so that a full lattice of particles of mass rho0 dx^3 reads rho0.

    The spiky kernel's cusp makes its lattice sum 23% above the integral at h = 2 dx; scaling
    the kernel (not the mass) keeps particle masses physical, so fluid weight and momentum are
    rho0 times the volume the fluid fills.
    """
    return 1.0 / (spacing**3 * lattice_spiky_sum(spacing, h))


def lattice_spiky_moment(spacing: float, h: float) -> float:
    """-(1/3) sum_j dx^3 r_j . grad W_spiky(r_j) over a full lattice (self excluded).

    It is 1 for the continuous kernel; on the dx lattice at h = 2 dx it is 0.956, so an
    uncorrected spiky pressure gradient is 4% weak and the hydrostatic pressure 4% high.
    """
    r = _lattice_offsets(spacing, h)
    r = r[r > 0]
    dw_dr = SPIKY_GRAD_FACTOR / h**6 * (h - r) ** 2
    return float(-(r * dw_dr).sum() * spacing**3 / 3.0)
