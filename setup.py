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
        ("share/" + PACKAGE + "/bags", glob("bags/*.mcap")),
        ("share/" + PACKAGE + "/launch", glob("launch/*.launch.py")),
    ],
    python_requires=">=3.10",
    install_requires=[
        "warp-lang==1.19.0",
        "numpy==2.4.6",
        "trimesh==5.2.4",
        "charset-normalizer==3.5.2",  # trimesh sniffs text mesh files with it (else: a confusing ImportError)
        "mcap==1.6.0",
        "zstandard==0.26.0",  # MCAP chunk compression (zstd)
        "PyYAML==6.0.4",
        "ros-jazzy-rclpy[fastrtps]==7.1.6",
        "ros-jazzy-common-interfaces==5.3.6",
    ],
    # rosbags: an independent ROS 2 bag/MCAP reader that checks our recordings decode
    # plot: figures with axis titles, legends and colour bars (the built-in plotter is the fallback)
    extras_require={"test": ["pytest==9.2.0", "rosbags==0.11.9", "hypothesis==6.170.15"],
                    "plot": ["matplotlib==3.11.2"]},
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
