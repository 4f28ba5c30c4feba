"""Clouds built and published off the simulation thread, through a bounded queue that drops old clouds.

At 100k particles a PointCloud2 costs the node several milliseconds to build (interleaving the
columns), to serialise for the recording and to hand to DDS; done on the simulation thread that
time is taken out of every frame. Here the simulation thread only copies the arrays (a snapshot:
the solver overwrites its own next frame) and checks them for NaN; a worker thread does the rest.

If the worker falls behind, the queue (``depth`` snapshots) drops the *oldest* waiting cloud: the
simulation never waits, and a subscriber always gets the newest state. A dropped cloud is neither
published nor recorded; :attr:`CloudPublisher.dropped` counts them (``~/status`` ``clouds_dropped``,
and the recording's ``hetfluid.summary``), so a recording says how many clouds it lacks.
"""

from __future__ import annotations

import collections
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..io import convert


@dataclass
class CloudSnapshot:
    """The arrays of one frame's clouds, copied on the simulation thread."""

    stamp_ns: int
    frame_id: str
    positions: np.ndarray | None  # None: no ~/fluid/points this frame
    densities: np.ndarray | None
    velocities: np.ndarray | None
    decimation: int
    rigid_centers: np.ndarray | None  # None: no ~/rigid/points this frame
    record: bool = True

    def build(self) -> dict:
        """{'cloud': PointCloud2, 'rigid': PointCloud2}, as far as this snapshot holds them."""
        out = {}
        if self.positions is not None:
            out["cloud"] = convert.fluid_cloud(self.stamp_ns, self.frame_id, self.positions, self.densities,
                                               self.velocities, self.decimation)
        if self.rigid_centers is not None:
            out["rigid"] = convert.rigid_cloud(self.stamp_ns, self.frame_id, self.rigid_centers)
        return out


class CloudPublisher:
    """One worker thread: builds each submitted snapshot and hands the messages to ``emit(key, msg, record)``."""

    def __init__(self, emit: Callable[[str, object, bool, int], None], depth: int = 2):
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self._emit = emit
        self._depth = depth
        self._queue: collections.deque = collections.deque()
        self._cv = threading.Condition()
        self._busy = False
        self._stop = False
        self.dropped = 0
        self.published = 0
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, name="hetfluid-clouds", daemon=True)
        self._thread.start()

    def submit(self, snapshot: CloudSnapshot) -> None:
        """Queue a snapshot (never blocks); a full queue drops its oldest snapshot."""
        with self._cv:
            if len(self._queue) >= self._depth:
                self._queue.popleft()
                self.dropped += 1
            self._queue.append(snapshot)
            self._cv.notify()

    def drain(self, timeout_s: float = 30.0) -> bool:
        """Wait until every queued snapshot is published (e.g. before closing the recording)."""
        with self._cv:
            return self._cv.wait_for(lambda: not self._queue and not self._busy, timeout_s)

    def stop(self, timeout_s: float = 30.0) -> None:
        """Publish what is queued, then end the worker (idempotent)."""
        self.drain(timeout_s)
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)

    def _run(self) -> None:
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._queue or self._stop)
                if not self._queue:
                    return
                snap = self._queue.popleft()
                self._busy = True
            try:
                for key, msg in snap.build().items():
                    self._emit(key, msg, snap.record, snap.stamp_ns)
                self.published += 1
            except Exception as exc:  # never kill the worker: report on ~/status via .error
                self.error = f"cloud not published: {type(exc).__name__}: {exc}"
            finally:
                with self._cv:
                    self._busy = False
                    self._cv.notify_all()
