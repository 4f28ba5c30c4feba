"""DFSPH (pressure_solver: dfsph) at quick resolution: hydrostatics, dam break, energy, bodies."""

import numpy as np
import pytest

from hetfluid_ros.bench.validate import case_dam_break, count_escaped, hydrostatic_figures, run_column
from hetfluid_ros.sim.config import ConfigError, SolverConfig
from hetfluid_ros.sim.dfsph import DFSPHSolver
from hetfluid_ros.sim.model import ModelBuilder
from hetfluid_ros.sim.scenes import load_scene
from hetfluid_ros.sim.world import World

DFSPH = {"pressure_solver": "dfsph"}


@pytest.fixture(scope="module")
def dfsph_column():
    world, tank = run_column("cpu", quick=True, settle_time=0.4, progress=False, overrides=DFSPH)
    return world, tank, hydrostatic_figures(world, tank)


def test_dfsph_hydrostatic_density_pressure_floor_force(dfsph_column):
    world, tank, f = dfsph_column
    assert isinstance(world.solver, DFSPHSolver)
    assert f["density_error_mean"] <= 0.001  # target 0.1 %; WCSPH reads 0.6 % here
    assert f["pressure_error_mean"] < 0.05
    assert f["floor_force_error"] < 0.03
    assert count_escaped(world, tank) == 0


def test_dfsph_frame_info_reports_iterations_and_residuals(dfsph_column):
    world, _, _ = dfsph_column
    info = world.last_frame_info()
    assert info["pressure_solver"] == "dfsph"
    assert 0 <= info["dfsph_density_iterations"] <= world.solver.max_iterations
    assert info["dfsph_density_residual"] <= 1e-4  # 0.01 % of rho0, the default tolerance
    assert info["dfsph_divergence_residual"] <= 1e-3  # 0.1 %/s
    assert info["dfsph_density_unconverged"] == 0


def test_dfsph_one_cold_iteration_is_clearly_worse(dfsph_column):
    """Negative control: the solve, not the time step, holds the density."""
    _, _, good = dfsph_column
    world, tank = run_column("cpu", quick=True, settle_time=0.4, progress=False,
                             overrides={**DFSPH, "dfsph_max_iterations": 1, "dfsph_warm_start": 0.0})
    bad = hydrostatic_figures(world, tank)
    assert bad["density_error_mean"] > 3.0 * good["density_error_mean"]
    assert bad["density_error_mean"] > 0.001


@pytest.fixture(scope="module")
def dfsph_dam_break():
    import hetfluid_ros.sim.world as world_mod

    dts, orig = [], world_mod.World.step_frame

    def step_frame(self, frame_dt=None):
        stats = orig(self, frame_dt)
        dts.append((stats.dt, stats.substeps))
        return stats

    world_mod.World.step_frame = step_frame
    try:
        r = case_dam_break("cpu", quick=True, progress=False, overrides=DFSPH)
    finally:
        world_mod.World.step_frame = orig
    return r, dts


def test_dfsph_dam_break_front_matches_koshizuka_oka(dfsph_dam_break):
    r, _ = dfsph_dam_break
    assert r["front_rms_error_ko96"] < 0.15  # the WCSPH quick bound
    assert r["max_front_speed"] < 2.0  # Ritter bound
    assert r["fluid_escaped"] == 0
    front = np.array(r["front"])
    assert front[-1, 1] > 2.5 and np.all(np.diff(front[:, 1]) > -0.05)


def test_dfsph_time_step_is_several_wcsph_steps(dfsph_dam_break):
    _, dts = dfsph_dam_break
    substeps = sum(n for _, n in dts)
    mean_dt = sum(dt * n for dt, n in dts) / substeps
    a = 0.146
    wcsph = World(load_scene("dam_break", {"spacing": a / 12}).finalize("cpu"))
    # the WCSPH step at rest is its largest (c0 + v grows with the flow)
    assert mean_dt >= 2.5 * wcsph.stable_dt()


def _mechanical_energy(world: World) -> float:
    m = world.model
    x, v = world.positions().astype(np.float64), world.velocities().astype(np.float64)
    return float(m.particle_mass * (0.5 * (v * v).sum() + 9.81 * x[:, 2].sum()))


def test_dfsph_resting_tank_energy_never_grows_at_zero_viscosity():
    b = ModelBuilder(SolverConfig(spacing=0.02, viscosity=0.0, pressure_solver="dfsph"))
    b.add_fluid_box((0, 0, 0), (0.16, 0.16, 0.16))
    b.add_tank((0, 0, 0), (0.16, 0.16, 0.3))
    world = World(b.finalize("cpu"))
    e0 = _mechanical_energy(world)
    scale = world.model.particle_mass * 9.81 * world.model.fluid_count * 0.16  # m g H
    energies = []
    for _ in range(40):
        world.step_frame()
        energies.append(_mechanical_energy(world))
    e = (np.array([e0] + energies) - e0) / scale
    # never above any earlier value: settling off the lattice releases energy, none comes back
    regain = e[1:] - np.minimum.accumulate(e)[:-1]
    assert regain.max() < 2e-4, regain.max()
    assert e.min() < -1e-4  # it did settle (a test that could fail), and the energy went down


def test_dfsph_floating_box_draft():
    from hetfluid_ros.bench.validate_rigid import floating_draft

    # the fast settings (dt up to half a frame) keep the test short; the default tolerances give
    # the same draft (4.5 % at dx = 0.02 m, 1.2 s; WCSPH 2.5 %)
    fast = {**DFSPH, "max_dt": 0.01, "dfsph_cfl": 0.8, "dfsph_density_tolerance": 0.1,
            "dfsph_divergence_tolerance": 10.0}
    r = floating_draft("cpu", True, "boundary", duration=1.2, overrides=fast)
    assert r["draft_error"] < 0.05, r
    assert r["max_tilt_deg"] < 10.0


def test_dfsph_momentum_is_conserved_with_bodies():
    from hetfluid_ros.bench.validate_rigid import case_momentum

    r = case_momentum("cpu", True, overrides=DFSPH)
    assert r["max_active_bodies"] >= 1 and max(r["body_speed_change"]) > 0.0
    assert r["momentum_drift"] < 1e-5, r["momentum_drift"]


def test_dfsph_is_reproducible():
    def run():
        scene = load_scene("dam_break", {"spacing": 0.146 / 8, **DFSPH})
        w = World(scene.finalize("cpu"))
        for _ in range(3):
            w.step_frame()
        return w.positions(), w.last_frame_info()

    (x1, i1), (x2, i2) = run(), run()
    assert np.array_equal(x1, x2)
    assert i1["dfsph_density_iterations"] == i2["dfsph_density_iterations"]


def test_pressure_solver_is_validated():
    with pytest.raises(ConfigError, match="pressure_solver"):
        SolverConfig.from_mapping({"pressure_solver": "pcisph"})
    with pytest.raises(ValueError, match="surface_tension"):
        b = ModelBuilder(SolverConfig(pressure_solver="dfsph", surface_tension=0.1))
        b.add_fluid_box((0, 0, 0), (0.1, 0.1, 0.1))
        World(b.finalize("cpu"))


def test_validate_cli_passes_set_to_cases():
    from hetfluid_ros.bench.cli import _parse_set, _takes_overrides
    from hetfluid_ros.bench.validate import CASES

    assert _parse_set(["pressure_solver=dfsph", "dfsph_max_iterations=50"]) == \
        {"pressure_solver": "dfsph", "dfsph_max_iterations": 50}
    with pytest.raises(ValueError, match="pressure_solver"):
        _parse_set(["pressure_solver=sph"])
    assert all(_takes_overrides(c) for c in CASES.values())


def test_hetfluid_sim_json_reports_dfsph_iterations(tmp_path):
    import json

    from hetfluid_ros.cli.sim import main

    out = tmp_path / "run.json"
    assert main(["--scene", "dam_break", "--set", "pressure_solver=dfsph", "--set", "spacing=0.0243",
                 "--steps", "2", "--quiet", "--json", str(out)]) == 0
    summary = json.loads(out.read_text())
    assert summary["pressure_solver"] == "dfsph"
    assert summary["dfsph_density_iterations_per_substep"] >= 0.0
    assert summary["dfsph_density_residual"] <= 1e-4
