from glob import glob

from setuptools import find_packages, setup

PACKAGE = "hetfluid_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[PACKAGE, PACKAGE + ".*"]),
    package_data={PACKAGE: ["sim/scenes/*.yaml", "sim/scenes/meshes/*.obj", "bench/data/*.csv",
                            "io/interfaces/share/*/msg/*"]},  # tf2_msgs/TFMessage for recordings
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/msg_docs", glob("msg_docs/*.md")),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml")),  # --params-file
        ("share/" + PACKAGE + "/rviz", glob("rviz/*.rviz")),
        ("share/" + PACKAGE + "/foxglove", glob("foxglove/*.json")),
        ("share/" + PACKAGE + "/bags", glob("bags/*.mcap")),
        ("share/" + PACKAGE + "/launch", glob("launch/*.launch.py")),
    ],
    python_requires=">=3.10",
    # compatible ranges: a system ROS or another project may pick other versions in them; `make`
    # installs the tested pins of constraints.txt
    install_requires=[
        "warp-lang>=1.19,<2",
        "numba>=0.68,<1",  # the broad phase's multicore loops (sim/broadphase_kernels.py); brings llvmlite
        "numpy>=1.26,<3",  # 1.26: Ubuntu 24.04's, which a system ROS Jazzy is built against
        "trimesh>=5.0,<6",
        "charset-normalizer>=3.0,<4",  # trimesh sniffs text mesh files with it (else: a confusing ImportError)
        "mcap>=1.2,<2",
        "zstandard>=0.22,<1",  # MCAP chunk compression (zstd)
        "PyYAML>=6.0,<7",
    ],
    extras_require={
        # ROS 2 Jazzy from PyPI, for a machine without a system ROS (a sourced ROS install has them:
        # installing them there too would give it a second rclpy)
        "ros": ["ros-jazzy-rclpy[fastrtps]>=7.1,<8", "ros-jazzy-common-interfaces>=5.3,<6"],
        # the generators that build simulation_interfaces from interfaces/ (make runs
        # interfaces/build_simulation_interfaces.sh); with the `ros` extra
        "interfaces": ["ros-jazzy-ament-cmake>=2.5,<3", "ros-jazzy-ament-cmake-ros>=0.12,<1",
                       "ros-jazzy-ament-cmake-include-directories>=2.5,<3", "ros-jazzy-ament-cmake-gmock>=2.5,<3",
                       "ros-jazzy-ament-cmake-gtest>=2.5,<3", "ros-jazzy-ament-cmake-pytest>=2.5,<3",
                       "ros-jazzy-ament-package>=0.16,<1", "ros-jazzy-python-cmake-module>=0.11,<1",
                       "catkin_pkg>=1.0,<2"],
        # rosbags: an independent ROS 2 bag/MCAP reader that checks our recordings decode;
        # colcon: tests/test_colcon_build.py builds the package the way a ROS user does;
        # pytest-xdist: `make test` runs the suite on every core (one file per worker at a time)
        "test": ["pytest>=8,<10", "pytest-xdist>=3.5,<4", "rosbags>=0.11,<0.12", "hypothesis>=6.100,<7", "colcon-core>=0.17,<1",
                 "colcon-ros>=0.5,<1"],
        # plot: figures with axis titles, legends and colour bars (the built-in plotter is the fallback)
        "plot": ["matplotlib>=3.8,<4"],
    },
    zip_safe=True,
    maintainer="hetfluid_ros developers",
    description="GPU SPH fluid + rigid-body simulation node for ROS 2 Jazzy (NVIDIA Warp).",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "hetfluid-sim = hetfluid_ros.cli.sim:main",
            "hetfluid-bench = hetfluid_ros.bench.cli:main",
            "hetfluid_node = hetfluid_ros.ros.node:main",
            "hetfluid-replay = hetfluid_ros.cli.replay:main",
            "hetfluid-render = hetfluid_ros.cli.render:main",
        ],
    },
)
