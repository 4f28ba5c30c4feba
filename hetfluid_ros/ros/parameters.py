"""The node's ROS parameters: one table (name, default, unit, range, description, read-only).

Solver parameters come from :func:`hetfluid_ros.sim.config.parameter_table` as ``solver.<name>``,
declared with the *scene's* values as defaults, so ``ros2 param get`` shows what runs. Everything
that shapes the physics (scene, device, solver, frame, broad phase, sphere budget, mcap path) is
read-only after start: changing it would need a new model, and a recording must be re-runnable
from its metadata; so are the request budgets (``budget.*``), whose rejections a resimulation must
repeat. Output rates, decimation, pacing and /clock can change while running.

Rclpy enforces the declared ranges and read-only flags itself; :func:`validate` adds the checks a
range cannot express (choices, device names) and is used by the node's on-set callback.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

from ..sim.budget import Budget
from ..sim.config import parameter_table

SOLVER_PREFIX = "solver."
SOLVER_TOP_LEVEL = ("broad_phase",)
"""Solver fields declared without the prefix (``broad_phase``, not ``solver.broad_phase``)."""
DEVICE_PATTERN = re.compile(r"^(auto|cpu|cuda(:\d+)?)$")


@dataclass(frozen=True)
class ParamDef:
    name: str
    default: Any
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    read_only: bool = False
    choices: tuple | None = None


NODE_PARAMS = (
    ParamDef("scene", "demo", "built-in scene name (hydrostatic, dam_break, demo) or a YAML scene file",
             read_only=True),
    ParamDef("device", "auto", "auto | cpu | cuda:N (auto: first CUDA device, else cpu)", read_only=True),
    ParamDef("frame_id", "world", "frame of every output and of every accepted input pose", read_only=True),
    ParamDef("publish.cloud_rate", 30.0, "~/fluid/points rate in simulated time (0 = off; capped at the frame rate)",
             "Hz", 0.0, 1000.0),
    ParamDef("publish.poses_rate", 60.0, "~/bodies/poses, ~/bodies/markers, /tf, ~/bodies/odometry, "
             "~/bodies/wrenches and ~/probes/* rate in simulated time (0 = off; capped at the frame rate)", "Hz", 0.0, 1000.0),
    ParamDef("publish.status_rate", 2.0, "~/status rate in wall time (request results are published at once)",
             "Hz", 0.01, 100.0),
    ParamDef("publish.rigid_points", False, "also publish ~/rigid/points (rigid sphere centres) at the cloud rate"),
    ParamDef("publish.cloud_decimation", 1, "publish every N-th fluid particle", "", 1, 100000),
    ParamDef("publish_clock", True, "publish /clock (simulated time, the time of every stamp) for nodes with "
             "use_sim_time"),
    ParamDef("real_time_factor", 1.0, "pace simulated time to wall time x this factor (0 = as fast as possible)",
             "", 0.0, 1000.0),
    ParamDef("duration", 0.0, "stop after this much simulated time and exit (0 = run until shut down)",
             "s", 0.0, 1e9, read_only=True),
    ParamDef("mcap.path", "", "record every output and every applied input to this MCAP file (empty = off; "
             "an existing file is refused)", read_only=True),
    ParamDef("mcap.flush_interval_s", 1.0, "longest a recorded message waits before it reaches the file: at "
             "most this much is lost if the node is killed (SIGKILL, crash); smaller compresses worse", "s",
             0.01, 3600.0, read_only=True),
    ParamDef("max_spheres_per_body", 20000, "largest sphere count one body may be discretised into "
             "(a spawn needing more is rejected)", "", 1, 10_000_000, read_only=True),
    ParamDef("start_paused", False, "start paused (use ~/pause or ~/step)", read_only=True),
    ParamDef("budget.max_particles", Budget.max_particles, "most particles (fluid plus static boundary samples) "
             "the scene and ~/fluid/add may make; a request over it is rejected before allocating", "", 1,
             2**62, read_only=True),
    ParamDef("budget.max_bodies", Budget.max_bodies, "most rigid bodies (static and dynamic) the scene and "
             "~/spawn may make", "", 1, 2**62, read_only=True),
    ParamDef("budget.memory_headroom_mib", Budget.memory_headroom_mib, "memory that must stay free after a "
             "request's estimated allocation (host RAM; device memory on CUDA)", "MiB", 0.0, 1e9, read_only=True),
)


def solver_defs(scene_config) -> list[ParamDef]:
    """``solver.<name>`` definitions with the scene's values as defaults."""
    out = []
    for row in parameter_table():
        value = getattr(scene_config, row["name"])
        unit = f" [{row['unit']}]" if row["unit"] else ""
        desc = row["description"] + unit
        if row["choices"]:
            desc += f" (one of: {', '.join(row['choices'])})"
        name = row["name"] if row["name"] in SOLVER_TOP_LEVEL else SOLVER_PREFIX + row["name"]
        out.append(ParamDef(name, list(value) if isinstance(value, tuple) else value,
                            desc, row["unit"], row["min"], row["max"], True, row["choices"]))
    return out


def descriptor(d: ParamDef) -> ParameterDescriptor:
    desc = ParameterDescriptor(name=d.name, description=d.description + (f" [{d.unit}]" if d.unit and "[" not in
                                                                           d.description else ""),
                               read_only=d.read_only)
    if isinstance(d.default, bool):
        desc.type = ParameterType.PARAMETER_BOOL
    elif isinstance(d.default, int):
        desc.type = ParameterType.PARAMETER_INTEGER
        if d.low is not None:
            desc.integer_range = [IntegerRange(from_value=int(d.low), to_value=int(d.high), step=0)]
    elif isinstance(d.default, float):
        desc.type = ParameterType.PARAMETER_DOUBLE
        if d.low is not None:
            desc.floating_point_range = [FloatingPointRange(from_value=float(d.low), to_value=float(d.high), step=0.0)]
    elif isinstance(d.default, list):
        desc.type = ParameterType.PARAMETER_DOUBLE_ARRAY
    else:
        desc.type = ParameterType.PARAMETER_STRING
        if d.choices:
            desc.additional_constraints = "one of: " + ", ".join(d.choices)
    return desc


def validate(d: ParamDef, value: Any) -> str | None:
    """The reason ``value`` is refused for parameter ``d``, or None when it is acceptable."""
    if isinstance(d.default, bool):
        return None if isinstance(value, bool) else f"{d.name}: expected true or false, got {value!r}"
    if isinstance(d.default, (int, float)) and not isinstance(d.default, bool):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"{d.name}: expected a number, got {value!r}"
        if isinstance(d.default, int) and not isinstance(value, int):
            return f"{d.name}: expected an integer, got {value!r}"
        if not math.isfinite(value):
            return f"{d.name}: must be finite, got {value!r}"
        if d.low is not None and not (d.low <= value <= d.high):
            return f"{d.name}: {value:g} is outside [{d.low:g}, {d.high:g}] {d.unit}".rstrip()
        return None
    if isinstance(d.default, list):
        try:
            vec = [float(v) for v in value]
        except (TypeError, ValueError):
            return f"{d.name}: expected {len(d.default)} numbers, got {value!r}"
        if len(vec) != len(d.default) or not all(math.isfinite(v) for v in vec):
            return f"{d.name}: expected {len(d.default)} finite numbers, got {value!r}"
        return None
    if not isinstance(value, str):
        return f"{d.name}: expected a string, got {value!r}"
    if d.choices and value not in d.choices:
        return f"{d.name}: must be one of {', '.join(d.choices)}, got {value!r}"
    if d.name == "device" and not DEVICE_PATTERN.match(value):
        return f"device: expected auto, cpu or cuda:N, got {value!r}"
    if d.name == "frame_id" and not value.strip("/"):
        return "frame_id: must not be empty"
    if d.name == "scene" and not value:
        return "scene: must not be empty"
    return None


def budget_from(values: dict[str, Any]) -> Budget:
    """The request budget from ``budget.*`` parameter values (defaults for missing ones, e.g. an old recording)."""
    d = Budget()
    return Budget(max_particles=int(values.get("budget.max_particles", d.max_particles)),
                  max_bodies=int(values.get("budget.max_bodies", d.max_bodies)),
                  memory_headroom_mib=float(values.get("budget.memory_headroom_mib", d.memory_headroom_mib)))


def solver_overrides(values: dict[str, Any]) -> dict[str, Any]:
    """{'solver.spacing': 0.02, 'broad_phase': 'gpu_all', ...} -> {'spacing': 0.02, 'broad_phase': 'gpu_all', ...}."""
    out = {}
    for name, value in values.items():
        key = name[len(SOLVER_PREFIX):] if name.startswith(SOLVER_PREFIX) else name if name in SOLVER_TOP_LEVEL \
            else None
        if key is not None:
            out[key] = list(value) if isinstance(value, (list, tuple)) or type(value).__name__ == "array" else value
    return out


def jsonable(value: Any) -> Any:
    """Parameter values as plain JSON types (rclpy returns array.array for arrays)."""
    if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
        return [jsonable(v) for v in value]
    return value


PARAMS_FILE_HEADER = """\
# hetfluid node parameters, for --params-file (ros2 run hetfluid_ros hetfluid_node --ros-args --params-file F,
# or ros2 launch hetfluid_ros hetfluid.launch.py params_file:=F). The values are the defaults; msg_docs/parameters.md
# describes each one (hetfluid_node --help lists them too). Solver parameters (solver.*, broad_phase) default to
# the scene's values; add one to override it, e.g. solver.spacing: 0.02
# Generated: python -c "from hetfluid_ros.ros.parameters import params_file_text; print(params_file_text(), end='')"
"""


def params_file_text() -> str:
    """The shipped ``config/hetfluid.params.yaml``: every node parameter at its default, with its description."""
    lines = [PARAMS_FILE_HEADER.rstrip("\n"), "/**:", "  ros__parameters:"]
    for d in NODE_PARAMS:
        v = d.default
        text = ("true" if v else "false") if isinstance(v, bool) else f'"{v}"' if isinstance(v, str) else repr(v)
        lines.append(f"    {d.name}: {text}  # {d.description}{f' [{d.unit}]' if d.unit else ''}")
    return "\n".join(lines) + "\n"


def help_text(solver_rows=None) -> str:
    """``hetfluid_node --help``: how to start it, then every parameter with its default, unit and meaning."""
    rows = parameter_table() if solver_rows is None else solver_rows
    out = ["usage: hetfluid_node [--ros-args -p NAME:=VALUE ... | --params-file FILE]",
           "       ros2 launch hetfluid_ros hetfluid.launch.py [scene:=NAME] [params_file:=FILE] [rviz:=true]",
           "",
           "The hetfluid node: SPH fluid and rigid bodies (NVIDIA Warp) as a ROS 2 service. Topics and services:",
           "msg_docs/README.md; parameters: msg_docs/parameters.md; a parameter file: config/hetfluid.params.yaml.",
           "",
           "node parameters (name, default, unit: meaning; * = read-only once running):"]
    for d in NODE_PARAMS:
        unit = f" [{d.unit}]" if d.unit else ""
        out.append(f"  {d.name}{'*' if d.read_only else ''} = {d.default!r}{unit}: {d.description}")
    out += ["", "solver parameters (read-only; defaults shown are the built-in ones, a scene sets its own):"]
    for row in rows:
        name = row["name"] if row["name"] in SOLVER_TOP_LEVEL else SOLVER_PREFIX + row["name"]
        unit = f" [{row['unit']}]" if row["unit"] else ""
        choices = f" (one of: {', '.join(row['choices'])})" if row["choices"] else ""
        out.append(f"  {name} = {row['default']!r}{unit}: {row['description']}{choices}")
    return "\n".join(out) + "\n"
