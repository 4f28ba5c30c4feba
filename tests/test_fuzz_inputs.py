"""Property-based fuzzing of the two ways users feed the simulation: ROS markers and scene files.

Random input may only ever end in a result or a rejection with a reason (RequestError,
SceneError, or a RequestResult that says why), never another exception, and a rejected request
never changes the world. Each example is cheap: parsing, a budget check, at most a tiny fluid box
or a small body; no stepping.
"""

import copy
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from geometry_msgs.msg import Point, Pose, Quaternion, Vector3
from std_msgs.msg import Empty, Header
from visualization_msgs.msg import Marker, MarkerArray

from hetfluid_ros.ros import marker_parsing as mp
from hetfluid_ros.ros.runner import FLUID_ADD, RESET, SPAWN, RequestResult, SimRunner, build_world
from hetfluid_ros.sim.budget import Budget
from hetfluid_ros.sim.config import parameter_table
from hetfluid_ros.sim.scenes import BUILTIN_SCENES, Scene, SceneError, load_scene, many_bodies, parse_scene
from test_node_requests import TEAPOT, TINY_SCENE

FUZZ = settings(max_examples=100, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
# the strategies need the path when the module is imported: one fixed file, rewritten, never piling up
GARBAGE = Path(tempfile.gettempdir()) / "hetfluid_fuzz_garbage.obj"
GARBAGE.write_bytes(b"\x00\xff not a mesh \x13" * 50)
INT32 = st.integers(-2**31, 2**31 - 1)


# -- markers ------------------------------------------------------------------------------------------
def any_float():
    return st.one_of(st.floats(-0.5, 0.5), st.floats(allow_nan=True, allow_infinity=True),
                     st.sampled_from([0.0, -0.0, 1e-300, 1e300, -1e300, math.nan, math.inf]))


def scale_float():
    return st.one_of(st.floats(0.005, 0.25), st.floats(allow_nan=True, allow_infinity=True),
                     st.sampled_from([0.0, -1.0, 1e-12, 20.0, 1000.0, 1e300]))


value_text = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                       st.sampled_from(["nan", "inf", "-inf", "1e308", "1e999", "true", "false", "maybe", "", "=", "0x10"]),
                       st.text(max_size=6))
key_value = st.tuples(st.sampled_from(list(mp.BODY_KEYS) + ["mass", "", "vx "]), value_text).map(lambda kv: "=".join(kv))
wild_text = st.one_of(st.text(max_size=30), st.lists(key_value, max_size=4).map(" ".join))
GOOD_VALUES = {"density": st.floats(100, 2000), "friction": st.floats(0, 1), "restitution": st.floats(0.1, 1),
               "static": st.sampled_from(["true", "false", "1", "no"]), "sphere_radius": st.floats(0.01, 0.04),
               **{k: st.floats(-1, 1) for k in ("vx", "vy", "vz", "wx", "wy", "wz")}}
mesh_uri = st.one_of(st.sampled_from(["", "file://" + str(TEAPOT), str(TEAPOT), "file:///nonexistent/x.obj",
                                      "package://hetfluid_ros/hetfluid_ros/sim/scenes/meshes/teapot.obj",
                                      "package://no_such_package/x.obj", "package://", "http://example.com/x.obj",
                                      "file://" + str(Path(TEAPOT).parent), "file://%00", "file://\x00",
                                      "file://" + str(GARBAGE)]), st.text(max_size=20))
WILD = {"frame": st.one_of(st.sampled_from(["", "map", "/world/"]), st.text(max_size=8)), "ns": st.text(max_size=8),
        "id": INT32, "type": INT32, "action": INT32, "pos": st.tuples(any_float(), any_float(), any_float()),
        "quat": st.tuples(any_float(), any_float(), any_float(), any_float()),
        "scale": st.tuples(scale_float(), scale_float(), scale_float()), "text": wild_text, "mesh": mesh_uri}


@st.composite
def good_text(draw, keys):
    chosen = draw(st.lists(st.sampled_from(sorted(keys)), unique=True, max_size=3))
    sep = draw(st.sampled_from([" ", ", ", ";"]))
    return sep.join(f"{k}={draw(GOOD_VALUES[k])}" for k in chosen)


@st.composite
def markers(draw, keys=mp.BODY_KEYS, types=(Marker.CUBE, Marker.SPHERE, Marker.CYLINDER, Marker.MESH_RESOURCE)):
    """A request that would be accepted, with 0-3 of its fields replaced by wild values (so that the
    wild value is what the parser has to judge, not the first bad field it meets)."""
    side = draw(st.floats(0.02, 0.2))
    uniform = draw(st.booleans())
    f = {"frame": draw(st.sampled_from(["world", "/world"])), "ns": draw(st.sampled_from(["a", "b", "fuzz"])),
         "id": draw(st.integers(0, 3)),
         "type": draw(st.sampled_from(types)),
         "action": draw(st.sampled_from([Marker.ADD] * 6 + [Marker.DELETE, Marker.DELETEALL])),
         "pos": (draw(st.floats(0.05, 0.35)), draw(st.floats(0.05, 0.25)), draw(st.floats(0.05, 0.4))),
         "quat": draw(st.sampled_from([(0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, -1.0), (0.0, 0.0, 0.38268, 0.92388)])),
         "scale": (side, side, side) if uniform else tuple(draw(st.floats(0.02, 0.2)) for _ in range(3)),
         "text": draw(good_text(keys)), "mesh": "file://" + str(TEAPOT)}
    if f["type"] == Marker.MESH_RESOURCE:
        f["scale"] = (0.02, 0.02, 0.02)
    for name in draw(st.sets(st.sampled_from(sorted(WILD)), max_size=3)):
        f[name] = draw(WILD[name])
    q = f["quat"]
    return Marker(header=Header(frame_id=f["frame"]), ns=f["ns"], id=f["id"], type=f["type"], action=f["action"],
                  pose=Pose(position=Point(x=f["pos"][0], y=f["pos"][1], z=f["pos"][2]),
                            orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])),
                  scale=Vector3(x=f["scale"][0], y=f["scale"][1], z=f["scale"][2]), text=f["text"],
                  mesh_resource=f["mesh"])


@FUZZ
@given(m=markers())
def test_marker_parsing_returns_a_request_or_a_reason(m):
    for parse, kind in ((mp.parse_spawn_marker, mp.SpawnRequest), (mp.parse_fluid_marker, mp.FluidBoxRequest)):
        try:
            req = parse(m, "world")
        except mp.RequestError as exc:
            assert str(exc)
        else:
            assert isinstance(req, kind)
            if isinstance(req, mp.FluidBoxRequest):
                assert all(math.isfinite(v) for v in (*req.lo, *req.hi, *req.velocity))


@pytest.fixture(scope="module")
def runner(tmp_path_factory):
    path = tmp_path_factory.mktemp("fuzz_scene") / "tiny.yaml"
    path.write_text(TINY_SCENE)
    scene = load_scene(str(path))
    probe = build_world(scene, "cpu")
    present = probe.state.count + probe.model.boundary_count
    # a tight budget keeps every accepted example small (a few thousand particles, a few small bodies)
    return SimRunner(build_world(scene, "cpu", 800, Budget(max_particles=present + 3000, max_bodies=4)), "world")


def _world_state(w):
    return w.state.count, w.positions().tobytes(), w.velocities().tobytes(), w.body_names()


def _check_results(runner, results, before):
    assert results and all(isinstance(r, RequestResult) and r.reason for r in results)
    # "failed: <type>" marks an exception the parsers and the world did not name: none may occur
    assert not any(r.reason.startswith("failed:") for r in results), [r.reason for r in results]
    if not any(r.accepted for r in results):
        assert _world_state(runner.world) == before
    else:
        runner.world.reset()  # back to the tiny scene for the next example


@FUZZ
@given(ms=st.lists(markers(), min_size=1, max_size=3))
def test_random_spawn_requests_never_raise(runner, ms):
    before = _world_state(runner.world)
    _check_results(runner, runner.apply(SPAWN, MarkerArray(markers=ms)), before)


@FUZZ
@given(m=markers(keys=mp.FLUID_KEYS, types=(Marker.CUBE,)))
def test_random_fluid_requests_never_raise(runner, m):
    before = _world_state(runner.world)
    _check_results(runner, runner.apply(FLUID_ADD, m), before)


@pytest.mark.parametrize("kind", [SPAWN, FLUID_ADD, "teleport"])
@pytest.mark.parametrize("msg", [None, 3, "cube", Empty(), Marker(), MarkerArray()])
def test_wrong_message_types_are_rejected(runner, kind, msg):
    before = _world_state(runner.world)
    results = runner.apply(kind, msg)
    if kind == SPAWN and isinstance(msg, MarkerArray):
        assert results == []  # nothing asked, nothing done
    else:
        assert results and not any(r.accepted for r in results) and all(r.reason for r in results)
    assert _world_state(runner.world) == before


def test_a_reset_message_of_any_type_resets(runner):
    [r] = runner.apply(RESET, None)
    assert r.accepted


# -- scene files --------------------------------------------------------------------------------------
EXTREMES = [10**400, -10**400, 2**64, -2**63, 0, -1, 1e308, -1e308, 5e-324, "", "nan", "1e999", "0x10", "~"]
scalar = st.one_of(st.none(), st.booleans(), st.integers(), any_float(), st.text(max_size=8), st.sampled_from(EXTREMES))
junk = st.recursive(scalar, lambda kids: st.one_of(st.lists(kids, max_size=4),
                                                   st.dictionaries(st.one_of(st.text(max_size=6), st.integers()),
                                                                   kids, max_size=3)), max_leaves=12)
vec3 = st.one_of(st.lists(st.floats(-0.3, 0.3), min_size=3, max_size=3), st.lists(any_float(), max_size=4),
                 st.lists(scalar, min_size=3, max_size=3), junk)
box = st.fixed_dictionaries({"lo": vec3, "hi": vec3})
PARAMS = [row["name"] for row in parameter_table()]
parameters = st.dictionaries(st.one_of(st.sampled_from(PARAMS), st.text(max_size=6)),
                             st.one_of(scalar, vec3, st.sampled_from(["tait", "mueller", "dem", "gpu_all"])), max_size=4)
fluid_item = st.one_of(st.fixed_dictionaries({"box": box}, optional={"velocity": vec3}), junk)
mesh_file = st.one_of(st.sampled_from([str(TEAPOT), str(GARBAGE), "missing.obj", ""]), junk)
static_item = st.one_of(
    st.fixed_dictionaries({"tank": st.fixed_dictionaries({"lo": vec3, "hi": vec3},
                                                         optional={"open_top": scalar, "thickness": scalar})}),
    st.fixed_dictionaries({"box": box}),
    st.fixed_dictionaries({"plane": st.fixed_dictionaries({"point": vec3, "normal": vec3, "size": junk})}),
    st.fixed_dictionaries({"mesh": st.fixed_dictionaries({"file": mesh_file}, optional={"scale": scalar,
                                                                                         "position": vec3})}),
    junk)
body_item = st.one_of(st.fixed_dictionaries(
    {"name": st.one_of(st.text(max_size=6), scalar), "shape": st.one_of(st.sampled_from(["box", "sphere", "cylinder",
                                                                                      "mesh"]), scalar),
     "size": st.one_of(st.lists(st.floats(0.01, 0.1), min_size=1, max_size=3), junk), "position": vec3},
    optional={"mesh": mesh_file, "static": scalar, "density": scalar, "orientation": junk, "sphere_radius": scalar,
              "grid": st.fixed_dictionaries({"count": junk, "spacing": vec3})}), junk)
scenes = st.one_of(junk, st.fixed_dictionaries({}, optional={
    "name": scalar, "duration": scalar, "parameters": st.one_of(parameters, junk),
    "fluid": st.one_of(st.lists(fluid_item, max_size=3), junk), "static": st.one_of(st.lists(static_item, max_size=3),
                                                                                    junk),
    "bodies": st.one_of(st.lists(body_item, max_size=2), junk)}))


SCENES_DIR = Path(TEAPOT).parent.parent
MESH_SCENE = {"parameters": {"spacing": 0.03},
              "fluid": [{"box": {"lo": [0, 0, 0.2], "hi": [0.1, 0.1, 0.3]}, "velocity": [0, 0, -1]}],
              "static": [{"mesh": {"file": "meshes/teapot.obj", "scale": 0.05, "position": [0, 0, 0]}},
                         {"plane": {"point": [0, 0, 0], "normal": [0, 0, 1], "size": [1, 1]}},
                         {"box": {"lo": [0.2, 0, 0], "hi": [0.3, 0.1, 0.1]}}],
              "bodies": [{"name": "can", "shape": "cylinder", "size": [0.03, 0.1], "position": [0, 0, 0.5],
                          "orientation": [0, 0, 0, 1], "static": True}]}
# many_bodies at its smallest: the default 10,000 bodies make each parse 0.4 s
BASES = [load_scene(name).raw for name in BUILTIN_SCENES if name != "many_bodies"] + [MESH_SCENE,
                                                                                    many_bodies.scene_data(16)]


def _paths(obj, prefix=()):
    """Every key path into a parsed YAML document (mappings and lists)."""
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for key, value in items:
        yield prefix + (key,)
        yield from _paths(value, prefix + (key,))


@st.composite
def mutated_scenes(draw):
    """A valid scene with 1-3 fields replaced by junk, removed, or joined by an unknown key: each
    mutation gets past the fields before it, which pure junk rarely does."""
    doc = copy.deepcopy(draw(st.sampled_from(BASES)))
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(list(_paths(doc)) or [()]))
        parent = doc
        for key in path[:-1]:
            parent = parent[key]
        how = draw(st.sampled_from(["replace", "replace", "replace", "delete", "add"]))
        if not path or how == "add":
            target = parent if isinstance(parent, dict) else doc
            target[draw(st.one_of(st.text(max_size=6), st.integers()))] = draw(scalar)
        elif how == "delete":
            del parent[path[-1]]
        else:
            parent[path[-1]] = draw(st.one_of(scalar, vec3, junk))
    return doc


@settings(max_examples=300, deadline=None, database=None)  # ~3 ms each
@given(data=st.one_of(mutated_scenes(), mutated_scenes(), scenes))
def test_random_scenes_parse_or_name_the_problem(data):
    try:
        scene = parse_scene(data, "fuzz.yaml", SCENES_DIR)
    except SceneError as exc:
        assert str(exc).startswith("fuzz.yaml"), str(exc)
        return
    assert isinstance(scene, Scene) and all(isinstance(w, str) for w in scene.warnings)
    host, device = scene.estimate_bytes
    if host + device < 8 << 20:  # small enough to build: the builder may refuse, with a reason
        try:
            model = scene.finalize("cpu")
        except ValueError as exc:
            assert str(exc)
        else:
            # floor(extent / dx) per axis: the lattice fits inside each block (docs/scene_format.md)
            assert model.fluid_count == sum(np.prod(np.floor((f["hi"] - f["lo"]) / scene.config.spacing + 1e-3))
                                            for f in scene.fluid)


@FUZZ
@given(text=st.one_of(st.text(max_size=200), scenes.map(lambda d: yaml.safe_dump(d, allow_unicode=True)),
                      st.binary(max_size=60).map(lambda b: b.decode("latin-1"))))
def test_random_yaml_files_load_or_name_the_problem(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("yaml") / "fuzz.yaml"
    path.write_text(text, encoding="utf-8", errors="surrogateescape")
    try:
        assert isinstance(load_scene(str(path)), Scene)
    except SceneError as exc:
        assert str(exc)


def test_undecodable_scene_file_names_the_problem(tmp_path):
    path = tmp_path / "binary.yaml"
    path.write_bytes(b"\xff\xfe\x00garbage\x80")
    with pytest.raises(SceneError, match="binary.yaml"):
        load_scene(str(path))
