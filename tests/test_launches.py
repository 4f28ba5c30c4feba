"""Replayed launches compute what plain launches compute, picking up changed arguments."""

import numpy as np
import warp as wp

from hetfluid_ros.sim.launches import LaunchCache


@wp.kernel
def axpy(a: float, x: wp.array(dtype=float), k: int, y: wp.array(dtype=float)):
    i = wp.tid()
    y[i] = y[i] + a * x[i] + float(k)


def test_replays_pick_up_changed_scalars_and_arrays():
    cache = LaunchCache("cpu")
    x = wp.array(np.arange(4, dtype=np.float32), device="cpu")
    y1, y2 = wp.zeros(4, device="cpu"), wp.zeros(4, device="cpu")
    cache.launch("axpy", axpy, 4, [2.0, x, 1, y1])
    cache.launch("axpy", axpy, 4, [2.0, x, 1, y1])  # replay, nothing changed
    np.testing.assert_array_equal(y1.numpy(), 2 * (2 * np.arange(4) + 1))
    cache.launch("axpy", axpy, 4, [-1.0, x, 3, y2])  # new scalars and output array
    np.testing.assert_array_equal(y2.numpy(), -np.arange(4) + 3)
    np.testing.assert_array_equal(y1.numpy(), 2 * (2 * np.arange(4) + 1))  # the old output is left alone
    cache.launch("axpy", axpy, 2, [1.0, x, 0, y2])  # another dim: recorded afresh
    np.testing.assert_array_equal(y2.numpy(), [3.0, 3.0, 1.0, 0.0])
