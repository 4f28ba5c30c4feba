"""Figures of the validation and benchmark suites: matplotlib when the ``plot`` extra is installed,
the built-in plotter (``plot.LinePlot``, no text but numbers) otherwise.

Every figure is described once, backend-free: a title (case, resolution, device), axis titles with
units, and series that each name what they show and where the data come from. ``save`` draws it
with matplotlib if it can be imported (and ``HETFLUID_NO_MATPLOTLIB`` is unset), else with the
fallback, which writes the same title, axes and legend into the PNG's text chunks.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np


def pyplot():
    """matplotlib.pyplot on the Agg backend, or None when matplotlib is absent or switched off."""
    if os.environ.get("HETFLUID_NO_MATPLOTLIB"):
        return None
    try:
        import matplotlib

        matplotlib.use("Agg", force=True)
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    return plt


@dataclass
class Series:
    x: np.ndarray
    y: np.ndarray
    label: str  # what it is and where it comes from: "simulation (this run)", "Koshizuka & Oka 1996"
    kind: str = "line"  # line | markers | front (a step-free polyline drawn on top)
    color: str | None = None
    marker: str = "o"
    annotations: list = field(default_factory=list)  # text per point (or empty)
    size: float = 6.0  # marker size [pt]


@dataclass
class Figure:
    title: str
    xlabel: str
    ylabel: str
    log: bool = False
    series: list = field(default_factory=list)
    note: str = ""  # one line under the axes (e.g. the sweep design)

    def line(self, x, y, label, color=None, annotations=()):
        self.series.append(Series(np.asarray(x, float), np.asarray(y, float), label, "line", color,
                                  annotations=list(annotations)))

    def markers(self, x, y, label, color=None, marker="o", annotations=(), size=6.0):
        self.series.append(Series(np.asarray(x, float), np.asarray(y, float), label, "markers", color, marker,
                                  list(annotations), size))

    def front(self, x, y, label):
        self.series.append(Series(np.asarray(x, float), np.asarray(y, float), label, "front", "black"))

    def save(self, path) -> str:
        """Write the PNG; returns the backend used ("matplotlib" or "builtin")."""
        plt = pyplot()
        if plt is None:
            save_builtin(self, path)
            return "builtin"
        fig = draw_matplotlib(self, plt)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return "matplotlib"


def draw_matplotlib(spec: Figure, plt):
    outside = len(spec.series) > 5  # a long legend goes right of the axes, off the data
    fig, ax = plt.subplots(figsize=(10.5 if outside else 7.6, 5.0))
    for s in spec.series:
        if s.kind == "line":
            ax.plot(s.x, s.y, "-", color=s.color, lw=1.8, label=s.label, marker="." if len(s.x) < 12 else None)
        elif s.kind == "markers":
            ax.plot(s.x, s.y, linestyle="none", marker=s.marker, color=s.color, ms=s.size, label=s.label,
                    markeredgecolor="black", markeredgewidth=0.4)
        else:
            ax.plot(s.x, s.y, "-", color="black", lw=1.0, alpha=0.8, zorder=5, label=s.label)
            ax.plot(s.x, s.y, "o", ms=11, mfc="none", mec="black", mew=1.2, zorder=5)
        for x, y, text in zip(s.x, s.y, s.annotations):
            if text:
                ax.annotate(text, (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7, color="0.25")
    if spec.log:
        from matplotlib.ticker import FuncFormatter

        short = FuncFormatter(lambda v, _: f"{v:.3g}")  # 0.052, not 5.2x10^-2
        # minor ticks: only 2x and 5x each decade carry a number (all nine crowd a narrow axis)
        sparse = FuncFormatter(lambda v, _: f"{v:.3g}" if f"{v:.1e}"[0] in "25" else "")
        ax.set_xscale("log")
        ax.set_yscale("log")
        lims = (ax.get_xlim(), ax.get_ylim())
        for axis, (lo, hi) in zip((ax.xaxis, ax.yaxis), lims):
            axis.set_major_formatter(short)
            # within one decade every minor tick is needed to read a value off the axis
            axis.set_minor_formatter(short if hi < 10 * lo else sparse)
    ax.set_title(spec.title, fontsize=10)
    ax.set_xlabel(spec.xlabel)
    ax.set_ylabel(spec.ylabel)
    ax.grid(True, which="both", color="0.9", lw=0.6)
    if outside:
        ax.legend(fontsize=7.5, loc="upper left", bbox_to_anchor=(1.01, 1.0), framealpha=0.9)
    else:
        ax.legend(fontsize=7.5, loc="best", framealpha=0.9)
    if spec.note:
        fig.text(0.01, 0.005, spec.note, fontsize=6.5, color="0.35", va="bottom")
    fig.tight_layout(rect=(0, 0.03 if spec.note else 0, 1, 1))
    return fig


def save_builtin(spec: Figure, path) -> None:
    """The dependency-free fallback: numeric ticks only; title, axes and legend go in PNG text chunks
    (log axes are drawn as log10 of the values)."""
    from .plot import PALETTE, LinePlot

    tx = (lambda v: np.log10(np.maximum(v, 1e-300))) if spec.log else (lambda v: v)
    xs = np.concatenate([tx(s.x) for s in spec.series if len(s.x)] or [np.zeros(1)])
    ys = np.concatenate([tx(s.y) for s in spec.series if len(s.y)] or [np.zeros(1)])
    x_range, y_range = _padded(xs), _padded(ys)
    fig = LinePlot(x_range, y_range)
    legend = []
    for k, s in enumerate(spec.series):
        color = (0, 0, 0) if s.kind == "front" else PALETTE[k % len(PALETTE)]
        (fig.line if s.kind in ("line", "front") else fig.markers)(tx(s.x), tx(s.y), color)
        legend.append(f"rgb{color}: {s.label}")
    axes = "log10 " if spec.log else ""
    fig.save(path, text={"Title": spec.title, "Description": "; ".join(legend),
                         "Comment": f"x: {axes}{spec.xlabel}; y: {axes}{spec.ylabel}. {spec.note}".strip()})


def _padded(values: np.ndarray) -> tuple[float, float]:
    finite = values[np.isfinite(values)]
    if not len(finite):
        return 0.0, 1.0
    lo, hi = float(finite.min()), float(finite.max())
    pad = 0.05 * (hi - lo) if hi > lo else max(abs(lo) * 0.1, 0.5)
    return lo - pad, hi + pad
