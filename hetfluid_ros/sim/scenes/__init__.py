"""Scene files: a documented YAML format (see docs/scene_format.md) and the built-in scenes.

A scene names fluid blocks, static geometry and solver parameters. Every error names the bad
field by its path (``static[1].tank.lo``), and unknown keys are errors, not silent fallbacks.
A scene is counted against a :class:`~hetfluid_ros.sim.budget.Budget` while it is parsed (particles
and bodies) and when it is finalized (memory), before any lattice is sampled; fluid that no
container holds, and dynamic bodies in fluid under 'dem' coupling (no buoyancy), are reported in
:attr:`Scene.warnings` (see :mod:`.containment`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from ..budget import (FLUID_DEVICE_BYTES, FLUID_HOST_BYTES, STATIC_DEVICE_BYTES, STATIC_HOST_BYTES_PER_POINT, Budget,
                      BudgetError, box_counts, fluid_axis_count, fluid_box_count, mesh_counts, plane_counts,
                      tank_counts)
from ..config import ConfigError, SolverConfig
from ..model import TANK_FACES, ModelBuilder
from . import containment

MAX_COORDINATE = 1e6
"""[m] Farthest accepted position on any axis (device positions are float32: their step there is 6 cm)."""
BUILTIN_SCENES = ("hydrostatic", "dam_break", "demo", "floating_box", "bounce", "teapot_rain", "momentum", "stack",
                  "impact_pressure", "many_bodies")
GENERATED_SCENES = ("many_bodies",)  # built-ins made by code (sized; see .many_bodies), not read from YAML


class SceneError(ValueError):
    """A scene file is missing, unparsable, has a bad field, or is over budget (the message names it)."""


@dataclass
class Scene:
    """A parsed, validated scene, ready to become a model."""

    name: str
    description: str
    duration: float
    config: SolverConfig
    fluid: list = field(default_factory=list)
    static: list = field(default_factory=list)
    bodies: list = field(default_factory=list)  # rigid.BodySpec
    probes: list = field(default_factory=list)  # {"kind": "pressure"|"height", "name", ...}
    source: str = ""
    raw: dict = field(default_factory=dict)
    budget: Budget = field(default_factory=Budget)
    warnings: list = field(default_factory=list)  # str: fluid that no container holds, dem bodies in fluid
    domain: tuple | None = None  # (lo, hi) [m]: fluid leaving it is removed
    estimate_bytes: tuple = (0, 0)  # (host, device) bytes the model will need, from the lattice counts

    def builder(self) -> ModelBuilder:
        b = ModelBuilder(self.config)
        for item in self.fluid:
            b.add_fluid_box(item["lo"], item["hi"], item["velocity"])
        for item in self.static:
            kind = item["kind"]
            if kind == "tank":
                b.add_tank(item["lo"], item["hi"], name=item["name"], open_top=item["open_top"],
                           thickness=item["thickness"], friction=item["friction"])
            elif kind == "box":
                b.add_box(item["lo"], item["hi"], name=item["name"], friction=item["friction"])
            elif kind == "plane":
                b.add_plane(item["point"], item["normal"], item["size"], name=item["name"],
                            friction=item["friction"])
            else:
                b.add_mesh(item["vertices"], item["faces"], name=item["name"], friction=item["friction"])
        for spec in self.bodies:
            b.add_body(spec)
        for item in self.probes:
            if item["kind"] == "pressure":
                b.add_pressure_probe(item["name"], item["position"], item["radius"])
            else:
                b.add_height_gauge(item["name"], item["x"], item["y"])
        if self.domain is not None:
            b.set_domain(*self.domain)
        return b

    def finalize(self, device="cpu"):
        """The Model on ``device``; SceneError first if the estimated memory is not free."""
        try:
            self.budget.check_memory(f"{self.source}: the scene", *self.estimate_bytes, device=str(device))
        except BudgetError as exc:
            raise SceneError(str(exc)) from None
        return self.builder().finalize(device)


def load_scene(name_or_path: str, overrides: Mapping[str, Any] | None = None, budget: Budget | None = None) -> Scene:
    """Load a built-in scene by name or a YAML file by path; ``overrides`` replace parameters.

    ``budget`` (default ``Budget()``) limits its particles and bodies (SceneError past it).
    """
    if name_or_path in GENERATED_SCENES:
        from . import many_bodies

        root = resources.files(__package__)
        return parse_scene(many_bodies.scene_data(), f"builtin:{name_or_path}", Path(str(root)), overrides, budget)
    if name_or_path in BUILTIN_SCENES:
        root = resources.files(__package__)
        text = root.joinpath(f"{name_or_path}.yaml").read_text()
        source, base = f"builtin:{name_or_path}", Path(str(root))
    else:
        path = Path(name_or_path)
        if not is_file(path):
            raise SceneError(f"scene {name_or_path!r}: not a built-in scene ({', '.join(BUILTIN_SCENES)}) "
                             "and no such file")
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise SceneError(f"scene {name_or_path!r}: cannot read it: {exc}") from None
        source, base = str(path), path.parent
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise SceneError(f"{source}: not valid YAML: {exc}") from None
    return parse_scene(data, source, base, overrides, budget)


def parse_scene(data: Any, source: str = "<scene>", base: Path | None = None,
                overrides: Mapping[str, Any] | None = None, budget: Budget | None = None) -> Scene:
    """A validated Scene from parsed YAML; SceneError naming the bad field, or the item over budget."""
    base = base or Path.cwd()
    budget = budget or Budget()
    if not isinstance(data, dict):
        raise SceneError(f"{source}: the top level must be a mapping")
    _only(data, {"name", "description", "duration", "parameters", "fluid", "static", "bodies", "probes", "domain"},
          "", source)
    params = dict(_mapping(data.get("parameters", {}), "parameters", source))
    params.update(overrides or {})
    try:
        config = SolverConfig.from_mapping(params)
    except ConfigError as exc:
        raise SceneError(f"{source}: {exc}") from None
    scene = Scene(
        name=str(data.get("name", Path(source).stem)),
        description=str(data.get("description", "")),
        duration=_positive(data.get("duration", 1.0), "duration", source),
        config=config, source=source, raw=data, budget=budget,
    )
    for k, item in enumerate(_sequence(data.get("fluid", []), "fluid", source)):
        scene.fluid.append(_fluid_item(item, f"fluid[{k}]", source, config.spacing))
    for k, item in enumerate(_sequence(data.get("static", []), "static", source)):
        scene.static.append(_static_item(item, f"static[{k}]", source, base))
    names = set()
    for k, item in enumerate(_sequence(data.get("bodies", []), "bodies", source)):
        for spec in _body_items(item, f"bodies[{k}]", source, base, budget, len(scene.bodies)):
            if spec.name in names:
                raise SceneError(f"{source}: bodies[{k}].name: duplicate body name {spec.name!r}")
            names.add(spec.name)
            scene.bodies.append(spec)
    for k, item in enumerate(_sequence(data.get("probes", []), "probes", source)):
        probe = _probe_item(item, f"probes[{k}]", source)
        if probe["name"] in [p["name"] for p in scene.probes]:
            raise SceneError(f"{source}: probes[{k}].{probe['kind']}.name: duplicate probe name {probe['name']!r}")
        scene.probes.append(probe)
    if "domain" in data:
        scene.domain = _domain(data["domain"], scene.fluid, source)
    scene.estimate_bytes = _check_particle_budget(scene)
    scene.warnings = _unheld_fluid(scene) + _dem_buoyancy(scene)
    return scene


def _dem_buoyancy(scene: Scene) -> list[str]:
    """A warning where 'dem' coupling meets fluid and dynamic bodies: its bodies take no part in
    the fluid's density, so nothing builds the pressure that floats them."""
    if scene.config.coupling != "dem" or not scene.fluid or not any(not b.static for b in scene.bodies):
        return []
    return [f"{scene.source}: parameters.coupling: 'dem' bodies take no part in the fluid's density, so they get "
            "no buoyancy from its pressure: a floating box sinks 22-48% too deep (measured, docs/rigid_bodies.md); "
            "use coupling 'boundary' for floating or submerged bodies"]


def _check_particle_budget(scene: Scene) -> tuple[int, int]:
    """Check fluid and boundary counts item by item (SceneError names the item that goes over);
    returns the (host, device) bytes the model will need."""
    cfg, budget, source = scene.config, scene.budget, scene.source
    dx, h = cfg.spacing, cfg.kernel_radius
    present, host, device = 0, 0, 0
    try:
        for k, item in enumerate(scene.fluid):
            n = fluid_box_count(item["lo"], item["hi"], dx)
            budget.check_particles(f"{source}: fluid[{k}]", n, present)
            present += n
            host, device = host + FLUID_HOST_BYTES * n, device + FLUID_DEVICE_BYTES * n
        for k, item in enumerate(scene.static):
            kind = item["kind"]
            if kind == "tank":
                thickness = h if item["thickness"] is None else item["thickness"]
                built, kept = tank_counts(item["lo"], item["hi"], dx, thickness, item["open_top"])
            elif kind == "box":
                built, kept = box_counts(item["lo"], item["hi"], dx)
            elif kind == "plane":
                built, kept = plane_counts(item["size"], dx, h)
            else:
                built, kept = mesh_counts(item["vertices"], item["faces"], dx)
            # the sampler builds `built` lattice points (memory, checked at finalize) and keeps `kept`
            budget.check_particles(f"{source}: static[{k}].{kind}", kept, present)
            present += kept
            host, device = host + STATIC_HOST_BYTES_PER_POINT * built, device + STATIC_DEVICE_BYTES * kept
    except BudgetError as exc:
        raise SceneError(str(exc)) from None
    return host, device


def _unheld_fluid(scene: Scene) -> list[str]:
    """Warnings for fluid blocks that no tank or floor holds (see :mod:`.containment`)."""
    if not scene.fluid or not containment.falls(scene.config.gravity):
        return []
    regions = [containment.region_of_static(item["kind"], item, item.get("vertices")) for item in scene.static]
    regions += [containment.region_of_body(spec) for spec in scene.bodies]
    regions = [r for r in regions if r is not None]
    out = []
    for k, item in enumerate(scene.fluid):
        unheld = containment.unheld_count(item["lo"], item["hi"], scene.config.spacing, regions)
        if unheld:
            total = fluid_box_count(item["lo"], item["hi"], scene.config.spacing)
            out.append(containment.unheld_message(f"{scene.source}: fluid[{k}]", unheld, total))
    return out


# -- field parsers ------------------------------------------------------------------------------
def _domain(item, fluid: list, source) -> tuple:
    """The optional ``domain`` box; every fluid block must start inside it."""
    box = _mapping(item, "domain", source)
    _only(box, {"lo", "hi"}, "domain", source)
    lo, hi = _box(box, "domain", source)
    for k, block in enumerate(fluid):
        if np.any(block["lo"] < lo) or np.any(block["hi"] > hi):
            raise SceneError(f"{source}: fluid[{k}].box: reaches outside the domain {lo.tolist()}..{hi.tolist()} "
                             "(fluid outside it would be removed at the first frame)")
    return lo, hi


def _fluid_item(item, where, source, spacing: float):
    item = _mapping(item, where, source)
    _only(item, {"box", "velocity"}, where, source)
    if "box" not in item:
        raise SceneError(f"{source}: {where}: needs a 'box' with lo and hi")
    box = _mapping(item["box"], f"{where}.box", source)
    _only(box, {"lo", "hi"}, f"{where}.box", source)
    lo, hi = _box(box, f"{where}.box", source)
    for axis in range(3):  # the lattice fits inside the box, half a spacing from each face
        if fluid_axis_count(lo[axis], hi[axis], spacing) == 0:
            raise SceneError(f"{source}: {where}.box: {hi[axis] - lo[axis]:g} m along {'xyz'[axis]} is thinner "
                             f"than one particle spacing ({spacing:g} m), so it holds no fluid")
    return {"lo": lo, "hi": hi, "velocity": _vec(item.get("velocity", [0, 0, 0]), f"{where}.velocity", source)}


STATIC_KEYS = {
    "tank": {"name", "lo", "hi", "open_top", "thickness", "friction"},
    "box": {"name", "lo", "hi", "friction"},
    "plane": {"name", "point", "normal", "size", "friction"},
    "mesh": {"name", "file", "scale", "position", "rotation_rpy_deg", "friction"},
}


def _tagged_item(item, kinds: dict, where, source):
    """``{kind: {key: value, ...}}`` with exactly one kind of ``kinds`` and only its keys:
    (kind, spec, where of the spec)."""
    item = _mapping(item, where, source)
    if len(item) != 1 or next(iter(item)) not in kinds:
        raise SceneError(f"{source}: {where}: must be exactly one of {', '.join(kinds)}")
    kind, spec = next(iter(item.items()))
    where = f"{where}.{kind}"
    spec = _mapping(spec, where, source)
    _only(spec, kinds[kind], where, source)
    return kind, spec, where


def _static_item(item, where, source, base):
    kind, spec, where = _tagged_item(item, STATIC_KEYS, where, source)
    friction = spec.get("friction", 1.0)
    if kind == "tank" and isinstance(friction, dict):  # per face
        _only(friction, TANK_FACES, f"{where}.friction", source)
        friction = {face: _nonneg(v, f"{where}.friction.{face}", source) for face, v in friction.items()}
    else:
        friction = _nonneg(friction, f"{where}.friction", source)
    out = {"kind": kind, "name": str(spec.get("name", f"{kind}{where.split('[')[1].split(']')[0]}")),
           "friction": friction}
    if kind in ("tank", "box"):
        out["lo"], out["hi"] = _box(spec, where, source)
        if kind == "tank":
            out["open_top"] = bool(spec.get("open_top", True))
            t = spec.get("thickness")
            out["thickness"] = None if t is None else _positive(t, f"{where}.thickness", source)
    elif kind == "plane":
        out["point"] = _position(_required(spec, "point", where, source), f"{where}.point", source)
        normal = _vec(_required(spec, "normal", where, source), f"{where}.normal", source)
        if np.linalg.norm(normal) == 0:
            raise SceneError(f"{source}: {where}.normal: must be non-zero")
        out["normal"] = normal
        size = _required(spec, "size", where, source)
        if not (isinstance(size, list) and len(size) == 2):
            raise SceneError(f"{source}: {where}.size: expected [su, sv] in metres")
        out["size"] = [_positive(s, f"{where}.size", source) for s in size]
    else:
        out["vertices"], out["faces"] = _load_mesh(spec, where, source, base)
    return out


PROBE_KEYS = {"pressure": {"name", "position", "radius"}, "height": {"name", "x", "y"}}
PROBE_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")  # a ROS topic token: the node publishes on ~/probes/<name>


def _probe_item(item, where, source):
    kind, spec, where = _tagged_item(item, PROBE_KEYS, where, source)
    name = _required(spec, "name", where, source)
    if not isinstance(name, str) or not PROBE_NAME.fullmatch(name):
        raise SceneError(f"{source}: {where}.name: expected letters, digits and '_', starting with a letter "
                         f"(it names a ROS topic), got {_short(name)}")
    if kind == "pressure":
        radius = spec.get("radius")
        return {"kind": kind, "name": name,
                "position": _position(_required(spec, "position", where, source), f"{where}.position", source),
                "radius": None if radius is None else _positive(radius, f"{where}.radius", source)}
    xy = [_number(_required(spec, a, where, source), f"{where}.{a}", source) for a in ("x", "y")]
    _position(xy + [0.0], where, source)
    return {"kind": kind, "name": name, "x": xy[0], "y": xy[1]}


BODY_KEYS = {"name", "shape", "size", "mesh", "position", "orientation", "rotation_rpy_deg", "linear_velocity",
             "angular_velocity", "density", "static", "friction", "restitution", "sphere_radius", "grid"}
BODY_SIZES = {"box": 3, "sphere": 1, "cylinder": 2, "mesh": 3}


def _body_items(item, where, source, base, budget: Budget, present: int) -> list:
    """One ``bodies`` entry -> BodySpecs (several with ``grid: {count: [nx, ny, nz], spacing: [m, m, m]}``);
    ``present`` bodies come before it (the grid is counted against ``budget.max_bodies`` first)."""
    from ..rigid.spec import BodySpec

    item = _mapping(item, where, source)
    _only(item, BODY_KEYS, where, source)
    name = str(_required(item, "name", where, source))
    shape = _required(item, "shape", where, source)
    if not isinstance(shape, str) or shape not in BODY_SIZES:
        raise SceneError(f"{source}: {where}.shape: must be one of {', '.join(BODY_SIZES)}, got {shape!r}")
    size = _required(item, "size", where, source)
    size = [size] if isinstance(size, (int, float)) and not isinstance(size, bool) else size
    if shape == "mesh" and isinstance(size, list) and len(size) == 1:
        size = size * 3
    if not isinstance(size, list) or len(size) != BODY_SIZES[shape]:
        raise SceneError(f"{source}: {where}.size: shape {shape} needs {BODY_SIZES[shape]} number(s)")
    size = tuple(_positive(v, f"{where}.size", source) for v in size)
    mesh_path = None
    if shape == "mesh":
        mesh_path = Path(str(_required(item, "mesh", where, source)))
        mesh_path = mesh_path if mesh_path.is_absolute() else base / mesh_path
        if not is_file(mesh_path):
            raise SceneError(f"{source}: {where}.mesh: no such mesh file {str(mesh_path)!r}")
        mesh_path = str(mesh_path)
    elif "mesh" in item:
        raise SceneError(f"{source}: {where}.mesh: only for shape 'mesh'")
    if "orientation" in item and "rotation_rpy_deg" in item:
        raise SceneError(f"{source}: {where}: give orientation or rotation_rpy_deg, not both")
    if "orientation" in item:
        q = item["orientation"]
        if not (isinstance(q, list) and len(q) == 4):
            raise SceneError(f"{source}: {where}.orientation: expected a quaternion [x, y, z, w]")
        orientation = tuple(_number(v, f"{where}.orientation", source) for v in q)
    else:
        rpy = np.radians(_vec(item.get("rotation_rpy_deg", [0, 0, 0]), f"{where}.rotation_rpy_deg", source))
        orientation = _matrix_quat(_rpy_matrix(rpy))
    static = item.get("static", False)
    if not isinstance(static, bool):
        raise SceneError(f"{source}: {where}.static: expected true or false, got {static!r}")
    radius = item.get("sphere_radius")
    fields = dict(
        shape=shape, size=size, mesh_path=mesh_path, orientation=orientation, static=static,
        linear_velocity=tuple(_vec(item.get("linear_velocity", [0, 0, 0]), f"{where}.linear_velocity", source)),
        angular_velocity=tuple(_vec(item.get("angular_velocity", [0, 0, 0]), f"{where}.angular_velocity", source)),
        density=_positive(item.get("density", 500.0), f"{where}.density", source),
        friction=_nonneg(item.get("friction", 0.5), f"{where}.friction", source),
        restitution=_positive(item.get("restitution", 0.5), f"{where}.restitution", source),
        sphere_radius=None if radius is None else _positive(radius, f"{where}.sphere_radius", source))
    position = _position(_required(item, "position", where, source), f"{where}.position", source)
    offsets, names = [np.zeros(3)], [name]
    count = [1, 1, 1]
    if "grid" in item:
        grid = _mapping(item["grid"], f"{where}.grid", source)
        _only(grid, {"count", "spacing"}, f"{where}.grid", source)
        count = _required(grid, "count", f"{where}.grid", source)
        if not (isinstance(count, list) and len(count) == 3 and all(isinstance(c, int) and not isinstance(c, bool)
                                                                     and 1 <= c <= 1000 for c in count)):
            raise SceneError(f"{source}: {where}.grid.count: expected [nx, ny, nz] of integers in 1..1000")
    try:  # before the grid is built: 1000^3 bodies would be gigabytes of specs
        budget.check_bodies(f"{source}: {where}", present + math.prod(count))
    except BudgetError as exc:
        raise SceneError(str(exc)) from None
    if "grid" in item:
        step = _vec(_required(grid, "spacing", f"{where}.grid", source), f"{where}.grid.spacing", source)
        idx = np.stack(np.meshgrid(*[np.arange(c) for c in count], indexing="ij"), -1).reshape(-1, 3)
        with np.errstate(over="ignore"):  # an absurd spacing overflows to inf: refused just below
            offsets = idx * step
            farthest = float(np.abs(position + offsets).max())
        if not farthest <= MAX_COORDINATE:
            raise SceneError(f"{source}: {where}.grid.spacing: the grid reaches {farthest:g} m from the origin, "
                             f"farther than {MAX_COORDINATE:g} m")
        offsets = list(offsets)
        names = [f"{name}_{k:04d}" for k in range(len(idx))]
    out = []
    for nm, off in zip(names, offsets):
        try:
            out.append(BodySpec(name=nm, position=tuple(position + off), **fields))
        except ValueError as exc:
            raise SceneError(f"{source}: {where}.{exc}") from None
    return out


def _matrix_quat(m) -> tuple:
    """Rotation matrix -> unit quaternion (x, y, z, w)."""
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = (0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s)
    return tuple(float(v) for v in q)


def is_file(path: Path) -> bool:
    """Whether ``path`` names a readable file; False (not an OSError) for names the file system
    refuses, such as one too long."""
    try:
        return path.is_file()
    except OSError:
        return False


def _load_mesh(spec, where, source, base):
    import trimesh  # local: only mesh scenes pay for the import

    path = Path(str(_required(spec, "file", where, source)))
    path = path if path.is_absolute() else base / path
    if not is_file(path):
        raise SceneError(f"{source}: {where}.file: no such mesh file {str(path)[:200]!r}")
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as exc:  # trimesh raises many types for broken files
        raise SceneError(f"{source}: {where}.file: cannot read mesh {str(path)!r}: {exc}") from None
    if not hasattr(mesh, "faces") or len(mesh.faces) == 0:
        raise SceneError(f"{source}: {where}.file: {str(path)!r} contains no triangles")
    scale = spec.get("scale", 1.0)
    scale = np.full(3, _positive(scale, f"{where}.scale", source)) if not isinstance(scale, list) \
        else np.array([_positive(s, f"{where}.scale", source) for s in scale])
    if scale.shape != (3,):
        raise SceneError(f"{source}: {where}.scale: one number or three")
    rpy = np.radians(_vec(spec.get("rotation_rpy_deg", [0, 0, 0]), f"{where}.rotation_rpy_deg", source))
    verts = np.asarray(mesh.vertices, float) * scale
    verts = verts @ _rpy_matrix(rpy).T + _position(spec.get("position", [0, 0, 0]), f"{where}.position", source)
    if not np.all(np.isfinite(verts)) or np.any(np.abs(verts) > MAX_COORDINATE):
        raise SceneError(f"{source}: {where}.file: {str(path)!r} has vertices that are not finite or farther than "
                         f"{MAX_COORDINATE:g} m from the origin (check scale and position)")
    return verts, np.asarray(mesh.faces, int)


def _rpy_matrix(rpy) -> np.ndarray:
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _only(mapping, allowed, where, source):
    extra = sorted(set(mapping) - set(allowed), key=str)  # keys may be numbers or null in YAML
    if extra:
        prefix = f"{where}." if where else ""
        raise SceneError(f"{source}: {prefix}{extra[0]}: unknown key (allowed: {', '.join(sorted(allowed))})")


def _required(spec, key, where, source):
    if key not in spec:
        raise SceneError(f"{source}: {where}.{key}: required")
    return spec[key]


def _mapping(value, where, source) -> dict:
    if not isinstance(value, dict):
        raise SceneError(f"{source}: {where}: expected a mapping, got {type(value).__name__}")
    return value


def _sequence(value, where, source) -> list:
    if not isinstance(value, list):
        raise SceneError(f"{source}: {where}: expected a list, got {type(value).__name__}")
    return value


def _vec(value, where, source) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):  # OverflowError: an integer beyond the float range
        arr = None
    if arr is None or arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise SceneError(f"{source}: {where}: expected [x, y, z] of finite numbers, got {_short(value)}")
    return arr


def _position(value, where, source) -> np.ndarray:
    """A point [m] within MAX_COORDINATE of the origin on every axis."""
    arr = _vec(value, where, source)
    if np.any(np.abs(arr) > MAX_COORDINATE):
        raise SceneError(f"{source}: {where}: {arr.tolist()} is farther than {MAX_COORDINATE:g} m from the origin "
                         "(float32 device positions cannot resolve the lattice there)")
    return arr


def _box(spec, where, source):
    lo = _position(_required(spec, "lo", where, source), f"{where}.lo", source)
    hi = _position(_required(spec, "hi", where, source), f"{where}.hi", source)
    if np.any(hi <= lo):
        raise SceneError(f"{source}: {where}: hi {hi.tolist()} must exceed lo {lo.tolist()} on every axis")
    return lo, hi


def _number(value, where, source) -> float:
    number = None
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        try:
            number = float(value)
        except OverflowError:  # an integer beyond the float range
            pass
    if number is None or not math.isfinite(number):
        raise SceneError(f"{source}: {where}: expected a finite number, got {_short(value)}")
    return number


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _positive(value, where, source) -> float:
    v = _number(value, where, source)
    if v <= 0:
        raise SceneError(f"{source}: {where}: must be positive, got {v:g}")
    return v


def _nonneg(value, where, source) -> float:
    v = _number(value, where, source)
    if v < 0:
        raise SceneError(f"{source}: {where}: must be >= 0, got {v:g}")
    return v
