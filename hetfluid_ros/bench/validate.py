"""Validation cases of the fluid engine against analytic results and measurements.

Each case returns a dict of figures (errors are fractions). ``quick`` is a coarse resolution
meant for CI; the default resolution is the one the acceptance figures refer to.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from ..sim.scenes import load_scene
from ..sim.world import World
from .progress import Progress
from .validate_impact import case_impact_pressure

G = 9.81
DAM_A = 0.146  # Koshizuka & Oka column width [m]
# Koshizuka & Oka 1996 and Martin & Moyce 1952 surge fronts, shipped with the package (sources in
# the file's header) so validation runs wherever the package is installed
FRONT_DATA = Path(__file__).resolve().parent / "data" / "dam_break_surge_front.csv"


# -- hydrostatic ---------------------------------------------------------------------------------
def run_column(device: str, quick: bool, eos: str = "tait", settle_time: float | None = None,
               progress: bool = True, overrides: dict | None = None) -> tuple[World, dict]:
    """Settle the hydrostatic column and return the world plus the geometry used to measure it
    (``overrides``: extra scene parameters, e.g. ``{"pressure_solver": "dfsph"}``)."""
    base = {"spacing": 0.01 if quick else 0.00667, "eos": eos}
    if eos == "mueller":
        base["mueller_stiffness"] = 100.0  # softer k leaks through the walls (measured)
    overrides = {**base, **(overrides or {})}
    scene = load_scene("hydrostatic", overrides)
    world = World(scene.finalize(device))
    duration = settle_time or scene.duration
    frames = max(1, round(duration / world.model.config.frame_dt))
    bar = Progress(f"hydrostatic/{eos}", frames, enabled=progress)
    for _ in range(frames):
        stats = world.step_frame()
        bar.update(f"t={stats.time:.2f}s vmax={stats.max_speed:.3f}m/s")
    bar.close()
    tank = scene.static[0]
    return world, {"lo": tank["lo"], "hi": tank["hi"]}


def hydrostatic_figures(world: World, tank: dict) -> dict:
    m = world.model
    world.refresh_fields()
    x, rho, p = world.positions().astype(np.float64), world.densities(), world.pressures()
    h, rho0 = m.h, m.rest_density
    surface = x[:, 2].max() + 0.5 * m.config.spacing
    depth = surface - x[:, 2]
    lo, hi = tank["lo"], tank["hi"]
    wall_distance = np.minimum(np.minimum(x[:, 0] - lo[0], hi[0] - x[:, 0]), np.minimum(x[:, 1] - lo[1], hi[1] - x[:, 1]))
    full_support = depth > h  # particles whose kernel does not reach the free surface
    interior = full_support & (wall_distance > h) & (x[:, 2] - lo[2] > h)
    deep = interior & (depth > 0.5 * (surface - lo[2]))  # deep half: the surface position matters little

    # vertical force on the floor: the samples below the inner floor within the tank's footprint
    # (the edge columns outside it belong to the side walls, which carry no net vertical load)
    forces = world.boundary_forces()
    xb = m.boundary_positions_host
    floor = (xb[:, 2] < lo[2]) & np.all((xb[:, :2] > lo[:2]) & (xb[:, :2] < hi[:2]), axis=1)
    weight = world.state.count * m.particle_mass * float(np.linalg.norm(m.config.gravity))
    floor_force = -forces[floor, 2].sum()
    out = {
        "particles": int(world.state.count),
        "density_error_mean": float(np.mean(np.abs(rho[full_support] / rho0 - 1.0))),
        "floor_force_error": float(abs(floor_force - weight) / weight),
        "floor_force_N": float(floor_force), "weight_N": float(weight),
    }
    # a pressure probe averages over its face: compare layer means (single-particle WCSPH
    # pressures carry ~10% noise), one layer per particle spacing, deep half of the column
    layer_depth, layer_p, layer_rho = _layer_means(depth[deep], p[deep], rho[deep], m.config.spacing)
    if m.config.eos == "tait":
        expected = rho0 * G * layer_depth
        out["pressure_error"] = float(np.mean(np.abs(layer_p - expected) / expected))
        all_depth, all_p, _ = _layer_means(depth[interior], p[interior], rho[interior], m.config.spacing)
        out["pressure_profile"] = [[round(float(d), 5), round(float(q), 2)] for d, q in zip(all_depth, all_p)]
    else:
        expected = rho0 * np.exp(G * layer_depth / m.config.mueller_stiffness)
        out["mueller_profile_error"] = float(np.max(np.abs(layer_rho - expected) / expected))
    return out


def _layer_means(depth, p, rho, spacing):
    layer = np.floor(depth / spacing).astype(int)
    keys = np.unique(layer)
    mean = lambda a: np.array([a[layer == k].mean() for k in keys])  # noqa: E731
    return mean(depth), mean(p), mean(rho)


def case_hydrostatic(device: str = "cpu", quick: bool = False, progress: bool = True,
                     overrides: dict | None = None) -> dict:
    world, tank = run_column(device, quick, "tait", progress=progress, overrides=overrides)
    figures = hydrostatic_figures(world, tank)
    if (overrides or {}).get("pressure_solver") == "dfsph":  # no EOS: the Müller column is WCSPH's
        figures["fluid_escaped"] = count_escaped(world, tank)
        figures["max_layer_pressure_error"] = max_layer_pressure_error(figures)
        return figures
    world, tank = run_column(device, quick, "mueller", progress=progress, overrides=overrides)
    mueller = hydrostatic_figures(world, tank)
    figures["mueller_profile_error"] = mueller["mueller_profile_error"]
    figures["fluid_escaped"] = count_escaped(world, tank)
    return figures


def max_layer_pressure_error(figures: dict) -> float:
    """Largest |p - rho0 g d| / (rho0 g d) over the deep-half layers of ``pressure_profile``."""
    prof = np.array(figures.get("pressure_profile", []), float).reshape(-1, 2)
    if not len(prof):
        return float("nan")
    deep = prof[prof[:, 0] > 0.5 * prof[:, 0].max()]
    expected = 1000.0 * G * deep[:, 0]
    return float(np.max(np.abs(deep[:, 1] - expected) / expected))


def count_escaped(world: World, tank: dict) -> int:
    """Fluid particles outside an open-top tank: below its floor or beyond a side wall."""
    x = world.positions()
    lo, hi = tank["lo"], tank["hi"]
    outside = np.any(x < lo, axis=1) | np.any(x[:, :2] > hi[:2], axis=1)
    return int(outside.sum())


# -- dam break -----------------------------------------------------------------------------------
def load_front_data(dataset: str = "KO96_exp") -> np.ndarray:
    """(T, Z) points of one dataset of ``dam_break_surge_front.csv``."""
    with FRONT_DATA.open() as f:
        rows = list(csv.reader(line for line in f if not line.startswith("#")))
    pts = np.array([(float(t), float(z)) for d, t, z in rows[1:] if d == dataset])
    if len(pts) == 0:
        raise KeyError(f"no dataset {dataset!r} in {FRONT_DATA}")
    return pts


def surge_front(x: np.ndarray, floor_band: float = 0.02) -> float:
    """Front position [m]: 99.5th percentile of x among particles within ``floor_band`` of the floor
    (the definition of the SPlisHSPlasH peer runs, so the figures compare)."""
    low = x[x[:, 2] < floor_band]
    return float(np.percentile(low[:, 0], 99.5)) if len(low) else 0.0


def case_dam_break(device: str = "cpu", quick: bool = False, progress: bool = True,
                   overrides: dict | None = None, t_max: float = 3.1, on_frame=None) -> dict:
    """Koshizuka & Oka surge front; ``on_frame(world, stats)`` (optional) sees every frame."""
    a = DAM_A
    params = {"spacing": a / 12 if quick else a / 18, **(overrides or {})}
    scene = load_scene("dam_break", params)
    world = World(scene.finalize(device))
    time_scale = math.sqrt(2 * G / a)  # T = t * sqrt(2g/a)
    sample_dt = 0.05 / time_scale
    frames = math.ceil(t_max / time_scale / sample_dt)
    front = [(0.0, surge_front(world.positions()) / a)]
    bar = Progress("dam_break", frames, enabled=progress)
    for _ in range(frames):
        stats = world.step_frame(sample_dt)
        if on_frame is not None:
            on_frame(world, stats)
        front.append((stats.time * time_scale, surge_front(world.positions()) / a))
        bar.update(f"T={front[-1][0]:.2f} Z={front[-1][1]:.2f}")
    bar.close()
    front = np.array(front)
    exp = load_front_data("KO96_exp")
    exp = exp[(exp[:, 0] > 0.0) & (exp[:, 0] <= 3.0)]  # T = 0 (Z = 1 by construction) carries no information
    z_sim = np.interp(exp[:, 0], front[:, 0], front[:, 1])
    rms = float(np.sqrt(np.mean(((z_sim - exp[:, 1]) / exp[:, 1]) ** 2)))
    # front speed over Delta T = 0.2 (4 samples) so percentile jitter does not count as speed
    lag = 4
    speed = (front[lag:, 1] - front[:-lag, 1]) / (front[lag:, 0] - front[:-lag, 0])
    tank = scene.static[0]
    return {
        "particles": world.model.fluid_count,
        "spacing": world.model.config.spacing,
        "front": [[round(float(t), 4), round(float(z), 4)] for t, z in front],
        "front_rms_error_ko96": rms,
        "max_front_speed": float(speed.max()),
        "fluid_escaped": count_escaped(world, tank),
    }


CASES = {"hydrostatic": case_hydrostatic, "dam_break": case_dam_break, "impact_pressure": case_impact_pressure}
