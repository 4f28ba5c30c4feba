"""The frame around a rendered recording: axes in metres, a speed colour bar [m/s], the simulated
time, a scale bar and (when asked) body labels.

With matplotlib (the ``plot`` extra) each frame is the particle raster shown in a figure of
exactly ``width`` pixels; without it the built-in overlay draws the colour bar, time and scale
bar with the 3x5 digit font (body labels are then numbers, listed in the PNG's text chunk).
"""

from __future__ import annotations

import math

import numpy as np

from ..bench.figures import pyplot
from ..bench.plot import draw_text

AXES = {"xz": ("x [m]", "z [m]"), "xy": ("x [m]", "y [m]"), "yz": ("y [m]", "z [m]")}
INK = (40, 40, 40)
PAPER = (250, 250, 247)  # the render's background, also around the axes


def nice_length(span: float) -> float:
    """A 1-2-5 length near a fifth of ``span`` (the scale bar)."""
    raw = max(span, 1e-9) / 5.0
    mag = 10 ** math.floor(math.log10(raw))
    return max(m * mag for m in (1, 2, 5) if m * mag <= raw * 1.0001)


def length_text(metres: float) -> str:
    return f"{metres * 100:g} cm" if metres < 0.1 else f"{metres:g} m"


class Annotator:
    """Frames of one recording, all with the same view, colour scale and layout."""

    def __init__(self, width: int, span_u: float, view: str, vmax: float, colormap, title: str):
        self.width, self.view, self.vmax, self.title = int(width), view, float(vmax), title
        self.colormap = colormap  # speeds (n,), vmax -> RGB 0..255 (n, 3)
        self.scale_m = nice_length(float(span_u))
        self.lo, self.px_per_m = np.zeros(2), 1.0
        self.plt = pyplot()
        self.font_px = max(7.0, self.width / 64.0)
        f = self.font_px
        if self.plt is not None:
            self.margins = (int(5.5 * f), int(8.2 * f), int(3.6 * f), int(3.6 * f))  # left right top bottom
        else:
            self.margins = (0, int(8 * 2 * 4 + 14), 0, 22)  # colour bar and its numbers; time and scale bar
        self.canvas_width = max(16, self.width - self.margins[0] - self.margins[1])
        self._fig = None
        self.backend = "matplotlib" if self.plt is not None else "builtin"

    def attach(self, lo_uv, px_per_m: float) -> None:
        """The raster's mapping: pixel column i is u = lo_u + i / px_per_m, the bottom row is v = lo_v."""
        self.lo, self.px_per_m = np.asarray(lo_uv, float), float(px_per_m)

    def frame(self, rgb: np.ndarray, time_s: float, labels=()) -> np.ndarray:
        """The annotated picture of one raster (its pixel (0, 0) is the view's top-left corner);
        ``labels``: [(u, v, name)] in view coordinates [m]."""
        if self.plt is None:
            return self._builtin(rgb, time_s, labels)
        return self._matplotlib(rgb, time_s, labels)

    # -- matplotlib -------------------------------------------------------------------------------
    def _matplotlib(self, rgb, time_s, labels):
        plt = self.plt
        left, right, top, bottom = self.margins
        h_img, w_img = rgb.shape[:2]
        W, H = self.width, h_img + top + bottom
        if self._fig is None:
            from matplotlib.colors import ListedColormap, Normalize
            from matplotlib.cm import ScalarMappable
            from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

            dpi = 100.0
            pt = self.font_px * 72.0 / dpi
            fig = plt.figure(figsize=(W / dpi, H / dpi), dpi=dpi, facecolor=np.array(PAPER) / 255.0)
            ax = fig.add_axes([left / W, bottom / H, w_img / W, h_img / H])
            cax = fig.add_axes([(left + w_img + 0.8 * self.font_px) / W, bottom / H, 1.1 * self.font_px / W, h_img / H])
            half = 0.5 / self.px_per_m
            extent = (self.lo[0] - half, self.lo[0] + w_img / self.px_per_m - half,
                      self.lo[1] - half, self.lo[1] + h_img / self.px_per_m - half)
            self._image = ax.imshow(rgb, extent=extent, interpolation="nearest", origin="upper", aspect="auto")
            cmap = ListedColormap(self.colormap(np.linspace(0, self.vmax, 256), self.vmax) / 255.0)
            bar = fig.colorbar(ScalarMappable(Normalize(0.0, self.vmax), cmap), cax=cax)
            bar.set_label("fluid speed [m/s]", fontsize=pt)
            bar.ax.tick_params(labelsize=pt * 0.9)
            if self.view in AXES:
                ax.set_xlabel(AXES[self.view][0], fontsize=pt, labelpad=1)
                ax.set_ylabel(AXES[self.view][1], fontsize=pt, labelpad=1)
                ax.tick_params(labelsize=pt * 0.9, pad=1)
            else:
                ax.set_xticks([])
                ax.set_yticks([])
                ax.set_xlabel("isometric view (scale bar: horizontal lengths)", fontsize=pt, labelpad=2)
            size_bar = AnchoredSizeBar(ax.transData, self.scale_m, length_text(self.scale_m), "lower left",
                                       pad=0.4, borderpad=0.4, sep=2, frameon=False, size_vertical=0,
                                       fontproperties={"size": pt})
            ax.add_artist(size_bar)
            self._title = ax.set_title("", fontsize=pt, pad=2)
            self._fig, self._ax, self._labels = fig, ax, []
        self._image.set_data(rgb)
        self._title.set_text(f"{self.title}\nt = {time_s:.2f} s (simulated)")
        for t in self._labels:
            t.remove()
        pt = self.font_px * 72.0 / 100.0
        self._labels = [self._ax.annotate(name, (u, v), textcoords="offset points", xytext=(3, 3), fontsize=pt * 0.9,
                                          color="black", bbox={"boxstyle": "round,pad=0.15", "fc": "white",
                                                               "ec": "none", "alpha": 0.7})
                        for u, v, name in labels]
        self._fig.canvas.draw()
        img = np.asarray(self._fig.canvas.buffer_rgba())[..., :3]
        out = np.empty((H, W, 3), np.uint8)
        out[:] = PAPER
        hh, ww = min(H, img.shape[0]), min(W, img.shape[1])
        out[:hh, :ww] = img[:hh, :ww]
        return out

    def close(self):
        if self._fig is not None:
            self.plt.close(self._fig)
            self._fig = None

    # -- built-in ---------------------------------------------------------------------------------
    def _builtin(self, rgb, time_s, labels):
        h_img, w_img = rgb.shape[:2]
        _, right, _, bottom = self.margins
        out = np.empty((max(h_img + bottom, 60), w_img + right, 3), np.uint8)
        out[:] = PAPER
        out[:h_img, :w_img] = rgb
        # colour bar: fast at the top, with its end values [m/s]
        x0, bar_w, top, height = w_img + 6, 8, 4, max(16, h_img - 8)
        speeds = np.linspace(self.vmax, 0.0, height)
        out[top:top + height, x0:x0 + bar_w] = np.clip(self.colormap(speeds, self.vmax), 0, 255).astype(np.uint8)[:, None]
        draw_text(out, f"{self.vmax:.2g}", x0 + bar_w + 3, top, 2, INK)
        draw_text(out, "0", x0 + bar_w + 3, top + height - 10, 2, INK)
        draw_text(out, "m/s", x0 + bar_w + 3, top + height // 2 - 5, 2, INK)
        # scale bar and time under the picture
        px = self.scale_m * self.px_per_m
        y = h_img + 6
        out[y:y + 2, 6:6 + int(round(px))] = INK
        draw_text(out, f"{self.scale_m:g}m", 6, y + 5, 2, INK)
        draw_text(out, f"t={time_s:.2f}s", max(6 + int(px) + 12, w_img // 2), y + 2, 2, INK)
        for k, (u, v, _) in enumerate(labels, 1):
            iu = int(round((u - self.lo[0]) * self.px_per_m))
            iv = h_img - 1 - int(round((v - self.lo[1]) * self.px_per_m))
            draw_text(out, str(k), iu + 3, iv - 12, 2, (0, 0, 0))
        return out

    def label_legend(self, labels) -> str:
        """The built-in overlay's key to its numbered body labels."""
        return "; ".join(f"{k}: {name}" for k, (_, _, name) in enumerate(labels, 1))
