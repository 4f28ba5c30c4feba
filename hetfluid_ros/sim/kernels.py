"""Müller et al. 2003 smoothing kernels (3D), as Warp functions and NumPy twins for tests.

h is the support radius: every kernel is zero for r >= h. Constants are checked against
``reference/mueller2003_sph_parameters.md`` by ``tests/test_kernels.py`` (each W integrates to 1).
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


def lattice_poly6_sum(spacing: float, h: float) -> float:
    """Sum of W_poly6 over a full cubic lattice (self included): the density per unit mass there."""
    n = int(math.ceil(h / spacing))
    ax = np.arange(-n, n + 1) * spacing
    gx, gy, gz = np.meshgrid(ax, ax, ax, indexing="ij")
    return float(poly6_np(np.sqrt(gx**2 + gy**2 + gz**2), h).sum())


def lattice_spiky_moment(spacing: float, h: float) -> float:
    """-(1/3) sum_j V_j r_j . grad W_spiky(r_j) over a full lattice, V_j = 1/lattice_poly6_sum.

    It is 1 for the continuous kernel; on the dx lattice at h = 2 dx it is 0.947, so an
    uncorrected spiky pressure gradient is 5% weak and the hydrostatic pressure 5% high.
    """
    n = int(math.ceil(h / spacing))
    ax = np.arange(-n, n + 1) * spacing
    gx, gy, gz = np.meshgrid(ax, ax, ax, indexing="ij")
    r = np.sqrt(gx**2 + gy**2 + gz**2)
    r = r[(r > 0) & (r < h)]
    dw_dr = SPIKY_GRAD_FACTOR / h**6 * (h - r) ** 2
    return float(-(r * dw_dr).sum() / (3.0 * lattice_poly6_sum(spacing, h)))
