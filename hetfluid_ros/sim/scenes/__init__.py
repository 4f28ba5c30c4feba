"""Scene files: a documented YAML format (see docs/scene_format.md) and the built-in scenes.

A scene names fluid blocks, static geometry and solver parameters. Every error names the bad
field by its path (``static[1].tank.lo``), and unknown keys are errors, not silent fallbacks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from ..config import ConfigError, SolverConfig
from ..model import ModelBuilder

BUILTIN_SCENES = ("hydrostatic", "dam_break", "demo")


class SceneError(ValueError):
    """A scene file is missing, unparsable, or has a bad field (the message names it)."""


@dataclass
class Scene:
    """A parsed, validated scene, ready to become a model."""

    name: str
    description: str
    duration: float
    config: SolverConfig
    fluid: list = field(default_factory=list)
    static: list = field(default_factory=list)
    source: str = ""
    raw: dict = field(default_factory=dict)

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
        return b

    def finalize(self, device="cpu"):
        return self.builder().finalize(device)


def load_scene(name_or_path: str, overrides: Mapping[str, Any] | None = None) -> Scene:
    """Load a built-in scene by name or a YAML file by path; ``overrides`` replace parameters."""
    if name_or_path in BUILTIN_SCENES:
        text = resources.files(__package__).joinpath(f"{name_or_path}.yaml").read_text()
        source, base = f"builtin:{name_or_path}", Path.cwd()
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise SceneError(f"scene {name_or_path!r}: not a built-in scene ({', '.join(BUILTIN_SCENES)}) "
                             "and no such file")
        text, source, base = path.read_text(), str(path), path.parent
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise SceneError(f"{source}: not valid YAML: {exc}") from None
    return parse_scene(data, source, base, overrides)


def parse_scene(data: Any, source: str = "<scene>", base: Path | None = None,
                overrides: Mapping[str, Any] | None = None) -> Scene:
    base = base or Path.cwd()
    if not isinstance(data, dict):
        raise SceneError(f"{source}: the top level must be a mapping")
    _only(data, {"name", "description", "duration", "parameters", "fluid", "static"}, "", source)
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
        config=config, source=source, raw=data,
    )
    for k, item in enumerate(_sequence(data.get("fluid", []), "fluid", source)):
        scene.fluid.append(_fluid_item(item, f"fluid[{k}]", source))
    for k, item in enumerate(_sequence(data.get("static", []), "static", source)):
        scene.static.append(_static_item(item, f"static[{k}]", source, base))
    return scene


# -- field parsers ------------------------------------------------------------------------------
def _fluid_item(item, where, source):
    item = _mapping(item, where, source)
    _only(item, {"box", "velocity"}, where, source)
    if "box" not in item:
        raise SceneError(f"{source}: {where}: needs a 'box' with lo and hi")
    box = _mapping(item["box"], f"{where}.box", source)
    _only(box, {"lo", "hi"}, f"{where}.box", source)
    lo, hi = _box(box, f"{where}.box", source)
    return {"lo": lo, "hi": hi, "velocity": _vec(item.get("velocity", [0, 0, 0]), f"{where}.velocity", source)}


STATIC_KEYS = {
    "tank": {"name", "lo", "hi", "open_top", "thickness", "friction"},
    "box": {"name", "lo", "hi", "friction"},
    "plane": {"name", "point", "normal", "size", "friction"},
    "mesh": {"name", "file", "scale", "position", "rotation_rpy_deg", "friction"},
}


def _static_item(item, where, source, base):
    item = _mapping(item, where, source)
    if len(item) != 1 or next(iter(item)) not in STATIC_KEYS:
        raise SceneError(f"{source}: {where}: must be exactly one of {', '.join(STATIC_KEYS)}")
    kind, spec = next(iter(item.items()))
    where = f"{where}.{kind}"
    spec = _mapping(spec, where, source)
    _only(spec, STATIC_KEYS[kind], where, source)
    out = {"kind": kind, "name": str(spec.get("name", f"{kind}{where.split('[')[1].split(']')[0]}")),
           "friction": _nonneg(spec.get("friction", 1.0), f"{where}.friction", source)}
    if kind in ("tank", "box"):
        out["lo"], out["hi"] = _box(spec, where, source)
        if kind == "tank":
            out["open_top"] = bool(spec.get("open_top", True))
            t = spec.get("thickness")
            out["thickness"] = None if t is None else _positive(t, f"{where}.thickness", source)
    elif kind == "plane":
        out["point"] = _vec(_required(spec, "point", where, source), f"{where}.point", source)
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


def _load_mesh(spec, where, source, base):
    import trimesh  # local: only mesh scenes pay for the import

    path = Path(str(_required(spec, "file", where, source)))
    path = path if path.is_absolute() else base / path
    if not path.is_file():
        raise SceneError(f"{source}: {where}.file: no such mesh file {str(path)!r}")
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
    verts = verts @ _rpy_matrix(rpy).T + _vec(spec.get("position", [0, 0, 0]), f"{where}.position", source)
    return verts, np.asarray(mesh.faces, int)


def _rpy_matrix(rpy) -> np.ndarray:
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _only(mapping, allowed, where, source):
    extra = sorted(set(mapping) - set(allowed))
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
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise SceneError(f"{source}: {where}: expected [x, y, z] of finite numbers, got {value!r}")
    return arr


def _box(spec, where, source):
    lo = _vec(_required(spec, "lo", where, source), f"{where}.lo", source)
    hi = _vec(_required(spec, "hi", where, source), f"{where}.hi", source)
    if np.any(hi <= lo):
        raise SceneError(f"{source}: {where}: hi {hi.tolist()} must exceed lo {lo.tolist()} on every axis")
    return lo, hi


def _number(value, where, source) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SceneError(f"{source}: {where}: expected a finite number, got {value!r}")
    return float(value)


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
