"""Captured fluid steps: a frame's equal fluid steps launch the same kernels with the same
arguments, so the second one is captured as a graph (a CUDA graph on a GPU, Warp's recorded
graph on the CPU) and the rest replay it: one launch per step instead of one per kernel, which
is what bounds a small scene's step rate on a GPU.

The first step of each run is launched directly: it sizes every lazily allocated buffer and
takes any first-step branch, so the captured step is one that every later step repeats. Graphs
are captured again for every run (a frame, or a broad-phase window), so nothing a frame changes
between runs (sound speed, dt, arrays after a scene edit) can go stale inside a graph; with a
:class:`ReusableGraph` a run replays the last run's graph instead, but only when its direct first
step launched exactly what that graph recorded.
"""

from __future__ import annotations

import warnings
from typing import Callable

import warp as wp

MIN_STEPS = 3  # one direct step + one captured + at least one replay, or capturing costs more than it saves


class ReusableGraph:
    """The last graph captured of one step function, kept for a later run (a later window).

    A run launches its first step directly anyway; if that step's launches, logged by the
    LaunchCache through which every launch of the step goes, equal those of the step captured
    last (same kernels, dims and argument objects or values, same order; :meth:`..launches.LaunchCache.stop_log`)
    and the caller's ``key`` (what the step does outside those launches) is the same, the old
    graph is replayed instead of capturing a new one: capturing costs host time every window
    (the CPU device's recording ~1.9 ms a window at teapot_rain; a CUDA graph's instantiation)."""

    def __init__(self, launches):
        self.launches = launches
        self.graph = None
        self.signature = None
        self.reused = 0  # runs that replayed a graph captured by an earlier run

    def forget(self) -> None:
        self.graph = self.signature = None


def run_steps(step: Callable[[], None], count: int, device, enabled: bool = True,
              reuse: ReusableGraph | None = None, key=None) -> bool:
    """Run ``step()`` ``count`` times; from the second on as replays of one captured graph
    (``reuse``: that of an earlier run, while its launches and ``key`` are unchanged).

    Returns False when the step could not be captured on this device (it then ran directly,
    with a warning naming the cause): the caller should stop asking for graphs."""
    if not enabled or count < MIN_STEPS or wp.get_device(device).is_capturing:  # inside a captured step: recorded
        for _ in range(count):
            step()
        return True
    if reuse is not None:
        reuse.launches.start_log()
    try:
        step()
    finally:
        signature = (key, reuse.launches.stop_log()) if reuse is not None else None
    if reuse is not None and reuse.graph is not None and signature == reuse.signature:
        reuse.reused += 1
        for _ in range(count - 1):
            wp.capture_launch(reuse.graph)
        return True
    if reuse is not None:
        reuse.forget()
    try:
        with wp.ScopedCapture(device=device, force_module_load=False) as capture:
            step()  # recorded, not run: the replays below run it
    except Exception as exc:  # noqa: BLE001 - any launch that refuses capture; the step is then run directly
        warnings.warn(f"graph capture failed on {device} ({type(exc).__name__}: {exc}); fluid steps are launched "
                      "directly from now on (graph_capture: off avoids the attempt)", RuntimeWarning, stacklevel=2)
        for _ in range(count - 1):
            step()
        return False
    if reuse is not None:
        reuse.graph, reuse.signature = capture.graph, signature
    for _ in range(count - 1):
        wp.capture_launch(capture.graph)
    return True
