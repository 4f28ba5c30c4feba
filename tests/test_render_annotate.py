"""hetfluid-render's frame (colour bar, time, scale bar, labels) on both backends, and the GIF palette."""

import numpy as np
import pytest

from hetfluid_ros.cli.render import speed_colors
from hetfluid_ros.cli.render_annotate import PAPER, Annotator, nice_length
from hetfluid_ros.io import gif


def _raster(width=300, height=150):
    img = np.empty((height, width, 3), np.uint8)
    img[:] = PAPER
    img[100:140, 20:200] = (20, 60, 160)  # a pool of still fluid
    return img


def _annotator(width, monkeypatch, builtin):
    if builtin:
        monkeypatch.setenv("HETFLUID_NO_MATPLOTLIB", "1")
    a = Annotator(width, 0.6, "xz", 2.0, speed_colors, "tank (t.mcap): dx = 0.02 m, 100 fluid particles")
    a.attach((-0.05, -0.02), a.canvas_width / 0.6)
    return a


def test_builtin_overlay_draws_colour_bar_scale_bar_and_numbered_labels(monkeypatch):
    a = _annotator(400, monkeypatch, builtin=True)
    assert a.backend == "builtin" and a.canvas_width < 400
    raster = _raster(a.canvas_width)
    out = a.frame(raster, 1.25, [(0.1, 0.05, "crate/1")])
    assert out.shape[1] == 400
    w = raster.shape[1]
    column = out[4:4 + raster.shape[0] - 8, w + 10].astype(int)  # the colour bar: fast (white) on top
    assert np.abs(column[0] - speed_colors(np.array([2.0]), 2.0)[0]).max() <= 1
    assert np.abs(column[-1] - speed_colors(np.array([0.0]), 2.0)[0]).max() <= 1
    bar = np.flatnonzero((out[raster.shape[0] + 6, :w] == (40, 40, 40)).all(axis=1))
    assert nice_length(0.6) == 0.1 and len(bar) == pytest.approx(0.1 * a.px_per_m, abs=1)  # scale bar 0.1 m
    # the label '1' sits beside the body: ink where the raster had none
    assert (out[:raster.shape[0], :w] != raster).any() and a.label_legend([(0, 0, "crate/1")]) == "1: crate/1"
    plain = a.frame(raster, 1.25, [])
    assert (plain[:raster.shape[0], :w] == raster).all()  # no labels unless asked


def test_matplotlib_frame_has_the_asked_width_a_colour_bar_title_and_labels(monkeypatch):
    pytest.importorskip("matplotlib")
    a = _annotator(480, monkeypatch, builtin=False)
    assert a.backend == "matplotlib"
    raster = _raster(a.canvas_width)
    out = a.frame(raster, 1.25, [(0.1, 0.05, "crate/1")])
    assert out.shape[1] == 480 and out.shape[0] > raster.shape[0]
    assert "t = 1.25 s" in a._title.get_text() and [t.get_text() for t in a._labels] == ["crate/1"]
    assert a._fig.axes[1].get_ylabel() == "fluid speed [m/s]" and a._fig.axes[0].get_xlabel() == "x [m]"
    # the colour bar shows the speed ramp right of the picture: its dark (still) and mid (1 m/s) shades
    right = out[:, a.margins[0] + raster.shape[1]:].reshape(-1, 3).astype(int)
    for speed in (0.0, 1.0):
        assert (np.abs(right - speed_colors(np.array([speed]), 2.0)[0]).max(axis=1) < 4).any()
    a.close()


def test_adaptive_palette_keeps_the_speed_shades_that_332_merges():
    shades = np.unique(speed_colors(np.linspace(0.0, 1.0, 248), 1.0).round().astype(np.uint8), axis=0)
    frame = np.repeat(shades[None], 8, axis=0)  # 8 rows, one shade per column
    assert len(shades) > 200
    merged = gif.quantize(frame, gif.palette_332())
    assert len(np.unique(merged)) <= 16  # the old fixed palette: 200+ shades on ~13 entries
    pal = gif.adaptive_palette([frame])
    kept = gif.quantize(frame, pal)
    assert len(np.unique(kept)) == len(shades) and (pal[kept] == frame).all()  # every shade exact


def test_median_cut_bounds_the_error_when_there_are_more_colours_than_entries():
    rng = np.random.default_rng(1)
    frame = rng.integers(0, 256, (64, 64, 3)).astype(np.uint8)  # ~4096 colours
    pal = gif.adaptive_palette([frame])
    assert len(pal) == 256
    err = np.abs(pal[gif.quantize(frame, pal)].astype(int) - frame).max(axis=2)
    fixed = np.abs(gif.palette_332()[gif.quantize(frame, gif.palette_332())].astype(int) - frame).max(axis=2)
    assert err.mean() < fixed.mean()  # adapted to the image: closer than the fixed grid
