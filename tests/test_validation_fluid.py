"""Fluid physics at --quick resolution: hydrostatics and the Koshizuka & Oka dam break."""

import numpy as np
import pytest

from hetfluid_ros.bench.validate import (case_dam_break, count_escaped, hydrostatic_figures,
                                         load_front_data, run_column)


@pytest.fixture(scope="module")
def tait_column():
    return run_column("cpu", quick=True, eos="tait", progress=False)


def test_hydrostatic_tait_density_floor_force_pressure(tait_column):
    world, tank = tait_column
    f = hydrostatic_figures(world, tank)
    assert f["density_error_mean"] < 0.01
    assert f["floor_force_error"] < 0.03  # 2% at the default resolution; coarser here
    assert f["pressure_error"] < 0.08  # 5% at the default resolution
    assert count_escaped(world, tank) == 0


def test_hydrostatic_column_is_at_rest(tait_column):
    world, _ = tait_column
    assert np.linalg.norm(world.velocities(), axis=1).max() < 0.1


@pytest.fixture(scope="module")
def dam_break_quick():
    return case_dam_break("cpu", quick=True, progress=False)


def test_dam_break_front_matches_koshizuka_oka(dam_break_quick):
    r = dam_break_quick
    assert r["front_rms_error_ko96"] < 0.15
    assert r["max_front_speed"] < 2.0  # Ritter bound
    assert r["fluid_escaped"] == 0


def test_dam_break_front_advances_monotonically(dam_break_quick):
    front = np.array(dam_break_quick["front"])
    assert front[-1, 0] >= 3.0
    assert front[-1, 1] > 2.5  # the surge has run well past the column
    assert np.all(np.diff(front[:, 1]) > -0.05)


def test_experimental_data_is_read():
    ko = load_front_data("KO96_exp")
    assert ko.shape[1] == 2 and ko[0, 1] == 1.0 and len(ko) >= 8


def test_isolated_fast_particle_flies_ballistically_without_divergence():
    """A drop with nothing in its kernel is exact free flight: no runaway, no dt collapse."""
    from hetfluid_ros.sim.config import SolverConfig
    from hetfluid_ros.sim.model import ModelBuilder
    from hetfluid_ros.sim.world import World

    b = ModelBuilder(SolverConfig(spacing=0.02, viscosity=0.5))
    b.add_fluid_box((0, 0, 0), (0.1, 0.1, 0.06))
    b.add_tank((0, 0, 0), (0.1, 0.1, 0.2))
    b.add_fluid_box((5.0, 5.0, 0.3), (5.02, 5.02, 0.32))  # one lone particle
    world = World(b.finalize("cpu"))
    lone = int(np.argmax(world.positions()[:, 0]))
    v = world.velocities()
    v[lone] = (0.0, 0.0, -60.0)  # a splash drop, faster than sound: it must not set dt
    world.state.v.assign(v)
    assert world.sound_speed < 60.0
    z0 = float(world.positions()[lone, 2])
    for _ in range(3):
        stats = world.step_frame()
        assert stats.retries == 0
        assert stats.dt > 1e-4  # the lone particle's 60 m/s does not enter the CFL limit
    lone = int(np.argmax(world.positions()[:, 0]))
    t = world.time
    assert world.positions()[lone, 2] == pytest.approx(z0 - 60.0 * t - 0.5 * 9.81 * t * t, abs=2e-3)
