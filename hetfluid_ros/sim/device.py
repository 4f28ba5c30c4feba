"""Device selection: 'auto' means the first CUDA device when there is one, else the CPU."""

from __future__ import annotations

import warp as wp

wp.config.quiet = True


def resolve_device(name: str = "auto") -> str:
    """Return a Warp device name for ``auto`` | ``cpu`` | ``cuda`` | ``cuda:N``; ValueError if absent."""
    wp.init()
    if name == "auto":
        return "cuda:0" if wp.get_cuda_device_count() > 0 else "cpu"
    if name == "cpu" or name.startswith("cuda"):
        try:
            return str(wp.get_device(name))
        except Exception:
            pass
    known = ", ".join(str(d) for d in wp.get_devices())
    raise ValueError(f"device {name!r} is not available (available: auto, {known})")
