"""Which fluid no container holds, so that a scene or a fluid request can warn before it runs.

A fluid particle is *held* when, with gravity pointing down (-z), something stops its fall:

* a tank: inside its inner footprint (x, y), at or above its inner floor (and below the lid of
  a closed tank);
* a floor: above the lowest point of an upward-facing static plane (normal within 60 degrees of
  +z), a static box, a static mesh or a static primitive body, inside its x-y footprint.

Footprints are axis-aligned bounding boxes, so a tilted plane or a bowl-shaped mesh counts as a
floor over its whole bounding box (the check errs towards silence). Static mesh *bodies* are not
considered (their extent is known only after discretisation). Without a downward gravity
component nothing falls and nothing is reported.

Counting is exact on the fluid lattice without sampling it: each axis is cut into runs of lattice
points at every region boundary, and one representative point per cell of runs is tested.
"""

from __future__ import annotations

import math

import numpy as np

from ..budget import fluid_axis_count

Region = tuple  # (lo (3,), hi (3,)): inclusive bounds [m], entries may be +-inf
MAX_CELLS = 1_000_000  # beyond this many cells of runs the count is skipped (None)
UPWARD_NZ = 0.5  # a plane whose unit normal has n_z above this is a floor


def falls(gravity) -> bool:
    """Whether fluid falls along -z at all (the only direction the check understands)."""
    return float(np.asarray(gravity, float)[2]) < 0.0


def region_of_static(kind: str, params: dict, points: np.ndarray | None = None) -> Region | None:
    """The held region of one static item (scene item or model ``StaticObject.params``).

    ``points``: the item's vertices or samples, for meshes (their bounding box is the footprint).
    """
    inf = math.inf
    if kind == "tank":
        lo, hi = np.asarray(params["lo"], float), np.asarray(params["hi"], float)
        top = inf if params.get("open_top", True) else hi[2]
        return np.array([lo[0], lo[1], lo[2]]), np.array([hi[0], hi[1], top])
    if kind == "box":
        lo, hi = np.asarray(params["lo"], float), np.asarray(params["hi"], float)
        return lo.copy(), np.array([hi[0], hi[1], inf])
    if kind == "plane":
        return _plane_region(params["point"], params["normal"], params["size"])
    if kind == "mesh" and points is not None and len(points):
        pts = np.asarray(points, float)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        return lo, np.array([hi[0], hi[1], inf])
    return None


def _plane_region(point, normal, size) -> Region | None:
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    if n[2] <= UPWARD_NZ:
        return None  # a wall or a ceiling holds nothing up
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])  # as sampling.plane_patch
    u = np.cross(n, helper)
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    su, sv = size
    corners = np.array([np.asarray(point, float) + a * su / 2 * u + b * sv / 2 * v
                        for a in (-1, 1) for b in (-1, 1)])
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    return lo, np.array([hi[0], hi[1], math.inf])


def region_of_body(spec) -> Region | None:
    """The held region of a static primitive body (a ``BodySpec``): its rotated bounding box as a floor."""
    if not spec.static or spec.shape == "mesh":
        return None
    half = {"box": lambda s: np.asarray(s) / 2, "sphere": lambda s: np.full(3, s[0]),
            "cylinder": lambda s: np.array([s[0], s[0], s[1] / 2])}[spec.shape](spec.size)
    x, y, z, w = spec.orientation
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                    [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                    [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    extent = np.abs(rot) @ half
    centre = np.asarray(spec.position, float)
    lo, hi = centre - extent, centre + extent
    return lo, np.array([hi[0], hi[1], math.inf])


def regions_of_model(model, body_specs=()) -> list[Region]:
    """Held regions of a finalized model's static geometry plus the given (static) bodies."""
    out = []
    for s in model.statics:
        pts = model.boundary_positions_host[s.first:s.first + s.count] if s.kind == "mesh" else None
        out.append(region_of_static(s.kind, s.params, pts))
    out += [region_of_body(spec) for spec in body_specs]
    return [r for r in out if r is not None]


def unheld_count(lo, hi, spacing: float, regions: list[Region]) -> int | None:
    """Lattice points of the fluid box [lo, hi] (``sampling.fluid_box``) in no held region.

    None when the regions cut the box into more than :data:`MAX_CELLS` cells (not counted).
    """
    box_lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    counts = [fluid_axis_count(box_lo[k], hi[k], spacing) for k in range(3)]
    if 0 in counts:
        return 0
    # the lattice is centred in the box: point i sits at lo + (i + 0.5) * dx from this lo
    lo = box_lo + 0.5 * (hi - box_lo - np.array(counts) * spacing)
    box_hi = lo + np.array(counts) * spacing
    near = [r for r in regions if np.all(r[0] <= box_hi) and np.all(r[1] >= lo)]
    if not near:
        return math.prod(counts)
    reps, lengths = [], []
    for k in range(3):
        cuts = {0, counts[k]}
        for rlo, rhi in near:
            # lattice point i sits at lo + (i + 0.5) * dx: cut at the first index >= rlo and > rhi
            first_in, last_in = (rlo[k] - lo[k]) / spacing - 0.5, (rhi[k] - lo[k]) / spacing - 0.5
            for cut in (math.ceil(first_in) if math.isfinite(first_in) else None,
                        math.floor(last_in) + 1 if math.isfinite(last_in) else None):
                if cut is not None:  # the points next to a boundary become runs of their own, tested
                    for c in (cut - 1, cut, cut + 1):  # exactly as sampled, whatever the rounding above
                        cuts.add(min(max(c, 0), counts[k]))
        cuts = np.array(sorted(cuts))
        # the same arithmetic as sampling.fluid_box, so a point on a region's face is in or out alike
        reps.append(0.5 * (box_lo[k] + hi[k]) + (cuts[:-1] - 0.5 * (counts[k] - 1)) * spacing)
        lengths.append(np.diff(cuts))
    if math.prod(len(r) for r in reps) > MAX_CELLS:
        return None
    pts = np.stack(np.meshgrid(*reps, indexing="ij"), axis=-1).reshape(-1, 3)
    weight = np.einsum("i,j,k->ijk", *lengths).reshape(-1)
    held = np.zeros(len(pts), bool)
    for rlo, rhi in near:
        held |= np.all((pts >= rlo) & (pts <= rhi), axis=1)
    return int(weight[~held].sum())


def unheld_message(what: str, unheld: int, total: int) -> str:
    return (f"{what}: {unheld:,} of {total:,} fluid particles are in no tank and above no floor "
            "(they will fall away)")
