"""Validation figures name case, resolution, device, axes with units and every series, on both backends."""

import numpy as np
import pytest

from hetfluid_ros.bench import figures
from hetfluid_ros.bench.validation_figures import (column_height_figure, dam_break_figure, hydrostatic_figure,
                                                   impact_figure, plot_cases)
from hetfluid_ros.io.png import read_png, read_png_text

T = np.linspace(0.0, 3.1, 63)
DAM = {"front": np.stack([T, 1.0 + 0.9 * T], 1).tolist(), "spacing": 0.146 / 18, "particles": 3888,
       "front_rms_error_ko96": 0.034, "column_height": np.stack([T / 2 ** 0.5, 1.0 - 0.2 * T], 1).tolist(),
       "column_height_rms_error_mm52": 0.04}
TS = np.linspace(0.0, 6.2, 100)
IMPACT = {"spacing": 0.02, "particles": 1800, "density_diffusion": 0.1, "max_peak_error": 0.3,
          "series": {"t_star": TS.tolist(), "P1": np.exp(-(TS - 2.4) ** 2).tolist(), "P3": (0.5 * TS / 6).tolist()}}
HYDRO = {"particles": 2000, "pressure_profile": [[d, 1000 * 9.81 * d * 1.01, 1000 * 9.81 * d]
                                                 for d in np.linspace(0.02, 0.18, 9)]}


def test_matplotlib_figures_label_axes_series_and_resolution():
    pytest.importorskip("matplotlib")
    plt = figures.pyplot()
    fig = figures.draw_matplotlib(dam_break_figure(DAM, "cpu (CPU, 2 host cores)"), plt)
    ax = fig.axes[0]
    assert "dx = a/18" in ax.get_title() and "3888 particles" in ax.get_title() and "cpu" in ax.get_title()
    assert "[-]" in ax.get_xlabel() and "[-]" in ax.get_ylabel()
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert len(legend) == 4 and any("Koshizuka & Oka 1996" in t for t in legend)
    assert any("Martin & Moyce 1952" in t for t in legend) and any("Ritter" in t for t in legend)
    plt.close(fig)
    fig = figures.draw_matplotlib(hydrostatic_figure(HYDRO, "cpu"), plt)
    ax = fig.axes[0]
    assert ax.get_xlabel().endswith("[m]") and ax.get_ylabel().endswith("[Pa]") and "2000 particles" in ax.get_title()
    assert any("exact" in t.get_text() for t in ax.get_legend().get_texts())  # the case's own expected column
    plt.close(fig)


def test_column_height_and_impact_figures_name_their_experiments():
    pytest.importorskip("matplotlib")
    plt = figures.pyplot()
    for spec, needles in ((column_height_figure(DAM, "cpu"), ["Martin & Moyce 1952"]),
                          (impact_figure(IMPACT, "cpu"), ["simulation P1", "experiment P1: Lobovsky et al. 2014",
                                                          "simulation P3", "experiment P3: Lobovsky et al. 2014"])):
        fig = figures.draw_matplotlib(spec, plt)
        ax = fig.axes[0]
        legend = " | ".join(t.get_text() for t in ax.get_legend().get_texts())
        assert all(n in legend for n in needles), legend
        assert "[-]" in ax.get_xlabel() and "[-]" in ax.get_ylabel() and "particles" in ax.get_title()
        plt.close(fig)
    assert "dx = H/15" in impact_figure(IMPACT, "cpu").title and "density diffusion 0.1" in impact_figure(IMPACT, "cpu").title


def test_plot_cases_without_matplotlib_writes_builtin_pngs_with_their_captions(tmp_path, monkeypatch):
    monkeypatch.setenv("HETFLUID_NO_MATPLOTLIB", "1")
    written = plot_cases({"dam_break": DAM, "hydrostatic": HYDRO, "impact_pressure": IMPACT}, tmp_path, "cpu")
    assert [p.rsplit("/", 1)[1] for p in written] == ["dam_break_front.png", "dam_break_column_height.png",
                                                      "impact_pressure.png", "hydrostatic_pressure.png"]
    for path in written:
        assert read_png(path).shape == (420, 640, 3)
        text = read_png_text(path)
        assert "particles" in text["Title"] and "[" in text["Comment"] and "hetfluid_ros" in text["Description"]
