"""Sphere-discretisation table after the paper's Figure 1: sphere count and volume error against radius.

Fills the shared teapot (scaled to height 1.58) and bunny with spheres at radii chosen as fractions
of the mesh height, and reports sphere count, volume error against each mesh's reference volume
and wall time; also the radius that gives the paper's 76 teapot spheres, and the non-watertight
Newell teapot as a robustness check. Prints Markdown and optionally writes it to a file.

    python -m hetfluid_ros.bench.discretization_table [--out docs/discretization.md] [--meshes DIR]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from hetfluid_ros.sim.rigid import spheres_from_mesh

DENSITY = 1000.0  # [kg/m^3]; volumes and counts do not depend on it
TEAPOT_HEIGHT = 1.58  # [m], as the issue gives it
PAPER_TEAPOT_SPHERES = 76  # the paper's simulations (section 6)
PAPER_FIGURE_1 = ((0.3, 7337), (0.5, 2674), (0.9, 600), (1.0, 668))  # (radius, spheres), own scale
RADIUS_FRACTIONS = (0.2, 0.1, 0.05, 0.025, 0.0125, 0.00625)  # radius / mesh height
PAPER_COUNT_SEARCH = np.geomspace(0.07, 0.16, 181)  # radius / height scanned for 76 spheres
REFERENCE_FRACTION = 1.0 / 512.0  # radius / height of the fine lattice: teapot enclosed volume
ROTATION_SEEDS = (1, 2, 3)  # random orientations for the hidden-pocket check, at twice REFERENCE_FRACTION
DEFAULT_MESHES = Path(__file__).resolve().parents[1] / "sim" / "scenes" / "meshes"  # shipped with the package
UP_AXIS = 1  # both meshes are +y up; "height" is their extent along y


@dataclass(frozen=True)
class Row:
    """One line of the table."""

    mesh: str
    radius: float  # [m]
    fraction: float  # radius / mesh height
    count: int
    volume: float  # [m^3]
    error: float  # volume / reference - 1
    seconds: float  # best wall time of spheres_from_mesh on a loaded mesh [s]


def load_mesh(path: Path, height: float | None = None) -> trimesh.Trimesh:
    """The mesh, uniformly scaled so its extent along y is ``height`` [m] (unscaled if None)."""
    mesh = trimesh.load(path, force="mesh")
    if height is not None:
        mesh.apply_scale(height / mesh.extents[UP_AXIS])
    return mesh


def best_seconds(call, repeats: int = 3) -> float:
    """Shortest wall time of ``repeats`` calls [s] (the first also warms caches)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return min(times)


def discretization_row(name: str, mesh: trimesh.Trimesh, fraction: float, reference: float) -> Row:
    """Fill ``mesh`` at radius = fraction * height and compare its volume with ``reference`` [m^3]."""
    radius = fraction * mesh.extents[UP_AXIS]
    spheres = spheres_from_mesh(mesh, radius, DENSITY)
    seconds = best_seconds(lambda: spheres_from_mesh(mesh, radius, DENSITY))
    return Row(name, radius, fraction, spheres.sphere_count, spheres.volume, spheres.volume / reference - 1, seconds)


def fraction_for_count(mesh: trimesh.Trimesh, target: int) -> float:
    """The scanned radius / height whose sphere count is closest to ``target`` (larger radius on ties)."""
    height = mesh.extents[UP_AXIS]
    counts = [spheres_from_mesh(mesh, f * height, DENSITY).sphere_count for f in PAPER_COUNT_SEARCH]
    misses = np.abs(np.array(counts) - target)
    return float(PAPER_COUNT_SEARCH[np.flatnonzero(misses == misses.min())[-1]])


def enclosed_volume(mesh: trimesh.Trimesh, radius: float) -> float:
    """Volume [m^3] the spheres of ``radius`` [m] filling ``mesh`` stand for."""
    return spheres_from_mesh(mesh, radius, DENSITY).volume


def rotated(mesh: trimesh.Trimesh, seed: int) -> trimesh.Trimesh:
    """A copy of ``mesh`` turned by a random rotation."""
    turned = mesh.copy()
    rotation = trimesh.transformations.random_rotation_matrix(np.random.default_rng(seed).random(3))
    turned.apply_transform(rotation)
    return turned


def open_edge_count(mesh: trimesh.Trimesh) -> int:
    """Edges used by exactly one triangle (vertices merged by position)."""
    _, uses = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    return int(np.count_nonzero(uses == 1))


def table(rows: list[Row], reference_name: str) -> list[str]:
    lines = [
        f"| mesh | radius r [m] | r / height | spheres | volume [m^3] | error vs {reference_name} | time [ms] |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        lines.append(
            f"| {row.mesh} | {row.radius:.4f} | {row.fraction:.4f} | {row.count} | {row.volume:.4f} "
            f"| {100 * row.error:+.2f} % | {1000 * row.seconds:.1f} |"
        )
    return lines


def build_report(meshes: Path) -> str:
    """Compute every number and return the Markdown document."""
    teapot = load_mesh(meshes / "teapot.obj", TEAPOT_HEIGHT)
    bunny = load_mesh(meshes / "bunny_lowres.obj")
    newell = load_mesh(meshes / "teapot_newell_original.obj", TEAPOT_HEIGHT)

    fine_radius = REFERENCE_FRACTION * TEAPOT_HEIGHT
    teapot_reference = enclosed_volume(teapot, fine_radius)
    teapot_coarser = enclosed_volume(teapot, 2 * fine_radius)
    rotated_volumes = [enclosed_volume(rotated(teapot, seed), 2 * fine_radius) for seed in ROTATION_SEEDS]
    bunny_fine = enclosed_volume(bunny, REFERENCE_FRACTION * bunny.extents[UP_AXIS])
    paper_fraction = fraction_for_count(teapot, PAPER_TEAPOT_SPHERES)

    teapot_rows = [
        discretization_row("teapot", teapot, f, teapot_reference)
        for f in sorted({*RADIUS_FRACTIONS, paper_fraction}, reverse=True)
    ]
    bunny_rows = [discretization_row("bunny", bunny, f, bunny.volume) for f in RADIUS_FRACTIONS]
    newell_rows = [discretization_row("Newell teapot", newell, f, teapot_reference) for f in RADIUS_FRACTIONS[1:4]]

    spread = max(abs(v / teapot_coarser - 1) for v in rotated_volumes)
    paper_r2 = ", ".join(
        f"{PAPER_FIGURE_1[0][1] * (PAPER_FIGURE_1[0][0] / r) ** 2:.0f} (paper {n})" for r, n in PAPER_FIGURE_1[1:]
    )
    cpu = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    text = f"""# Rigid-body discretisation into equal-radius spheres

Generated by `python -m hetfluid_ros.bench.discretization_table --out docs/discretization.md`
(code: `hetfluid_ros/sim/rigid/discretize.py`, `mass.py`). Re-run it after changing the method.

## Method

A body becomes the spheres of radius r centred on the points of a cubic lattice of spacing 2r
that lie inside the solid; **each sphere stands for one lattice cell of volume (2r)^3**, so the
represented volume is `count * (2r)^3` and mass, centre of mass and inertia are those of these
solid cubes (each cube's own inertia `m (2r)^2 / 6` plus the parallel-axis term). The lattice is
centred on the body's bounding box, with round(extent / 2r) points across each extent: a box whose
sides are whole multiples of 2r is represented exactly (count, volume and inertia). Sphere centres
are returned in the body frame (origin at the centre of mass, axes of the mesh). A body too small
or thin for any lattice point still gets one sphere at its surface centroid.

**Inside test (depth peeling along three axes).** As in the paper's modified depth peeling, all
lattice lines parallel to x, to y and to z are intersected with the triangles (entry/exit
crossings along parallel rays). A lattice point is solid when, along each of its three lines, it
lies between the first entry and the last exit, i.e. rays from it in all six axis directions hit
the surface. Lines through vertices or edges are resolved by symbolic perturbation with edges in
canonical order, so every crossing is counted exactly once.

**Cavity rule.** Whatever the outer surface encloses is solid. The shared teapot is a hollow shell
(wall ~0.02, material volume {teapot.volume:.4f} m^3) whose cavity is not even sealed: its hollow
spout connects the cavity to the outside. A topological flood fill from outside therefore leaks
into the pot once 2r is smaller than the spout bore (one tried during development lost the cavity
at 2r <= 0.05 m); the outermost-crossing rule does not, and fills the pot, the hollow handle and
the spout bore. Concave pockets seen along an
axis stay empty (the handle hole). A pocket hidden from all six axis directions would be filled:
for the teapot, filling it in {len(ROTATION_SEEDS)} random orientations (r = height/256) changes the volume by at most
{100 * spread:.2f} %, and for the bunny the rule reproduces the exact mesh volume (below), so neither
has such pockets to speak of.

**Meshes that are not watertight** are filled robustly, not rejected: only the outermost crossings
of each line matter, so open seams, holes inside the body, parts that merely touch, duplicate
vertices and inconsistent winding change nothing. A hole in the outer surface leaves empty exactly
the lattice lines through it (an open cup stays a cup). `MeshError` is raised for a missing or
unreadable file, a mesh without triangles, non-finite vertices, bad face indices and flat meshes.

## Reference volumes

* **Teapot** (watertight, hollow; scaled uniformly to height {TEAPOT_HEIGHT} m along +y): the volume
  enclosed by its outer surface, computed with the same rule on a fine lattice, r = height/512:
  **{teapot_reference:.4f} m^3** (r = height/256 gives {teapot_coarser:.4f}, and
  {", ".join(f"{v:.4f}" for v in rotated_volumes)} in random orientations). Its divergence-theorem volume
  {teapot.volume:.4f} m^3 is the shell material only.
* **Bunny** (watertight, solid, unscaled, height {bunny.extents[UP_AXIS]:.3f} m): its divergence-theorem
  volume **{bunny.volume:.4f} m^3**; the rule gives {bunny_fine:.4f} m^3 at r = height/512.

## Sphere count and volume error against radius (cf. paper Figure 1)

Radii are fractions of the mesh height. r / height = {paper_fraction:.4f} gives the paper's
{PAPER_TEAPOT_SPHERES}-sphere teapot ({paper_fraction * TEAPOT_HEIGHT:.4f} m at height {TEAPOT_HEIGHT} m).
Time: best of 3 calls of `spheres_from_mesh` on a loaded mesh, {cpu}.

{chr(10).join(table(teapot_rows + bunny_rows, "reference"))}

The paper's Figure 1 used radii 0.3, 0.5, 0.9 and 1.0 on a teapot of unstated size. Its counts
scale as r^-2, not r^-3: from 7337 spheres at r = 0.3, r^-2 predicts {paper_r2}. So its figure
appears to cover the surface layer with spheres, while this code fills the volume (count ~ r^-3);
only the {PAPER_TEAPOT_SPHERES}-sphere teapot of its simulations is used as an anchor here.

## Non-watertight mesh: Newell's original teapot

`teapot_newell_original.obj` has {open_edge_count(newell)} open edges (spout and handle only touch the
body; the lid rim is not joined to the body rim). Scaled to height {TEAPOT_HEIGHT} m it fills to nearly the
volume of the watertight teapot, whose lid was resized by its authors, so a few percent difference is expected:

{chr(10).join(table(newell_rows, "watertight teapot"))}
"""
    return text


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", metavar="FILE", help="also write the Markdown report to FILE")
    parser.add_argument("--meshes", type=Path, default=DEFAULT_MESHES, help="folder with the meshes (default: the ones shipped with the package)")
    args = parser.parse_args(argv)
    report = build_report(args.meshes)
    print(report)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
