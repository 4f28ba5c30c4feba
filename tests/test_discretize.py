"""Sphere discretisation of meshes and primitives, and the mass properties of sphere sets."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from hetfluid_ros.sim.rigid import (
    MeshError,
    lattice_mass_properties,
    spheres_from_box,
    spheres_from_cylinder,
    spheres_from_mesh,
    spheres_from_shape,
    spheres_from_sphere,
)

MESHES = Path(__file__).resolve().parents[1] / "hetfluid_ros" / "sim" / "scenes" / "meshes"  # shipped: never skipped
TEAPOT_HEIGHT = 1.58  # [m], extent along +y of teapot.obj
TEAPOT_CAVITY_POINT = (0.0, 0.2, 0.0)  # inside the pot, between walls at x = +-0.82 [m]
TEAPOT_HANDLE_HOLE_POINT = (-1.05, 0.4, 0.0)  # between handle (x < -1.28) and body (x > -0.83) [m]
DENSITY = 1000.0  # [kg/m^3]


def shipped_mesh(name: str) -> trimesh.Trimesh:
    return trimesh.load(MESHES / name, force="mesh")


@pytest.fixture(scope="module")
def teapot():
    return shipped_mesh("teapot.obj")


def covers(spheres, point) -> bool:
    """Whether ``point`` [m, source frame] lies in the lattice cell of some sphere."""
    centers = spheres.centers + spheres.com_in_source
    return bool(np.any(np.max(np.abs(centers - np.asarray(point)), axis=1) <= spheres.radius))


def box_inertia(mass, size):
    a, b, c = size
    return np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) * mass / 12.0


# -- primitives and mass properties ---------------------------------------------------------------


def test_box_of_whole_cells_is_exact():
    size, radius = (1.0, 0.6, 0.4), 0.05
    spheres = spheres_from_box(size, radius, DENSITY)
    assert spheres.sphere_count == 10 * 6 * 4
    assert spheres.centers.shape == (240, 3) and spheres.centers.dtype == np.float64
    assert spheres.volume == pytest.approx(0.24)
    assert spheres.mass == pytest.approx(DENSITY * 0.24)
    np.testing.assert_allclose(spheres.com_in_source, 0.0, atol=1e-12)
    np.testing.assert_allclose(spheres.inertia, box_inertia(spheres.mass, size), rtol=1e-9, atol=1e-9)


def test_box_of_partial_cells_is_close():
    size = (1.03, 0.57, 0.42)
    spheres = spheres_from_box(size, 0.01, DENSITY)  # each extent off by at most one half cell
    analytic_mass = DENSITY * np.prod(size)
    assert spheres.mass == pytest.approx(analytic_mass, rel=0.05)
    np.testing.assert_allclose(np.diag(spheres.inertia), np.diag(box_inertia(analytic_mass, size)), rtol=0.05)


@pytest.mark.parametrize("fraction, tolerance", [(0.1, 0.08), (0.05, 0.02), (0.025, 0.01)])
def test_sphere_volume_and_inertia_converge(fraction, tolerance):
    ball = 0.5
    spheres = spheres_from_sphere(ball, fraction * ball, DENSITY)
    assert spheres.volume == pytest.approx(4.0 / 3.0 * math.pi * ball**3, rel=tolerance)
    np.testing.assert_allclose(spheres.inertia, 0.4 * spheres.mass * ball**2 * np.eye(3), rtol=2 * tolerance, atol=1e-9)


@pytest.mark.parametrize("fraction, tolerance", [(0.1, 0.08), (0.05, 0.03), (0.025, 0.01)])
def test_cylinder_volume_and_inertia_converge(fraction, tolerance):
    cyl_radius, height = 0.3, 0.8
    spheres = spheres_from_cylinder(cyl_radius, height, fraction * cyl_radius, DENSITY)
    assert spheres.volume == pytest.approx(math.pi * cyl_radius**2 * height, rel=tolerance)
    m = spheres.mass
    expected = np.diag([m * (3 * cyl_radius**2 + height**2) / 12] * 2 + [m * cyl_radius**2 / 2])
    np.testing.assert_allclose(spheres.inertia, expected, rtol=2 * tolerance, atol=1e-9)


def test_mass_properties_parallel_axis():
    props = lattice_mass_properties([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], radius=0.5, density=2.0)
    assert props.mass == pytest.approx(4.0)  # two unit cubes of density 2
    np.testing.assert_allclose(props.com, [0.5, 0.0, 0.0])
    own = 4.0 / 6.0  # m side^2 / 6
    np.testing.assert_allclose(np.diag(props.inertia), [own, own + 1.0, own + 1.0])


def test_sphere_set_is_in_body_frame_and_read_only():
    spheres = spheres_from_cylinder(0.2, 0.5, 0.05, DENSITY)
    np.testing.assert_allclose(spheres.centers.mean(axis=0), 0.0, atol=1e-12)
    with pytest.raises(ValueError):
        spheres.centers[0, 0] = 1.0


def test_tiny_body_gets_one_sphere_at_its_centroid():
    tiny = trimesh.creation.box((0.01, 0.01, 0.01))
    tiny.apply_translation((5.0, -2.0, 1.0))
    spheres = spheres_from_mesh(tiny, 0.1, DENSITY)
    assert spheres.sphere_count == 1
    np.testing.assert_allclose(spheres.com_in_source, (5.0, -2.0, 1.0), atol=1e-9)
    assert spheres.volume == pytest.approx(0.2**3)
    assert spheres_from_sphere(0.01, 0.1, DENSITY).sphere_count == 1


def test_dispatcher_matches_direct_calls_and_names_bad_parameters():
    direct = spheres_from_cylinder(0.3, 0.2, 0.05, DENSITY)
    dispatched = spheres_from_shape("cylinder", 0.05, DENSITY, cyl_radius=0.3, height=0.2)
    np.testing.assert_array_equal(direct.centers, dispatched.centers)
    with pytest.raises(ValueError, match="cone"):
        spheres_from_shape("cone", 0.05, DENSITY)
    with pytest.raises(ValueError, match="size"):
        spheres_from_shape("box", 0.05, DENSITY)
    with pytest.raises(ValueError, match="sise"):
        spheres_from_shape("box", 0.05, DENSITY, size=1.0, sise=2.0)


# -- meshes -----------------------------------------------------------------------------------------


def test_box_mesh_equals_box_primitive_wherever_it_sits():
    size = (1.0, 0.6, 0.4)
    primitive = spheres_from_box(size, 0.05, DENSITY)
    mesh = trimesh.creation.box(size)
    mesh.apply_translation((3.0, -1.0, 2.0))
    spheres = spheres_from_mesh(mesh, 0.05, DENSITY)
    assert spheres.sphere_count == primitive.sphere_count
    np.testing.assert_allclose(spheres.inertia, primitive.inertia, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(spheres.com_in_source, (3.0, -1.0, 2.0), atol=1e-9)


def test_scale_is_applied_per_axis():
    scaled = spheres_from_mesh(trimesh.creation.box((1.0, 1.0, 1.0)), 0.05, DENSITY, scale=(2.0, 1.0, 0.5))
    assert scaled.sphere_count == spheres_from_box((2.0, 1.0, 0.5), 0.05, DENSITY).sphere_count


def test_rotated_box_volume():
    mesh = trimesh.creation.box((1.0, 0.6, 0.4))
    mesh.apply_transform(trimesh.transformations.rotation_matrix(0.3, (1.0, 1.0, 0.0)))
    assert spheres_from_mesh(mesh, 0.02, DENSITY).volume == pytest.approx(0.24, rel=0.02)


def test_lattice_lines_through_vertices_and_edges_count_once():
    # octahedron |x|+|y|+|z| <= 1 on a 9-point lattice: lines run through its vertices and edges
    vertices = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    faces = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    radius = 1.0 / 9.0
    grid = (np.arange(9) - 4) * 2 * radius
    taxicab = np.abs(np.stack(np.meshgrid(grid, grid, grid, indexing="ij"))).sum(axis=0)
    solid = spheres_from_mesh(trimesh.Trimesh(vertices, faces, process=False), radius, DENSITY)
    assert np.sum(taxicab <= 1 - 1e-9) <= solid.sphere_count <= np.sum(taxicab <= 1 + 1e-9)
    soup = trimesh.Trimesh(vertices[np.array(faces).ravel()], np.arange(24).reshape(8, 3), process=False)
    assert spheres_from_mesh(soup, radius, DENSITY).sphere_count == solid.sphere_count


def test_hollow_teapot_is_filled(teapot):
    spheres = spheres_from_mesh(teapot, 0.025, DENSITY)
    assert spheres.volume > 10 * teapot.volume  # the shell material is only 0.22 m^3
    assert spheres.volume == pytest.approx(2.93, rel=0.03)  # enclosed by the outer surface
    assert covers(spheres, TEAPOT_CAVITY_POINT)
    assert not covers(spheres, TEAPOT_HANDLE_HOLE_POINT)


def test_teapot_paper_count_and_speed(teapot):
    start = time.perf_counter()
    paper = spheres_from_mesh(teapot, 0.111 * TEAPOT_HEIGHT, DENSITY)
    fine = spheres_from_mesh(teapot, 0.025 * TEAPOT_HEIGHT, DENSITY)
    elapsed = time.perf_counter() - start
    assert 65 <= paper.sphere_count <= 90  # the paper's 76
    assert 4000 <= fine.sphere_count <= 12000
    assert elapsed < 2.0


@pytest.mark.parametrize("fraction, tolerance", [(0.05, 0.10), (0.025, 0.02)])
def test_bunny_volume(fraction, tolerance):
    bunny = shipped_mesh("bunny_lowres.obj")
    spheres = spheres_from_mesh(bunny, fraction * bunny.extents[1], DENSITY)
    assert spheres.volume == pytest.approx(bunny.volume, rel=tolerance)


def test_open_newell_teapot_is_filled_robustly(teapot):
    newell = shipped_mesh("teapot_newell_original.obj")
    assert not newell.is_watertight
    factor = TEAPOT_HEIGHT / newell.extents[1]
    spheres = spheres_from_mesh(newell, 0.025, DENSITY, scale=factor)
    watertight = spheres_from_mesh(teapot, 0.025, DENSITY)
    assert spheres.volume == pytest.approx(watertight.volume, rel=0.10)  # same design, resized lid
    assert covers(spheres, np.array([0.0, 1.2, 0.0]) * factor)  # inside its pot


def test_open_cup_stays_open():
    cup = trimesh.creation.box((1.0, 1.0, 1.0))
    cup.update_faces(cup.face_normals[:, 2] < 0.5)  # remove the top: an open box
    spheres = spheres_from_mesh(cup, 0.05, DENSITY)
    assert spheres.sphere_count < 0.1 * 10**3


# -- bad input -------------------------------------------------------------------------------------


def test_missing_file_names_the_path(tmp_path):
    path = tmp_path / "no_such_mesh.obj"
    with pytest.raises(MeshError, match="no_such_mesh.obj"):
        spheres_from_mesh(path, 0.1, DENSITY)


@pytest.mark.parametrize(
    "name, content, problem",
    [
        ("garbage.obj", b"this is not a mesh\n", "empty"),
        ("garbage.stl", bytes(range(256)) * 12, "cannot read|empty"),
        ("garbage.xyzq", b"1 2 3\n", "cannot read"),
        ("nan.obj", b"v 0 0 0\nv 1 0 0\nv nan 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n", "non-finite"),
        ("flat.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "flat"),
    ],
)
def test_unusable_file_raises_mesh_error(tmp_path, name, content, problem):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(MeshError, match=problem) as caught:
        spheres_from_mesh(str(path), 0.1, DENSITY)
    assert name in str(caught.value)


@pytest.mark.parametrize(
    "field, kwargs",
    [
        ("radius", dict(radius=float("nan"))),
        ("radius", dict(radius=-0.1)),
        ("radius", dict(radius=True)),
        ("density", dict(density=float("inf"))),
        ("density", dict(density="heavy")),
        ("scale", dict(scale=(1.0, 0.0, 1.0))),
        ("scale", dict(scale=(1.0, 1.0))),
        ("max_spheres", dict(max_spheres=0)),
        ("max_spheres", dict(max_spheres=2.5)),
    ],
)
def test_invalid_argument_names_the_field(field, kwargs):
    arguments = dict(source=trimesh.creation.box((1.0, 1.0, 1.0)), radius=0.1, density=DENSITY) | kwargs
    with pytest.raises(ValueError, match=field):
        spheres_from_mesh(**arguments)


def test_invalid_primitive_dimensions_name_the_field():
    with pytest.raises(ValueError, match="size"):
        spheres_from_box((1.0, -1.0, 1.0), 0.1, DENSITY)
    with pytest.raises(ValueError, match="sphere_radius"):
        spheres_from_sphere(float("nan"), 0.1, DENSITY)
    with pytest.raises(ValueError, match="height"):
        spheres_from_cylinder(0.3, 0.0, 0.1, DENSITY)


def test_max_spheres_exceeded_reports_count_and_limit():
    with pytest.raises(ValueError, match=r"needs 1000 spheres, more than max_spheres=999"):
        spheres_from_box((1.0, 1.0, 1.0), 0.05, DENSITY, max_spheres=999)
    assert spheres_from_box((1.0, 1.0, 1.0), 0.05, DENSITY, max_spheres=1000).sphere_count == 1000


def test_tiny_radius_is_refused_before_allocating(teapot):
    start = time.perf_counter()
    with pytest.raises(ValueError, match="radius"):
        spheres_from_mesh(teapot, 1e-5, DENSITY, max_spheres=1000)
    assert time.perf_counter() - start < 0.5
