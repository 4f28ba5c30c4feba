"""Lattice walls with a pressure of their own (wall_pressure: lattice, sim/boundary.py): the floor
supports the first fluid layer by pressure, at its rest height, and the wall load is the fluid's
weight; Akinci's single term (the default 'none') lets the layer sink onto the hard wall margin at
twice its hydrostatic pressure, and the margin holds part of the weight where no wall load shows
it (negative control)."""

import numpy as np
import pytest

from hetfluid_ros.bench.surface import half_density_level
from hetfluid_ros.bench.validate import vertical_loads
from hetfluid_ros.sim.boundary import WALL_MARGIN
from hetfluid_ros.sim.scenes import load_scene
from hetfluid_ros.sim.world import World

DX = 0.02  # 5 x 5 x 10 particles: ~2 s CPU per column
SETTLE, AVERAGE = 0.6, 0.2  # [s]


def floor_layer(wall_pressure: str) -> tuple[float, float, float]:
    """(mean height of the first fluid layer above the floor [spacings], its mean pressure over the
    exact rho0 g d at its depth, the vertical load on all wall samples over the fluid's weight),
    averaged over the last AVERAGE s of SETTLE s."""
    scene = load_scene("hydrostatic", {"spacing": DX, "wall_pressure": wall_pressure})
    world = World(scene.finalize("cpu"))
    m = world.model
    weight = world.state.count * m.particle_mass * 9.81
    heights, ratios, loads = [], [], []
    while world.time < SETTLE:
        world.step_frame()
        if world.time > SETTLE - AVERAGE:
            x = world.positions().astype(np.float64)
            first = x[:, 2] < DX
            surface = half_density_level(x, DX, m.h, m.particle_mass, m.rest_density)
            depth = surface - x[first, 2].mean()
            heights.append(x[first, 2].mean() / DX)
            ratios.append(world.pressures()[first].mean() / (m.rest_density * 9.81 * depth))
            loads.append(vertical_loads(world, scene.static[0])[1] / weight)
    return float(np.mean(heights)), float(np.mean(ratios)), float(np.mean(loads))


@pytest.mark.parametrize("wall_pressure", ["lattice", "none"])
def test_the_floor_holds_the_first_layer_by_pressure_only_with_wall_pressure(wall_pressure):
    height, ratio, load = floor_layer(wall_pressure)
    if wall_pressure == "lattice":  # measured (CPU): 0.48 dx, 1.004, 0.994
        assert height > 0.4  # rest: 0.5 spacing above the floor face
        assert ratio == pytest.approx(1.0, abs=0.1)
        assert load == pytest.approx(1.0, abs=0.015)
    else:  # negative control, Akinci's single term; measured: 0.29 dx, 2.09, 0.958
        assert height < WALL_MARGIN + 0.05  # on the hard margin
        assert ratio > 1.5
        assert load < 0.975
