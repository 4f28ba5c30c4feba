"""PNG figures of the validation cases (``hetfluid-bench validate --plot DIR``): the dam-break
front and residual column height against the experiments, the hydrostatic pressure profile
against the exact column, and the impact pressures at the far wall against Lobovsky et al. 2014.

Each names its case, resolution and device in the title, its axes with units, and every series
with its source (figures.Figure: matplotlib, or the built-in plotter without it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .figures import Figure
from .validate import DAM_A, G, load_column_height_data, load_front_data


def dam_break_figure(result: dict, device: str) -> Figure:
    front = np.array(result["front"])
    fig = Figure(f"dam_break: surge front, dx = a/{DAM_A / result['spacing']:.0f} = {result['spacing'] * 1000:.2f} mm "
                 f"({result['particles']} particles), device {device}\nKoshizuka & Oka column a = {DAM_A} m, "
                 f"front RMS error {result['front_rms_error_ko96']:.3f}",
                 "T = t sqrt(2 g / a) [-]", "Z = front position / a [-]")
    fig.line(front[:, 0], front[:, 1], "simulation (hetfluid_ros, this run)", color="tab:blue")
    ko = load_front_data("KO96_exp")
    fig.markers(ko[:, 0], ko[:, 1], "experiment: Koshizuka & Oka 1996", color="tab:red")
    mm = load_front_data("MM52_n2=2_a=1.125in_fig3")
    fig.markers(mm[:, 0], mm[:, 1], "experiment: Martin & Moyce 1952 (n^2 = 2, a = 1.125 in)", color="tab:green",
                marker="s")
    t = np.array([0.0, 1.6])
    fig.line(t, 1.0 + 2.0 * t, "Ritter 1892 bound dZ/dT = 2 (shallow water)", color="0.55")
    return fig


def column_height_figure(result: dict, device: str) -> Figure:
    height = np.array(result["column_height"])
    fig = Figure(f"dam_break: residual column height at the back wall, dx = a/{DAM_A / result['spacing']:.0f} "
                 f"({result['particles']} particles)\ndevice {device}, RMS error against Martin & Moyce 1952 "
                 f"{result.get('column_height_rms_error_mm52', float('nan')):.3f}",
                 "tau = t sqrt(g / a) [-]", "H = column height / (2 a) [-]")
    fig.line(height[:, 0], height[:, 1], "simulation (hetfluid_ros, this run)", color="tab:blue")
    mm = load_column_height_data()
    fig.markers(mm[:, 0], mm[:, 1], "experiment: Martin & Moyce 1952", color="tab:green", marker="s")
    return fig


def impact_figure(result: dict, device: str) -> Figure:
    from .validate_impact import SENSORS, H, load_pressure_data

    series = result["series"]
    t = np.array(series["t_star"])
    diffusion = result.get("density_diffusion", 0.0)
    fig = Figure(f"impact_pressure: far-wall pressure, dx = H/{H / result['spacing']:.0f} = "
                 f"{result['spacing'] * 1000:.1f} mm ({result['particles']} particles), device {device}\n"
                 f"Lobovsky et al. 2014 tank, H = {H} m, density diffusion {diffusion:g}; worst first-peak error "
                 f"{result.get('max_peak_error', float('nan')):.2f}",
                 "t* = t sqrt(g / H) [-]", "p* = p / (rho0 g H) [-]")
    colors = {"P1": "tab:blue", "P3": "tab:red", "P4": "tab:green"}
    experiment = load_pressure_data()
    for name in (k for k in series if k in SENSORS):  # the pressure probes (the series also holds height gauges)
        fig.line(t, series[name], f"simulation {name} (hetfluid_ros, this run)", color=colors.get(name))
        if name in experiment:
            e = experiment[name]
            fig.markers(e[:, 0], e[:, 1], f"experiment {name}: Lobovsky et al. 2014", color=colors.get(name),
                        marker="s", size=3.0)
    return fig


def hydrostatic_figure(result: dict, device: str) -> Figure:
    prof = np.array(result["pressure_profile"], float)
    spacing = result.get("spacing")
    resolution = f"dx = {spacing * 1000:.2f} mm, " if spacing else ""
    fig = Figure(f"hydrostatic (Tait EOS): layer-mean pressure, {resolution}{result['particles']} particles\n"
                 f"0.1 x 0.1 x 0.2 m column at rest, device {device}", "depth below the free surface d [m]",
                 "pressure p [Pa]")
    fig.markers(prof[:, 0], prof[:, 1], "simulation: layer means of interior particles (hetfluid_ros, this run)",
                color="tab:blue")
    d = np.linspace(0.0, prof[:, 0].max(), 50)
    if prof.shape[1] >= 3:  # the case gives the exact column of its EOS beside each layer
        fig.line(prof[:, 0], prof[:, 2], "exact hydrostatic column of the same EOS (dp/dd = rho g)", color="tab:red")
    else:
        fig.line(d, 1000.0 * G * d, "analytic: p = rho0 g d", color="tab:red")
    return fig


def plot_cases(results: dict, folder, device: str = "cpu") -> list[str]:
    """PNG figures of the cases that have curves; returns the files written."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    figures = []
    if "dam_break" in results:
        figures.append(("dam_break_front.png", dam_break_figure(results["dam_break"], device)))
        if results["dam_break"].get("column_height"):
            figures.append(("dam_break_column_height.png", column_height_figure(results["dam_break"], device)))
    if results.get("impact_pressure", {}).get("series"):
        figures.append(("impact_pressure.png", impact_figure(results["impact_pressure"], device)))
    if results.get("hydrostatic", {}).get("pressure_profile"):
        figures.append(("hydrostatic_pressure.png", hydrostatic_figure(results["hydrostatic"], device)))
    written = []
    for name, fig in figures:
        fig.save(folder / name)
        written.append(str(folder / name))
    return written
