"""SPH kernel normalisation and derivative consistency (the SPlisHSPlasH KernelTests habit)."""

import math

import numpy as np
import pytest

from hetfluid_ros.sim.kernels import (density_scale, lattice_poly6_sum, lattice_spiky_moment, lattice_spiky_sum, poly6_np, spiky_np,
                                      viscosity_np, SPIKY_GRAD_FACTOR, VISC_LAPLACIAN_FACTOR)


def _radial_integral(w, h, n=200_000):
    r = (np.arange(n) + 0.5) * h / n
    return float(np.sum(4 * math.pi * r * r * w(r, h)) * h / n)


@pytest.mark.parametrize("kernel", [poly6_np, spiky_np, viscosity_np])
@pytest.mark.parametrize("h", [0.01, 0.05, 1.0])
def test_kernels_integrate_to_one(kernel, h):
    assert _radial_integral(kernel, h) == pytest.approx(1.0, rel=2e-4)


def test_kernels_vanish_at_and_beyond_support():
    h = 0.1
    for kernel in (poly6_np, spiky_np, viscosity_np):
        assert kernel(np.array([h, 1.5 * h]), h).tolist() == [0.0, 0.0]


def test_spiky_gradient_constant_matches_derivative():
    h, r, eps = 0.1, 0.04, 1e-7
    numeric = (spiky_np(r + eps, h) - spiky_np(r - eps, h)) / (2 * eps)
    assert SPIKY_GRAD_FACTOR / h**6 * (h - r) ** 2 == pytest.approx(float(numeric), rel=1e-5)


def test_viscosity_laplacian_constant_matches_kernel():
    h, r, eps = 0.1, 0.05, 1e-5
    f = lambda s: viscosity_np(s, h)  # noqa: E731
    # radial Laplacian: W'' + 2 W' / r
    d1 = (f(r + eps) - f(r - eps)) / (2 * eps)
    d2 = (f(r + eps) - 2 * f(r) + f(r - eps)) / eps**2
    assert VISC_LAPLACIAN_FACTOR / h**6 * (h - r) == pytest.approx(float(d2 + 2 * d1 / r), rel=1e-3)


def test_lattice_sums_approach_continuum_for_wide_kernels():
    # the lattice density and gradient moment tend to 1/dx^3 and 1 as h/dx grows
    assert lattice_poly6_sum(1.0, 4.0) == pytest.approx(1.0, rel=2e-3)
    assert lattice_spiky_moment(1.0, 4.0) == pytest.approx(1.0, rel=2e-2)
    assert lattice_spiky_moment(1.0, 2.0) == pytest.approx(0.956, abs=2e-3)
    assert lattice_spiky_sum(1.0, 4.0) == pytest.approx(1.0, rel=2e-2)
    assert density_scale(1.0, 2.0) == pytest.approx(1.0 / lattice_spiky_sum(1.0, 2.0))
