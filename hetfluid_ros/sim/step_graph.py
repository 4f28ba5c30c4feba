"""Captured fluid steps: a frame's equal fluid steps launch the same kernels with the same
arguments, so the second one is captured as a graph (a CUDA graph on a GPU, Warp's recorded
graph on the CPU) and the rest replay it: one launch per step instead of one per kernel, which
is what bounds a small scene's step rate on a GPU.

The first step of each run is launched directly: it sizes every lazily allocated buffer and
takes any first-step branch, so the captured step is one that every later step repeats. Graphs
are captured again for every run (a frame, or a broad-phase window), so nothing a frame changes
between runs (sound speed, dt, arrays after a scene edit) can go stale inside a graph.
"""

from __future__ import annotations

import warnings
from typing import Callable

import warp as wp

MIN_STEPS = 3  # one direct step + one captured + at least one replay, or capturing costs more than it saves


def run_steps(step: Callable[[], None], count: int, device, enabled: bool = True) -> bool:
    """Run ``step()`` ``count`` times; from the second on as replays of one captured graph.

    Returns False when the step could not be captured on this device (it then ran directly,
    with a warning naming the cause): the caller should stop asking for graphs."""
    if not enabled or count < MIN_STEPS or wp.get_device(device).is_capturing:  # inside a captured step: recorded
        for _ in range(count):
            step()
        return True
    step()
    try:
        with wp.ScopedCapture(device=device, force_module_load=False) as capture:
            step()  # recorded, not run: the replays below run it
    except Exception as exc:  # noqa: BLE001 - any launch that refuses capture; the step is then run directly
        warnings.warn(f"graph capture failed on {device} ({type(exc).__name__}: {exc}); fluid steps are launched "
                      "directly from now on (graph_capture: off avoids the attempt)", RuntimeWarning, stacklevel=2)
        for _ in range(count - 1):
            step()
        return False
    for _ in range(count - 1):
        wp.capture_launch(capture.graph)
    return True
