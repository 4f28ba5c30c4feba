"""Request budgets: particle and body counts and free memory, checked before anything is allocated.

A request (a scene, a fluid box, a body) is first *counted* arithmetically, with the same lattice
rules as :mod:`.sampling`, so a 1000 m box at 2 cm spacing is refused in microseconds instead of
asking NumPy for terabytes. Counts are checked against :class:`Budget` limits, and the estimated
bytes against the memory that is free now, minus a headroom that stays free for everything else.

Limitations: the bytes per particle are estimates (measured on the CPU device, peak RSS of
``World.add_fluid_box``: about 176 B per particle of the new total; the estimate is a little above
it), and the free memory is a snapshot: another process may take it a moment later.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .sampling import FIT_TOLERANCE

MIB = 1 << 20

# Host bytes per fluid particle while a box is added: float64 lattice and meshgrid temporaries,
# float64 concatenation of old and new positions and velocities, float32 upload copies.
FLUID_HOST_BYTES = 88
# Device bytes per fluid particle: two States (state + retry snapshot, 44 B each), the hash grid, and
# the neighbour rows (sim/neighbors.py: 52 int32 slots at h = 2 dx and two counts, 216 B).
FLUID_DEVICE_BYTES = 328
# Host bytes per lattice point a static sampler builds (float64 meshgrid + stack, masks) before it
# keeps the wall samples; device bytes per kept sample (position, friction, psi, hash).
STATIC_HOST_BYTES_PER_POINT = 64
STATIC_DEVICE_BYTES = 48
# Per body sphere (host records and device arrays, with its boundary samples), a generous bound.
SPHERE_BYTES = 256

RAISE_HINT = {
    "max_particles": "raise max_particles (node parameter budget.max_particles, hetfluid-sim --max-particles)",
    "max_bodies": "raise max_bodies (node parameter budget.max_bodies, hetfluid-sim --max-bodies)",
    "memory": "free memory, or lower the headroom (node parameter budget.memory_headroom_mib, "
              "hetfluid-sim --memory-headroom-mib)",
}


class BudgetError(ValueError):
    """A request needs more particles, bodies or memory than the budget allows (the message says
    what was requested, the limit, and how to raise it)."""


@dataclass(frozen=True)
class Budget:
    """Limits on what one simulation may hold.

    Attributes:
        max_particles: fluid particles plus static boundary samples, in total.
        max_bodies: rigid bodies (static and dynamic), in total.
        memory_headroom_mib: memory [MiB] that must stay free after a request's estimated
            allocation (host RAM, and device memory on CUDA).
    """

    max_particles: int = 5_000_000
    max_bodies: int = 10_000
    memory_headroom_mib: float = 1024.0

    def __post_init__(self):
        for name in ("max_particles", "max_bodies"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name}: must be a positive integer, got {value!r}")
        h = self.memory_headroom_mib
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not math.isfinite(h) or h < 0:
            raise ValueError(f"memory_headroom_mib: must be a finite number >= 0, got {h!r}")

    # -- checks (each raises BudgetError with the reason) ------------------------------------------
    def check_particles(self, what: str, requested: int, present: int = 0) -> None:
        """``requested`` new particles on top of ``present`` must stay within max_particles."""
        total = requested + present
        if total > self.max_particles:
            held = f" on top of the {present:,} present" if present else ""
            raise BudgetError(f"{what} needs {_count(requested)} particles{held}, more than "
                              f"max_particles={self.max_particles:,}; use a smaller region or a larger spacing, "
                              f"or {RAISE_HINT['max_particles']}")

    def check_bodies(self, what: str, total: int) -> None:
        """The body count after the request, ``total``, must stay within max_bodies."""
        if total > self.max_bodies:
            raise BudgetError(f"{what} would make {total:,} bodies, more than max_bodies={self.max_bodies:,}; "
                              f"{RAISE_HINT['max_bodies']}")

    def check_memory(self, what: str, host_bytes: float, device_bytes: float, device="cpu") -> None:
        """The estimated allocation must leave ``memory_headroom_mib`` free (skipped where the free
        memory cannot be read). On the CPU device, host and device bytes come from the same RAM."""
        headroom = self.memory_headroom_mib * MIB
        is_cuda = _is_cuda(device)
        host_need = host_bytes if is_cuda else host_bytes + device_bytes
        checks = [("host RAM", host_need, available_host_bytes())]
        if is_cuda:
            checks.append((f"{device} memory", device_bytes, device_free_bytes(device)))
        for where, need, free in checks:
            if free is not None and need + headroom > free:
                raise BudgetError(f"{what} needs about {need / MIB:,.0f} MiB of {where}, but only "
                                  f"{free / MIB:,.0f} MiB is free and {self.memory_headroom_mib:g} MiB must stay "
                                  f"free; {RAISE_HINT['memory']}")

    def check_fluid_box(self, what: str, lo, hi, spacing: float, present: int = 0, device="cpu") -> int:
        """Count and check a fluid box before sampling it; returns its particle count.

        ``present``: particles already held (fluid and boundary samples); adding a box rebuilds
        the fluid arrays at the new total, so the memory estimate covers all of them.
        """
        n = fluid_box_count(lo, hi, spacing)
        self.check_particles(what, n, present)
        total = n + present
        self.check_memory(what, FLUID_HOST_BYTES * total, FLUID_DEVICE_BYTES * total, device)
        return n


# -- lattice counts (mirror sampling.py's rules, without building anything) -------------------------
def axis_count(lo: float, hi: float, spacing: float) -> int:
    """Lattice points of the wall samplers' ``_axis_fill`` along one axis: max(1, round(extent/dx))."""
    ratio = (float(hi) - float(lo)) / float(spacing)
    if not math.isfinite(ratio):  # extents near the float range: count as "more than anything"
        return 10**300
    return max(1, int(np.round(ratio)))


def fluid_axis_count(lo: float, hi: float, spacing: float) -> int:
    """Particles of ``sampling.fluid_box`` along one axis: floor(extent/dx) (half a spacing to each face)."""
    ratio = (float(hi) - float(lo)) / float(spacing)
    if not math.isfinite(ratio):  # extents near the float range: count as "more than anything"
        return 10**300
    return max(0, int(math.floor(ratio + FIT_TOLERANCE)))


def fluid_box_count(lo, hi, spacing: float) -> int:
    """Particles ``sampling.fluid_box(lo, hi, spacing)`` would make (exact, Python int: no overflow)."""
    return math.prod(fluid_axis_count(lo[k], hi[k], spacing) for k in range(3))


def layer_count(spacing: float, thickness: float) -> int:
    """Wall layers of the static samplers (``sampling.layer_count``)."""
    return max(1, int(math.ceil(thickness / spacing - 1e-9)))


def tank_counts(lo, hi, spacing: float, thickness: float, open_top: bool) -> tuple[int, int]:
    """(lattice points built, wall samples kept) of ``sampling.tank_walls``."""
    layers = layer_count(spacing, thickness)
    inner = [axis_count(lo[k], hi[k], spacing) for k in range(3)]
    full = [n + 2 * layers for n in inner]
    full[2] -= layers if open_top else 0
    built = math.prod(full)
    return built, built - math.prod(inner)


def box_counts(lo, hi, spacing: float) -> tuple[int, int]:
    """(lattice points built, upper bound of samples kept) of ``sampling.solid_box_shell``."""
    n = math.prod(axis_count(lo[k], hi[k], spacing) for k in range(3))
    return n, n


def plane_counts(size, spacing: float, thickness: float) -> tuple[int, int]:
    """(points built, samples kept) of ``sampling.plane_patch``."""
    n = axis_count(-size[0] / 2, size[0] / 2, spacing) * axis_count(-size[1] / 2, size[1] / 2, spacing) \
        * layer_count(spacing, thickness)
    return n, n


def mesh_counts(vertices: np.ndarray, faces: np.ndarray, spacing: float) -> tuple[int, int]:
    """(points built, upper bound of samples kept) of ``sampling.mesh_surface``: per triangle,
    (c+1)(c+2)/2 barycentric points, c = ceil(longest edge / spacing)."""
    if len(faces) == 0:
        return 0, 0
    tri = vertices[faces]
    with np.errstate(over="ignore", invalid="ignore"):  # absurd scales: inf edges, capped below
        edge = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
        c = np.ceil(np.minimum(edge / spacing, 1e15))  # float: no integer overflow
    n = float(np.sum((c + 1) * (c + 2) / 2))
    return (int(n), int(n)) if math.isfinite(n) else (10**300, 10**300)


def _count(n: int) -> str:
    """A count for a message; beyond the float range (1e308) only its order of magnitude."""
    if n < 10**15:
        return f"{n:,}"
    return f"{float(n):.3g}" if n < 10**300 else f"about 1e{len(str(n)) - 1}"


# -- free memory --------------------------------------------------------------------------------------
def available_host_bytes() -> int | None:
    """RAM available to this process now [bytes]: MemAvailable, capped by a cgroup v2 limit; None
    where neither /proc/meminfo nor sysconf can tell."""
    free = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                free = int(line.split()[1]) * 1024
                break
    except (OSError, ValueError, IndexError):
        pass
    if free is None:
        try:
            free = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            return None
    try:  # a container's memory limit is lower than the host's MemAvailable
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if limit != "max":
            used = int(Path("/sys/fs/cgroup/memory.current").read_text())
            free = min(free, max(0, int(limit) - used))
    except (OSError, ValueError):
        pass
    return free


def device_free_bytes(device) -> int | None:
    """Free memory of a CUDA device [bytes] (``wp.Device.free_memory``); None if Warp cannot tell."""
    try:
        import warp as wp

        return int(wp.get_device(device).free_memory)  # CUDA: the driver's count (0 = full)
    except Exception:  # an old Warp, or no driver: skip the device check rather than guess
        return None


def _is_cuda(device) -> bool:
    return str(device).startswith("cuda")
