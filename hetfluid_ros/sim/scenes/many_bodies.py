"""The built-in ``many_bodies`` scene: many small boxes, most of them flying free or asleep.

The scene the heterogeneous broad phase is meant for (issue 10's 10,000-body figure): a shallow
pool, a bed of boxes at rest on the floor away from it, and boxes thrown up from a spread of
heights and speeds, so that at any time only a few of them touch anything. Size-parameterised
by ``bodies`` = 16 s^2 (s = 25: 10,000; s = 2: 64 for the tests); the layout keeps its pitch, so
the tank grows with s while the pool stays.

- Every body: a 4 cm box of density 500 made of 2 x 2 x 2 spheres of radius 1 cm (the radius is
  fixed, so the discretisation does not follow ``spacing``).
- Bed: 4 s^2 boxes, 7 cm apart on a square grid, their bottom spheres touching the floor; they
  rest there and fall asleep after ``sleep_time`` (0.2 s here), each its own island (3 cm gaps).
- Flyers: 12 s^2 boxes in 12 layers of s x s, 12 cm apart. Layer k is thrown straight up at
  ``FLYER_SPEED`` * k / 11 m/s from 25, 35 or 45 cm (k // 4) and sits on one of the four spots of
  a 6 cm sub-lattice (k % 4), so no two flyers ever touch in flight: flyers of one spot start
  10 cm apart and the higher one is the faster. They land between 0.22 s (k = 0) and 0.91 s
  (k = 11), at 2.1 to 4.9 m/s. The flyers' square starts over the pool's corner, so that up to
  a fifth of it lies over the pool on each axis (4% of its area; its corner stays 10 cm from the
  tank's walls: 17% and 3% at s = 25): a few land on the pool walls or in the water.
- Pool: 0.6 x 0.6 x 0.1 m of water in the tank's corner behind two 16 cm walls.

Phases (576 bodies, CPU device): the bed is asleep at 0.217 s, when the first layer lands; few of
the bodies touch anything (under 10% until ~0.5 s; the benchmarks time this phase); after the
last landing up to three boxes share a spot and settle slowly: at 1.5 s 78% are awake and
touching (no body out of the tank, no energy gain, the deepest sphere overlap 0.32 radii).
"""

from __future__ import annotations

import math

BOX = 0.04  # [m] side of every box
SPHERE_RADIUS = 0.01  # [m]: 2 x 2 x 2 spheres per box
DENSITY = 500.0  # [kg/m^3]
BED_PITCH = 0.07  # [m] between bed boxes (3 cm gaps: no contact, one island each)
FLYER_PITCH = 0.12  # [m] between the flyers of one layer; the 4 spots of a cell are half of it apart
LAYERS = 12
FLYER_SPEED = 4.0  # [m/s] upward speed of the last layer
FLYER_HEIGHTS = (0.25, 0.35, 0.45)  # [m] launch heights (box centres) of layers 0-3, 4-7, 8-11
FLYER_OVER_POOL = 0.2  # fraction of the flyers' square over the pool, on each axis
POOL = 0.6  # [m] side of the pool's water
POOL_DEPTH = 0.1  # [m]
POOL_WALL = (0.04, 0.16)  # [m] thickness, height of the pool's two inner walls
GAP = 0.2  # [m] between the flyers' area and the bed
TANK_HEIGHT = 0.6  # [m] bounces stay far below it
SLEEP_TIME = 0.2  # [s] the bed is asleep from ~0.2 s on: warm-ups are short
DEFAULT_BODIES = 10_000


def side_of(bodies: int) -> int:
    """s for ``bodies`` = 16 s^2; ValueError naming the nearest valid counts otherwise."""
    s = math.isqrt(max(int(bodies), 0) // 16)
    if isinstance(bodies, bool) or int(bodies) != bodies or bodies < 16 or 16 * s * s != bodies:
        near = sorted({16 * max(s, 1) ** 2, 16 * (s + 1) ** 2})
        raise ValueError(f"many_bodies: bodies must be 16 s^2 (bed 4 s^2 + 12 layers of s^2), e.g. "
                         f"{' or '.join(str(n) for n in near)}; got {bodies!r}")
    return s


def scene_data(bodies: int = DEFAULT_BODIES) -> dict:
    """The scene as a YAML-shaped mapping (what a scene file would hold), ``bodies`` = 16 s^2."""
    s = side_of(bodies)
    box = {"shape": "box", "size": [BOX] * 3, "density": DENSITY, "sphere_radius": SPHERE_RADIUS}
    flyer_span = s * FLYER_PITCH
    origin = max(0.1, POOL - FLYER_OVER_POOL * flyer_span)  # [m] x and y of the first flyer
    bed_x = origin + flyer_span + GAP
    bed_span = 2 * s * BED_PITCH
    length = bed_x + bed_span + 0.1
    width = max(origin + flyer_span, 0.1 + bed_span) + 0.15
    wall, wall_h = POOL_WALL
    layers = []
    for k in range(LAYERS):
        spot = (0.5 * FLYER_PITCH * (k % 2), 0.5 * FLYER_PITCH * (k // 2 % 2))
        position = [round(origin + spot[0], 6), round(origin + spot[1], 6), FLYER_HEIGHTS[k // 4]]
        speed = round(FLYER_SPEED * k / (LAYERS - 1), 6)
        layers.append(dict(box, name=f"flyer{k:02d}", position=position, linear_velocity=[0.0, 0.0, speed],
                           grid={"count": [s, s, 1], "spacing": [FLYER_PITCH, FLYER_PITCH, 1.0]}))
    return {
        "name": "many_bodies",
        "description": f"{bodies} boxes of 8 spheres: a bed of {4 * s * s} asleep on the floor, {12 * s * s} "
                       "thrown up in 12 layers landing over 0.9 s, a 0.6 m pool",
        "duration": 1.5,
        "parameters": {"spacing": 0.02, "eos": "tait", "viscosity": 0.5, "sleep_time": SLEEP_TIME},
        "fluid": [{"box": {"lo": [0.0, 0.0, 0.0], "hi": [POOL, POOL, POOL_DEPTH]}}],
        "static": [
            {"tank": {"name": "tank", "lo": [0.0, 0.0, 0.0], "hi": [round(length, 6), round(width, 6), TANK_HEIGHT],
                      "open_top": True}},
            {"box": {"name": "pool_wall_x", "lo": [POOL, 0.0, 0.0], "hi": [POOL + wall, POOL + wall, wall_h]}},
            {"box": {"name": "pool_wall_y", "lo": [0.0, POOL, 0.0], "hi": [POOL, POOL + wall, wall_h]}},
        ],
        "bodies": [dict(box, name="bed", position=[round(bed_x, 6), 0.1, 0.5 * BOX],
                        grid={"count": [2 * s, 2 * s, 1], "spacing": [BED_PITCH, BED_PITCH, 1.0]})] + layers,
    }


def bed_count(bodies: int) -> int:
    """How many of ``bodies`` lie in the bed (the first of them, in body order)."""
    return 4 * side_of(bodies) ** 2


def scene(bodies: int = DEFAULT_BODIES, **parameters):
    """The many_bodies Scene with ``bodies`` = 16 s^2; ``parameters`` override the solver's."""
    from importlib import resources
    from pathlib import Path

    from . import parse_scene

    root = Path(str(resources.files(__package__)))
    return parse_scene(scene_data(bodies), f"many_bodies bodies={bodies}", root, parameters)
