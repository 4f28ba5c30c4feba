"""Scene files: built-ins load, and every bad field is named in the error."""

import textwrap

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
