"""The broad phase's body boxes (sim/rigid/boxes.py): the numba loop gives the numpy arithmetic's
bits, and each box is the tight AABB of its oriented box's corners."""

import itertools

import numpy as np

from hetfluid_ros.sim.rigid.bodies import _matvec, quat_to_matrix_np
from hetfluid_ros.sim.rigid.boxes import oriented_boxes


def _bodies(n, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    return rng.normal(size=(n, 3)) * 10.0, q, rng.normal(size=(n, 3)) * 0.1, rng.random((n, 3)) * 0.2


def _numpy_boxes(x, q, center, half, order):
    r = quat_to_matrix_np(q)
    p = [np.abs(r[:, :, j]) * half[:, None, j] for j in range(3)]
    h = (p[0] + p[2]) + p[1] if order == "(0+2)+1" else (p[0] + p[1]) + p[2]
    c = x + _matvec(r, center)
    return c - h, c + h


def test_boxes_equal_the_numpy_arithmetic_bit_for_bit():
    x, q, center, half = _bodies(5000)
    lo, hi = oriented_boxes(x, q, center, half)
    ref_lo, ref_hi = _numpy_boxes(x, q, center, half, "(0+2)+1")
    assert np.array_equal(lo.view(np.uint64), ref_lo.view(np.uint64))
    assert np.array_equal(hi.view(np.uint64), ref_hi.view(np.uint64))
    other_lo, _ = _numpy_boxes(x, q, center, half, "(0+1)+2")  # the test tells a summation order apart
    assert not np.array_equal(lo.view(np.uint64), other_lo.view(np.uint64))


def test_box_is_the_tight_aabb_of_the_turned_corners():
    x, q, center, half = _bodies(50, seed=1)
    lo, hi = oriented_boxes(x, q, center, half)
    r = quat_to_matrix_np(q)
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))
    corners = x[:, None, :] + np.einsum("nij,nkj->nki", r, center[:, None, :] + signs[None] * half[:, None, :])
    np.testing.assert_allclose(lo, corners.min(axis=1), atol=1e-12)
    np.testing.assert_allclose(hi, corners.max(axis=1), atol=1e-12)
