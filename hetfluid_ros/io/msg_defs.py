"""Message type names, classes and ``ros2msg`` definition texts, laid out the way rosbag2 writes them.

An MCAP schema of encoding ``ros2msg`` holds a *complete message definition*: the root type's .msg
text, then every type it depends on (recursively), each introduced by a line of 80 ``=`` and a line
``MSG: <type>``. This module reproduces rosbag2 Jazzy's ``LocalMessageDefinitionSource::get_full_text``
(rosbag2_cpp/src/rosbag2_cpp/message_definitions/local_message_definition_source.cpp) byte for byte:

- the .msg files are read unchanged from ``<prefix>/share/<pkg>/msg/<Type>.msg``;
- dependencies are the non-primitive field types found by rosbag2's own regular expression, named
  as written in the .msg file (``std_msgs/Header``) or, when unqualified (``PointField``), prefixed
  with the package of the file that uses them (``sensor_msgs/PointField``); so the separator reads
  ``MSG: std_msgs/Header``, without ``/msg/``;
- each file's dependencies are visited in sorted order, depth first, and every type is written
  once, where it is first met;
- a dependency section is ``"\\n" + "=" * 80 + "\\n" + "MSG: " + name + "\\n" + its text``.

Types the PyPI ROS set lacks but recordings need (``tf2_msgs/msg/TFMessage``) have their .msg and
type hash bundled under ``io/interfaces/share`` (searched after every installed prefix) and a
Python stand-in class (:mod:`.tf_message`) when the generated one does not import.
"""

import functools
import importlib
import json
import os
import re
import sys
from pathlib import Path

from hetfluid_ros.io import tf_message

DEFINITION_SEPARATOR = "=" * 80

# rosbag2's MSG_FIELD_TYPE_REGEX: the first token of a line, optionally followed by an array suffix.
# Without re.MULTILINE '^' only matches the text start, as in std::regex (ECMAScript); re.ASCII
# keeps '\s' to the six C whitespace characters that std::regex matches on char strings.
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+", re.ASCII)

# rosbag2's PRIMITIVE_TYPES; anything else that starts a line is a dependency.
_PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8",
    "int16", "uint16", "int32", "uint32", "int64", "uint64", "string",
})

# rosbag2's ROSBAG2_CPP_LOCAL_MESSAGE_DEFINITION_SOURCE_MAX_RECURSION_DEPTH.
_MAX_RECURSION_DEPTH = 50

_ROS_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_NAME = re.compile(rf"^({_ROS_NAME})/(?:({_ROS_NAME})/)?({_ROS_NAME})$")

BUNDLED_PREFIX = Path(__file__).resolve().parent / "interfaces"
"""Install-prefix layout (``share/<pkg>/msg``) of the interface files this package carries itself."""


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """Split ``'pkg/msg/Type'`` (or ``'pkg/Type'``, interface folder ``msg``) into its three parts."""
    match = _TYPE_NAME.match(type_name)
    if match is None:
        raise ValueError(f"type name {type_name!r} is not of the form 'pkg/msg/Type' or 'pkg/Type'")
    package, interface_folder, name = match.groups()
    return package, interface_folder or "msg", name


def canonical_type_name(type_name: str) -> str:
    """``'sensor_msgs/PointCloud2'`` -> ``'sensor_msgs/msg/PointCloud2'``, the form topics carry."""
    return "/".join(split_type_name(type_name))


def type_name_of(msg_class: type) -> str:
    """The ROS type name of a generated message class, e.g. ``'sensor_msgs/msg/PointCloud2'``."""
    # Generated classes live in '<pkg>.msg._<snake_name>'.
    package, interface_folder = msg_class.__module__.split(".")[:2]
    return f"{package}/{interface_folder}/{msg_class.__name__}"


@functools.cache
def message_class(type_name: str) -> type:
    """Import the generated Python class for ``'pkg/msg/Type'`` (rosidl_runtime_py is not needed)."""
    package, interface_folder, name = split_type_name(type_name)
    if f"{package}/{interface_folder}/{name}" == tf_message.TYPE_NAME:
        return tf_message.TFMessage  # the generated class, or the stand-in without tf2_msgs
    if interface_folder != "msg":  # names come from files: import only interface packages' msg modules
        raise LookupError(f"no Python message class for {type_name!r}: not a message type")
    try:
        module = importlib.import_module(f"{package}.{interface_folder}")
        msg_class = getattr(module, name)
    except (ImportError, AttributeError) as error:
        raise LookupError(f"no Python message class for {type_name!r}: {error}") from error
    if not hasattr(msg_class, "_TYPE_SUPPORT"):  # rosidl-generated classes carry their type support
        raise LookupError(f"no Python message class for {type_name!r}: {package}.msg.{name} is not one")
    return msg_class


def _interface_prefixes(package: str) -> list[Path]:
    """Install prefixes that may hold ``share/<package>``, in the order they are tried.

    AMENT_PREFIX_PATH first (a sourced ROS install, as ament_index would search), then the prefix
    the package's Python module was installed under (``<prefix>/lib/pythonX.Y/site-packages``,
    the layout of both /opt/ros and the PyPI wheels), then this interpreter's prefix, then the files
    bundled with this package (:data:`BUNDLED_PREFIX`).
    """
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    try:
        module_file = importlib.import_module(package).__file__
    except ImportError:
        module_file = None
    site_layout = Path(module_file).resolve().parents if module_file else ()
    if len(site_layout) > 4:
        prefixes.append(site_layout[4])
    prefixes.append(Path(sys.prefix))
    prefixes.append(BUNDLED_PREFIX)
    return prefixes


def _interface_file(type_name: str, suffix: str) -> Path:
    """Path of the installed ``<Type><suffix>`` file (``.msg`` or ``.json``) for a type name."""
    package, interface_folder, name = split_type_name(type_name)
    prefixes = _interface_prefixes(package)
    for prefix in prefixes:
        candidate = prefix / "share" / package / interface_folder / f"{name}{suffix}"
        if candidate.is_file():
            return candidate
    searched = ", ".join(str(p / "share" / package / interface_folder) for p in prefixes)
    raise LookupError(f"no {name}{suffix} for {type_name!r}; searched {searched}")


@functools.cache
def _msg_text(type_name: str) -> str:
    # newline='' keeps the file's bytes as they are, as rosbag2's ifstream read does.
    with open(_interface_file(type_name, ".msg"), encoding="utf-8", newline="") as handle:
        return handle.read()


def _msg_dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of one .msg text, sorted as rosbag2's std::set<std::string>."""
    dependencies = set()
    for match in _MSG_FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVE_TYPES:
            continue
        dependencies.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return sorted(dependencies)


@functools.cache
def _full_text_for_name(type_name: str) -> str:
    seen: set[str] = set()

    def append_recursive(name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"reached max recursion depth resolving definition of {type_name}")
        text = _msg_text(name)
        package = split_type_name(name)[0]
        for dependency in _msg_dependencies(text, package):
            if dependency not in seen:
                seen.add(dependency)
                text += f"\n{DEFINITION_SEPARATOR}\nMSG: {dependency}\n"
                text += append_recursive(dependency, depth - 1)
        return text

    return append_recursive(type_name, _MAX_RECURSION_DEPTH)


def full_text(msg_type: str | type) -> str:
    """The ``ros2msg`` complete message definition of a type name or message class (cached).

    Raises LookupError when a .msg file of the type or of one of its dependencies is not installed.
    """
    type_name = msg_type if isinstance(msg_type, str) else type_name_of(msg_type)
    return _full_text_for_name(canonical_type_name(type_name))


@functools.cache
def type_hash(msg_type: str | type) -> str:
    """The RIHS01 type description hash (``'RIHS01_<hex>'``) of a type, from its installed .json.

    rosbag2 Jazzy stores it as the channel metadata ``topic_type_hash``; '' when the .json is absent.
    """
    type_name = canonical_type_name(msg_type if isinstance(msg_type, str) else type_name_of(msg_type))
    try:
        path = _interface_file(type_name, ".json")
    except LookupError:
        return ""
    with open(path, encoding="utf-8") as handle:
        hashes = json.load(handle).get("type_hashes", [])
    return next((h["hash_string"] for h in hashes if h.get("type_name") == type_name), "")
