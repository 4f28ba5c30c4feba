"""Island sleeping: bodies in contact fall asleep together and wake together.

A body "rests" while it touches static geometry or another body, stays out of the fluid and
moves slower than ``sleep_speed`` (linear, and angular times its bound radius). Bodies whose
broad-phase boxes overlap form an island; an island falls asleep once every member has rested
for ``sleep_time`` (so a pile sleeps as one: no member is left awake to wake its neighbours),
and a sleeping island wakes as a whole when the fluid or an awake body reaches one member.
"""

from __future__ import annotations

import numpy as np


def contact_islands(n: int, pairs: np.ndarray) -> np.ndarray:
    """Connected components of ``n`` bodies linked by ``pairs`` ((p, 2) int): (n,) int64 labels,
    each the smallest body index of its component."""
    labels = np.arange(n, dtype=np.int64)
    if len(pairs) == 0:
        return labels
    i, j = np.asarray(pairs[:, 0], np.int64), np.asarray(pairs[:, 1], np.int64)
    while True:
        low = np.minimum(labels[i], labels[j])
        before = labels.copy()
        np.minimum.at(labels, i, low)
        np.minimum.at(labels, j, low)
        labels = labels[labels]  # pointer jumping: follow each label to its own label
        if np.array_equal(labels, before):
            return labels


def wake_islands(asleep: np.ndarray, island: np.ndarray, touched: np.ndarray) -> np.ndarray:
    """Sleeping bodies to wake: those ``touched`` ((n,) bool) and every member of their islands."""
    hit = asleep & touched
    if not hit.any():
        return hit
    return asleep & np.isin(island, island[hit])


def islands_to_sleep(resting_time: np.ndarray, awake: np.ndarray, pairs: np.ndarray,
                     sleep_time: float) -> tuple[np.ndarray, np.ndarray]:
    """(fall (n,) bool, labels (n,) int64): awake bodies whose whole island of awake bodies has
    rested ``sleep_time`` [s] (``resting_time`` per body, 0 while it moves)."""
    n = len(resting_time)
    both = awake[pairs[:, 0]] & awake[pairs[:, 1]] if len(pairs) else np.zeros(0, bool)
    labels = contact_islands(n, pairs[both] if len(pairs) else np.zeros((0, 2), np.int64))
    least = np.full(n, np.inf)
    np.minimum.at(least, labels[awake], resting_time[awake])
    fall = awake & (least[labels] >= sleep_time)
    return fall, labels
