"""Time-varying fluid arrays (Newton's State): one instance per buffer, allocated once."""

from __future__ import annotations

import numpy as np
import warp as wp


class State:
    """Fluid particle state on one device.

    Attributes:
        x: positions [m], shape (n,), dtype vec3
        v: velocities [m/s], shape (n,), dtype vec3
        a: accelerations of the last force evaluation [m/s^2], shape (n,), dtype vec3
        rho: densities [kg/m^3], shape (n,), dtype float32
        p: pressures [Pa], shape (n,), dtype float32
    """

    def __init__(self, count: int, device):
        with wp.ScopedDevice(device):
            self.x = wp.zeros(count, dtype=wp.vec3)
            self.v = wp.zeros(count, dtype=wp.vec3)
            self.a = wp.zeros(count, dtype=wp.vec3)
            self.rho = wp.zeros(count, dtype=float)
            self.p = wp.zeros(count, dtype=float)

    @classmethod
    def from_numpy(cls, positions: np.ndarray, velocities: np.ndarray, device) -> "State":
        s = cls(len(positions), device)
        if len(positions):
            s.x.assign(np.asarray(positions, np.float32))
            s.v.assign(np.asarray(velocities, np.float32))
        return s

    @property
    def count(self) -> int:
        return self.x.shape[0]

    def copy_from(self, other: "State") -> None:
        for name in ("x", "v", "a", "rho", "p"):
            wp.copy(getattr(self, name), getattr(other, name))
