"""delta-SPH (density_diffusion > 0): continuity density, diffusion, negative pressure option."""

import numpy as np
import pytest

from hetfluid_ros.sim.scenes import SceneError, parse_scene
from hetfluid_ros.sim.world import World

DX = 0.02


def column(**params):
    return parse_scene({"parameters": {"spacing": DX, "viscosity": 3.0, **params},
                        "fluid": [{"box": {"lo": [0, 0, 0], "hi": [0.12, 0.12, 0.2]}}],
                        "static": [{"tank": {"lo": [0, 0, 0], "hi": [0.12, 0.12, 0.3]}}],
                        "probes": [{"pressure": {"name": "floor", "position": [0.06, 0.06, 0.0]}},
                                   {"height": {"name": "surface", "x": 0.06, "y": 0.06}}]})


def test_continuity_density_starts_from_the_kernel_sum_at_least_rho0():
    world = World(column(density_diffusion=0.1).finalize("cpu"))
    world.refresh_fields()
    rho, kernel = world.densities(), world.solver.kernel_rho.numpy()
    assert kernel.min() < 0.95 * 1000.0  # the kernel sum is short of rho0 at the free surface ...
    np.testing.assert_allclose(rho, np.maximum(kernel, 1000.0), rtol=1e-6)  # ... the state density is not
    assert np.abs(world.pressures()).max() < 0.1  # [Pa]  # a lattice at rest density: p = 0


def floor_series(**params):
    world = World(column(**params).finalize("cpu"))
    out = []
    for _ in range(24):  # 0.4 s
        world.step_frame()
        out.append(world.probe_readings()["floor"])
    return np.array(out), world


def test_density_diffusion_damps_the_start_up_ringing():
    """A column released from the lattice rings (acoustic and sloshing modes) for ~0.5 s; delta-SPH
    halves the floor load's ringing (measured at 8 x 8 x 10 particles: 172 against 379 Pa std over 0.2-0.5 s).
    Negative control: the same column with density_diffusion 0."""
    smooth, world = floor_series(density_diffusion=0.1)
    ringing, _ = floor_series()
    expected = 1000.0 * 9.81 * world.probe_readings()["surface"]
    late = slice(9, 24)  # 0.15 .. 0.4 s
    assert np.std(ringing[late]) > 1.6 * np.std(smooth[late])
    assert np.mean(smooth[late]) == pytest.approx(expected, rel=0.1)


def test_negative_pressure_allow_needs_continuity_density():
    with pytest.raises(ValueError, match="needs density_diffusion > 0"):
        World(column(negative_pressure="allow").finalize("cpu"))
    with pytest.raises(SceneError, match="negative_pressure"):
        column(negative_pressure="sometimes")
