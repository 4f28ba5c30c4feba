"""Validation figures name case, resolution, device, axes with units and every series, on both backends."""

import numpy as np
import pytest

from hetfluid_ros.bench import figures
from hetfluid_ros.bench.validation_figures import dam_break_figure, hydrostatic_figure, plot_cases
from hetfluid_ros.io.png import read_png, read_png_text

T = np.linspace(0.0, 3.1, 63)
DAM = {"front": np.stack([T, 1.0 + 0.9 * T], 1).tolist(), "spacing": 0.146 / 18, "particles": 3888,
       "front_rms_error_ko96": 0.034}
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


def test_plot_cases_without_matplotlib_writes_builtin_pngs_with_their_captions(tmp_path, monkeypatch):
    monkeypatch.setenv("HETFLUID_NO_MATPLOTLIB", "1")
    written = plot_cases({"dam_break": DAM, "hydrostatic": HYDRO}, tmp_path, "cpu")
    assert [p.rsplit("/", 1)[1] for p in written] == ["dam_break_front.png", "hydrostatic_pressure.png"]
    for path in written:
        assert read_png(path).shape == (420, 640, 3)
        text = read_png_text(path)
        assert "particles" in text["Title"] and "[" in text["Comment"] and "hetfluid_ros" in text["Description"]
