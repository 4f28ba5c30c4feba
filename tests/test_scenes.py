"""Scene files: built-ins load, and every bad field is named in the error."""

import textwrap

import numpy as np

import pytest

from hetfluid_ros.sim.config import SolverConfig, parameter_table
from hetfluid_ros.sim.scenes import BUILTIN_SCENES, SceneError, load_scene, parse_scene

MINIMAL = {"fluid": [{"box": {"lo": [0, 0, 0], "hi": [0.1, 0.1, 0.1]}}],
           "static": [{"tank": {"lo": [0, 0, 0], "hi": [0.1, 0.1, 0.2]}}]}


@pytest.mark.parametrize("name", BUILTIN_SCENES)
def test_builtin_scenes_build(name):
    scene = load_scene(name, {"spacing": 0.03})
    model = scene.finalize("cpu")
    assert (model.fluid_count > 0) == bool(scene.fluid)
    assert model.boundary_count > 0 or not scene.static


def test_yaml_file_round_trip(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(textwrap.dedent("""
        name: tiny
        duration: 0.1
        parameters: {spacing: 0.02, eos: mueller}
        fluid:
          - box: {lo: [0, 0, 0], hi: [0.1, 0.1, 0.1]}
        static:
          - plane: {point: [0.05, 0.05, 0], normal: [0, 0, 1], size: [0.4, 0.4]}
    """))
    scene = load_scene(str(path))
    assert scene.name == "tiny" and scene.config.eos == "mueller"
    assert scene.finalize("cpu").fluid_count == 125


def _with(**changes):
    data = {k: [dict(i) for i in v] for k, v in MINIMAL.items()}
    data.update(changes)
    return data


@pytest.mark.parametrize("data, field", [
    (_with(parameters={"spacing": -1}), "parameters.spacing"),
    (_with(parameters={"eos": "ideal"}), "parameters.eos"),
    (_with(parameters={"bogus": 1}), "parameters.bogus"),
    (_with(fluid=[{"box": {"lo": [0, 0], "hi": [1, 1, 1]}}]), "fluid[0].box.lo"),
    (_with(fluid=[{"box": {"lo": [0, 0, 0], "hi": [0, 1, 1]}}]), "fluid[0].box"),
    (_with(fluid=[{"box": {"lo": [0, 0, "x"], "hi": [1, 1, 1]}}]), "fluid[0].box.lo"),
    (_with(static=[{"sphere": {}}]), "static[0]"),
    (_with(static=[{"tank": {"lo": [0, 0, 0], "hi": [1, 1, 1], "colour": 3}}]), "static[0].tank.colour"),
    (_with(static=[{"plane": {"point": [0, 0, 0], "normal": [0, 0, 0], "size": [1, 1]}}]), "static[0].plane.normal"),
    (_with(static=[{"mesh": {"file": "missing.obj"}}]), "static[0].mesh.file"),
    (_with(duration=float("nan")), "duration"),
    (_with(fluid=[{"box": {"lo": [0, 0, 1e300], "hi": [1, 1, 2e300]}}]), "fluid[0].box.lo"),
    (_with(static=[{"plane": {"point": [0, -2e6, 0], "normal": [0, 0, 1], "size": [1, 1]}}]), "static[0].plane.point"),
    (_with(bodies=[{"name": "b", "shape": "sphere", "size": 0.1, "position": [0, 0, 0],
                    "grid": {"count": [2, 1, 1], "spacing": [1e300, 0, 0]}}]), "bodies[0].grid.spacing"),
    (_with(extra=1), "extra"),
])
def test_bad_fields_are_named(data, field):
    with pytest.raises(SceneError, match=field.replace("[", r"\[").replace("]", r"\]").replace(".", r"\.")):
        parse_scene(data, "test.yaml")


def test_broken_mesh_and_yaml(tmp_path):
    bad = tmp_path / "bad.obj"
    bad.write_text("this is not a mesh\n")
    with pytest.raises(SceneError, match="mesh"):
        parse_scene(_with(static=[{"mesh": {"file": str(bad)}}]), "t.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("fluid: [unclosed\n")
    with pytest.raises(SceneError, match="not valid YAML"):
        load_scene(str(broken))
    with pytest.raises(SceneError, match="no such file"):
        load_scene(str(tmp_path / "nope.yaml"))


def test_parameter_table_covers_config():
    names = {row["name"] for row in parameter_table()}
    assert names == set(SolverConfig.__dataclass_fields__)
    assert all(row["description"] for row in parameter_table())


# -- budgets: counted before anything is sampled --------------------------------------------------
HUGE = {
    "fluid box": _with(fluid=[{"box": {"lo": [0, 0, 0], "hi": [1000, 1000, 1000]}}]),
    "tank": _with(static=[{"tank": {"lo": [0, 0, 0], "hi": [100, 100, 100]}}]),
    "plane": _with(static=[{"plane": {"point": [0, 0, 0], "normal": [0, 0, 1], "size": [1e4, 1e4]}}]),
    "body grid": _with(bodies=[{"name": "b", "shape": "sphere", "size": 0.01, "position": [0, 0, 0],
                                "grid": {"count": [1000, 1000, 1000], "spacing": [1, 1, 1]}}]),
}
HUGE_FIELD = {"fluid box": "fluid[0]", "tank": "static[0].tank", "plane": "static[0].plane", "body grid": "bodies[0]"}


@pytest.mark.parametrize("case", sorted(HUGE))
def test_a_huge_scene_is_refused_before_allocating(tmp_path, case):
    import tracemalloc

    import yaml

    path = tmp_path / "huge.yaml"
    path.write_text(yaml.safe_dump(HUGE[case]))
    tracemalloc.start()
    with pytest.raises(SceneError) as exc:
        load_scene(str(path))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 4 << 20  # bytes: the request was counted, not sampled
    text = str(exc.value)
    assert text.startswith(f"{path}: {HUGE_FIELD[case]}") and ("max_particles=5,000,000" in text
                                                               or "max_bodies=10,000" in text), text


def test_the_budget_is_the_callers():
    from hetfluid_ros.sim.budget import Budget

    scene = parse_scene(MINIMAL, "t.yaml")  # 125 fluid particles, a few thousand wall samples
    assert scene.budget == Budget()
    with pytest.raises(SceneError, match="fluid"):
        parse_scene(MINIMAL, "t.yaml", budget=Budget(max_particles=100))
    with pytest.raises(SceneError, match=r"static\[0\]\.tank"):
        parse_scene(MINIMAL, "t.yaml", budget=Budget(max_particles=200))
    tight = parse_scene(MINIMAL, "t.yaml", budget=Budget(memory_headroom_mib=1e9))  # counts pass, memory does not
    with pytest.raises(SceneError, match="host RAM"):
        tight.finalize("cpu")


# -- fluid that no container holds ----------------------------------------------------------------
@pytest.mark.parametrize("name", BUILTIN_SCENES)
def test_builtin_scenes_hold_their_fluid(name):
    assert load_scene(name).warnings == []


def _warnings(fluid_lo, fluid_hi, static=(), **parameters):
    data = {"parameters": dict(spacing=0.02, **parameters), "fluid": [{"box": {"lo": fluid_lo, "hi": fluid_hi}}],
            "static": list(static)}
    return parse_scene(data, "w.yaml").warnings


def test_unheld_fluid_is_reported():
    tank = {"tank": {"lo": [0, 0, 0], "hi": [0.2, 0.2, 0.2]}}
    assert _warnings([0, 0, 0], [0.1, 0.1, 0.1], [tank]) == []
    assert _warnings([0, 0, 0.5], [0.1, 0.1, 0.6], [tank]) == []  # above an open tank: falls in
    [w] = _warnings([0.1, 0, 0], [0.3, 0.1, 0.1], [tank])  # half over the rim
    assert w == "w.yaml: fluid[0]: 125 of 250 fluid particles are in no tank and above no floor (they will fall away)"
    assert _warnings([0, 0, 0], [0.1, 0.1, 0.1]) != []  # nothing at all
    assert _warnings([0, 0, 0], [0.1, 0.1, 0.1], gravity=[0, 0, 0]) == []  # nothing falls
    closed = {"tank": {"lo": [0, 0, 0], "hi": [0.2, 0.2, 0.2], "open_top": False}}
    assert _warnings([0, 0, 0.3], [0.1, 0.1, 0.4], [closed]) != []  # above a lid is outside
    floor = {"plane": {"point": [0, 0, 0], "normal": [0, 0, 1], "size": [1, 1]}}
    wall = {"plane": {"point": [0, 0, 0], "normal": [1, 0, 0], "size": [1, 1]}}
    assert _warnings([0, 0, 0.1], [0.1, 0.1, 0.2], [floor]) == []
    assert _warnings([0, 0, 0.1], [0.1, 0.1, 0.2], [wall]) != []
    assert _warnings([0, 0, -0.2], [0.1, 0.1, -0.1], [floor]) != []  # below the floor
    table = {"box": {"lo": [0, 0, 0], "hi": [0.2, 0.2, 0.05]}}
    assert _warnings([0, 0, 0.1], [0.1, 0.1, 0.2], [table]) == []


def test_a_static_body_is_a_floor():
    data = {"parameters": {"spacing": 0.02}, "fluid": [{"box": {"lo": [-0.1, -0.1, 0.1], "hi": [0.1, 0.1, 0.2]}}],
            "bodies": [{"name": "floor", "shape": "box", "size": [0.4, 0.4, 0.05], "position": [0, 0, 0],
                        "static": True}]}
    assert parse_scene(data, "b.yaml").warnings == []
    data["bodies"][0]["static"] = False
    assert parse_scene(data, "b.yaml").warnings != []


def test_unheld_count_is_exact_on_the_lattice():
    """The run-length count equals a brute-force count over the sampled lattice."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from hetfluid_ros.sim import sampling
    from hetfluid_ros.sim.scenes import containment

    c = st.floats(-0.2, 0.2)
    box = st.tuples(st.tuples(c, c, c), st.tuples(st.floats(0.01, 0.2), st.floats(0.01, 0.2), st.floats(0.01, 0.2)))

    @settings(max_examples=60, deadline=None, database=None)
    @given(fluid=box, regions=st.lists(box, max_size=4), dx=st.sampled_from([0.01, 0.02, 0.03]))
    def check(fluid, regions, dx):
        lo = np.array(fluid[0])
        hi = lo + fluid[1]
        regions = [(np.array(a), np.array(a) + b) for a, b in regions]
        pts = sampling.fluid_box(lo, hi, dx)
        held = np.zeros(len(pts), bool)
        for rlo, rhi in regions:
            held |= np.all((pts >= rlo) & (pts <= rhi), axis=1)
        assert containment.unheld_count(lo, hi, dx, regions) == int((~held).sum())

    check()
    # a region whose face passes through a lattice plane (x = 0.01 here, up to rounding): once
    # counted 72 against the sampled 90, the two computing the coordinate in different orders
    check.hypothesis.inner_test(((0.0, 0.0, 0.0), (0.1, 0.125, 0.125)),
                                [((0.0, 0.0, 0.0), (0.125, 0.125, 0.0625)), ((0.0, 0.0, 0.0), (0.01, 0.125, 0.125))], 0.02)


def test_garbage_mesh_has_a_real_reason(tmp_path):
    bad = tmp_path / "garbage.obj"
    bad.write_bytes(b"\x00\xff not a mesh \x13" * 50)
    with pytest.raises(SceneError) as exc:
        parse_scene(_with(static=[{"mesh": {"file": str(bad)}}]), "t.yaml")
    assert "No module named" not in str(exc.value) and "static[0].mesh.file" in str(exc.value)
