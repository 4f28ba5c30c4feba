"""Line and marker plots as PNG without a plotting library (validation figures).

Axes with gridlines at round ticks, numeric tick labels in a 3x5 pixel font (scaled), one
colour per series and a colour legend strip; enough to compare a simulation with measurements.
"""

from __future__ import annotations

import math

import numpy as np

from ..io.png import write_png

# 3x5 glyphs, rows top to bottom, 1 = ink
GLYPHS = {
    "0": "111101101101111", "1": "010110010010111", "2": "111001111100111", "3": "111001111001111",
    "4": "101101111001001", "5": "111100111001111", "6": "111100111101111", "7": "111001001001001",
    "8": "111101111101111", "9": "111101111001111", ".": "000000000000010", "-": "000000111000000",
    "t": "010111010010011", "s": "011100010001110", "m": "000101111101101", "/": "001001010100100",
    "=": "000111000111000",
}
PALETTE = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (120, 120, 120), (148, 103, 189)]


def nice_ticks(lo: float, hi: float, count: int = 6) -> np.ndarray:
    raw = (hi - lo) / max(count, 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = min((m * mag for m in (1, 2, 5, 10) if m * mag >= raw), default=10 * mag)
    return np.arange(math.ceil(lo / step) * step, hi + 1e-9 * step, step)


class LinePlot:
    def __init__(self, x_range, y_range, width=640, height=420, margin=48):
        self.x0, self.x1 = map(float, x_range)
        self.y0, self.y1 = map(float, y_range)
        self.w, self.h, self.m = width, height, margin
        self.img = np.full((height, width, 3), 255, np.uint8)
        self.series = []
        self._axes()

    def _px(self, x, y):
        u = self.m + (np.asarray(x, float) - self.x0) / (self.x1 - self.x0) * (self.w - 2 * self.m)
        v = self.h - self.m - (np.asarray(y, float) - self.y0) / (self.y1 - self.y0) * (self.h - 2 * self.m)
        return u, v

    def _axes(self):
        for t in nice_ticks(self.x0, self.x1):
            u, _ = self._px(t, self.y0)
            self._segment(u, self.m, u, self.h - self.m, (225, 225, 225))
            self._text(_label(t), u - 6, self.h - self.m + 8)
        for t in nice_ticks(self.y0, self.y1):
            _, v = self._px(self.x0, t)
            self._segment(self.m, v, self.w - self.m, v, (225, 225, 225))
            self._text(_label(t), 4, v - 5)
        box = [(self.m, self.m), (self.w - self.m, self.m), (self.w - self.m, self.h - self.m), (self.m, self.h - self.m)]
        for a, b in zip(box, box[1:] + box[:1]):
            self._segment(*a, *b, (60, 60, 60))

    def line(self, x, y, color=None):
        color = color or PALETTE[len(self.series) % len(PALETTE)]
        u, v = self._px(x, y)
        for k in range(len(u) - 1):
            self._segment(u[k], v[k], u[k + 1], v[k + 1], color, thick=1)
        self.series.append(color)

    def markers(self, x, y, color=None, radius=3):
        color = color or PALETTE[len(self.series) % len(PALETTE)]
        u, v = self._px(x, y)
        for a, b in zip(u, v):
            ys, xs = np.ogrid[-radius:radius + 1, -radius:radius + 1]
            disk = xs * xs + ys * ys <= radius * radius
            self._stamp(int(round(a)) - radius, int(round(b)) - radius, disk, color)
        self.series.append(color)

    def save(self, path, text: dict | None = None):
        write_png(path, self.img, text)

    # -- raster primitives ---------------------------------------------------------------------
    def _segment(self, u0, v0, u1, v1, color, thick=0):
        n = int(max(abs(u1 - u0), abs(v1 - v0))) + 1
        us, vs = np.linspace(u0, u1, n), np.linspace(v0, v1, n)
        for du in range(-thick, thick + 1):
            for dv in range(-thick, thick + 1):
                iu, iv = np.round(us).astype(int) + du, np.round(vs).astype(int) + dv
                ok = (iu >= 0) & (iu < self.w) & (iv >= 0) & (iv < self.h)
                self.img[iv[ok], iu[ok]] = color

    def _stamp(self, u, v, mask, color):
        ys, xs = np.nonzero(mask)
        iu, iv = xs + u, ys + v
        ok = (iu >= 0) & (iu < self.w) & (iv >= 0) & (iv < self.h)
        self.img[iv[ok], iu[ok]] = color

    def _text(self, text, u, v, scale=2):
        draw_text(self.img, text, u, v, scale)


def draw_text(img: np.ndarray, text: str, u, v, scale: int = 2, color=(40, 40, 40)) -> None:
    """Digits, '.', '-', 't', 's', 'm', '/' and '=' in the 3x5 font, top-left corner at pixel (u, v)."""
    h, w = img.shape[:2]
    for k, ch in enumerate(text):
        glyph = np.array([int(c) for c in GLYPHS.get(ch, "0" * 15)], bool).reshape(5, 3)
        ys, xs = np.nonzero(np.kron(glyph, np.ones((scale, scale), bool)))
        iu, iv = xs + int(u) + k * 4 * scale, ys + int(v)
        ok = (iu >= 0) & (iu < w) & (iv >= 0) & (iv < h)
        img[iv[ok], iu[ok]] = color


class BarPlot(LinePlot):
    """Vertical bars from the x axis's lower end, one colour per :meth:`bars` call."""

    def bars(self, x, heights, width, color=None):
        color = color or PALETTE[len(self.series) % len(PALETTE)]
        for xc, top in zip(x, heights):
            u0, v0 = self._px(xc - 0.5 * width, self.y0)
            u1, v1 = self._px(xc + 0.5 * width, max(self.y0, min(float(top), self.y1)))
            mask = np.ones((max(1, int(round(v0 - v1))), max(1, int(round(u1 - u0)))), bool)
            self._stamp(int(round(u0)), int(round(v1)), mask, color)
        self.series.append(color)


def _label(value: float) -> str:
    return f"{value:.2f}".rstrip("0").rstrip(".") if abs(value) < 100 else f"{value:.0f}"
