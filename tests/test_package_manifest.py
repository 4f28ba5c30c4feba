"""package.xml and setup.py declare every package the code imports (a rosdep or pip user gets them all)."""

import ast
import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# Python packages that are not ROS packages: module -> (rosdep key in package.xml or None, PyPI name)
NON_ROS = {
    "numpy": ("python3-numpy", "numpy"), "yaml": ("python3-yaml", "PyYAML"),
    "trimesh": ("python3-trimesh-pip", "trimesh"), "matplotlib": ("python3-matplotlib", "matplotlib"),
    "mpl_toolkits": ("python3-matplotlib", "matplotlib"), "warp": (None, "warp-lang"), "numba": (None, "numba"), "mcap": (None, "mcap"),
    "zstandard": (None, "zstandard"), "lz4": (None, "mcap"),  # lz4 comes with mcap
}


def imported_modules() -> set[str]:
    names = set()
    for path in [*(REPO / "hetfluid_ros").rglob("*.py"), *(REPO / "launch").glob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names - set(sys.stdlib_module_names) - {"hetfluid_ros"}


def test_every_import_is_declared():
    xml = (REPO / "package.xml").read_text()
    depends = set(re.findall(r"<exec_depend>([^<]+)</exec_depend>", re.sub(r"<!--.*?-->", "", xml, flags=re.S)))
    pip_comment = " ".join(c for c in re.findall(r"<!--(.*?)-->", xml, flags=re.S) if "pip installs" in c)
    setup = (REPO / "setup.py").read_text()
    modules = imported_modules()
    assert {"rclpy", "numpy", "warp", "nav_msgs", "simulation_interfaces"} <= modules  # the scan sees them
    for module in sorted(modules):
        if module in NON_ROS:
            key, dist = NON_ROS[module]
            assert (key in depends) if key else (dist in pip_comment), f"{module}: not in package.xml"
            assert f'"{dist}>=' in setup, f"{module}: {dist} is not in setup.py's requirements"
        else:  # a ROS package: its name is its rosdep key
            assert module in depends, (f"package.xml lacks <exec_depend>{module}</exec_depend> (a non-ROS package: "
                                       "add it to NON_ROS with its rosdep key or pip name)")
    # and nothing is declared that the code does not use (test tools aside)
    ros_declared = {d for d in depends if not d.startswith("python3-")}
    assert ros_declared <= modules, f"declared but never imported: {sorted(ros_declared - modules)}"
