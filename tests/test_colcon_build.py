"""The package builds with colcon the way a ROS user builds it, and its installed node runs (``--help``).

A temporary workspace with a copy of the package's files in src/, `colcon build` (colcon-core and
colcon-ros from the test extra), then the installed console script runs from the install space,
importing the installed copy of the package (not this checkout).
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE_FILES = ("setup.py", "setup.cfg", "package.xml", "resource", "hetfluid_ros", "msg_docs", "config", "rviz",
                 "foxglove", "bags", "launch")  # what setup.py installs


def test_colcon_build_installs_a_runnable_node(tmp_path):
    colcon = shutil.which("colcon", path=str(Path(sys.executable).parent))
    if colcon is None:
        pytest.skip("colcon is not installed (pip install -e '.[test]')")
    src = tmp_path / "src" / "hetfluid_ros"
    src.mkdir(parents=True)
    for name in PACKAGE_FILES:
        copy = shutil.copytree if (REPO / name).is_dir() else shutil.copy2
        copy(REPO / name, src / name, **({"ignore": shutil.ignore_patterns("__pycache__")}
                                         if (REPO / name).is_dir() else {}))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    build = subprocess.run([colcon, "build", "--base-paths", "src", "--event-handlers", "console_direct-"],
                           cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    prefix = tmp_path / "install" / "hetfluid_ros"
    assert (prefix / "share" / "hetfluid_ros" / "package.xml").is_file()
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "hetfluid_ros").is_file()
    for shipped in ("launch/hetfluid.launch.py", "config/hetfluid.params.yaml", "rviz/hetfluid.rviz"):
        assert (prefix / "share" / "hetfluid_ros" / shipped).is_file(), shipped
    node = prefix / "lib" / "hetfluid_ros" / "hetfluid_node"  # where `ros2 run hetfluid_ros hetfluid_node` looks
    assert node.is_file() and os.access(node, os.X_OK)
    # the install space's own setup script puts its site-packages first, as `source install/setup.bash` does
    script = (f". {tmp_path / 'install' / 'local_setup.sh'} && "
              f"{sys.executable} -c 'import hetfluid_ros; print(hetfluid_ros.__file__)' && {node} --help")
    run = subprocess.run(["sh", "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    imported, _, help_text = run.stdout.partition("\n")
    assert imported.startswith(str(prefix)), imported  # the installed copy, not this checkout
    assert help_text.startswith("usage: hetfluid_node") and "mcap.path" in help_text and "solver." in help_text
