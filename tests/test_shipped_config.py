"""The shipped configuration: parameter file, RViz2 config, Foxglove layout, launch file, --help.

Each is loaded by the tool it is for where that tool exists here (rclpy reads the parameter file,
the node applies it; ``launch`` builds the launch description), and parsed and checked against
the node's real names where it does not (RViz2, Foxglove, launch_ros are not installed here).
"""

import importlib.util
import json
from pathlib import Path

import rclpy
import yaml
from rclpy.parameter import parameter_dict_from_yaml_file, parameter_value_to_python

from hetfluid_ros.io import convert
from hetfluid_ros.ros import parameters as P
from hetfluid_ros.ros.recording import default_topics
from test_node_requests import TINY_SCENE

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "config" / "hetfluid.params.yaml"
TOPICS = default_topics()


def test_the_params_file_lists_every_parameter_and_the_node_applies_it(tmp_path):
    assert PARAMS.read_text() == P.params_file_text(), "regenerate config/hetfluid.params.yaml (see its header)"
    params = parameter_dict_from_yaml_file(str(PARAMS), use_wildcard=True)
    defs = {d.name: d for d in P.NODE_PARAMS}
    assert set(params) == set(defs)
    for name, p in params.items():
        value = parameter_value_to_python(p.value)
        assert P.validate(defs[name], value) is None, name
        assert value == defs[name].default, name
    # a copy with two values changed, given to a node with --params-file: the node runs with them
    scene = tmp_path / "tiny.yaml"
    scene.write_text(TINY_SCENE)
    text = PARAMS.read_text().replace("publish.cloud_rate: 30.0", "publish.cloud_rate: 12.5")
    text = text.replace('device: "auto"', 'device: "cpu"').replace('scene: "demo"', f'scene: "{scene}"')
    text += "    use_sim_time: true\n"  # as the launch file passes it: the node follows its own /clock
    (tmp_path / "p.yaml").write_text(text)
    from hetfluid_ros.ros.node import HetfluidNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=["hetfluid_node", "--ros-args", "--params-file", str(tmp_path / "p.yaml")])
    node = HetfluidNode(context=ctx)
    try:
        assert node.get_parameter("publish.cloud_rate").value == 12.5
        assert node.get_parameter("scene").value == str(scene) and str(node.device) == "cpu"
        assert node.settings.cloud_rate == 12.5
        assert node.get_parameter("use_sim_time").value is True
    finally:
        node.stop()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_the_rviz_config_shows_the_nodes_topics_in_world():
    cfg = yaml.safe_load((ROOT / "rviz" / "hetfluid.rviz").read_text())
    vm = cfg["Visualization Manager"]
    assert vm["Global Options"]["Fixed Frame"] == "world"
    displays = {d["Class"]: d for d in vm["Displays"]}
    cloud = displays["rviz_default_plugins/PointCloud2"]
    assert cloud["Topic"]["Value"] == TOPICS["cloud"]
    assert cloud["Color Transformer"] == "Intensity" and cloud["Channel Name"] == "intensity"
    assert ("intensity", "speed") in convert.FLUID_ALIASES  # the channel it colours by is the speed
    assert cloud["Topic"]["Reliability Policy"] in ("Best Effort", "Reliable")  # both match a reliable publisher
    assert displays["rviz_default_plugins/MarkerArray"]["Topic"]["Value"] == TOPICS["markers"]
    assert displays["rviz_default_plugins/PoseArray"]["Topic"]["Value"] == TOPICS["poses"]
    assert displays["rviz_default_plugins/TF"]["Enabled"] is True and displays["rviz_default_plugins/TF"]["Show Names"]


def _panels(node):
    return [node] if isinstance(node, str) else _panels(node["first"]) + _panels(node["second"])


def test_the_foxglove_layout_names_real_topics_fields_and_status_keys():
    from hetfluid_ros.ros.runner import RateMeter

    layout = json.loads((ROOT / "foxglove" / "hetfluid_layout.json").read_text())
    panels = _panels(layout["layout"])
    assert set(panels) == set(layout["configById"])
    three_d = layout["configById"]["3D!hetfluid"]
    assert three_d["followTf"] == "world"
    topics = three_d["topics"]
    for key in ("cloud", "markers", "poses"):
        assert topics[TOPICS[key]]["visible"] is True, key
    assert topics[TOPICS["cloud"]]["colorField"] in convert.FLUID_FIELDS
    assert three_d["scene"]["transforms"]["showLabel"] is True  # body frames from /tf, with their names
    rates = RateMeter().take()
    plots = [layout["configById"][p] for p in panels if p.startswith("Plot!")]
    assert {"Plot!steps", "Plot!probes"} <= {p for p in panels if p.startswith("Plot!")}
    for plot in plots:
        assert plot["title"] and "[" in plot["title"]  # what and in which unit
        for path in plot["paths"]:
            topic = path["value"].split(".")[0]
            assert topic == TOPICS["status"] or topic.startswith("/hetfluid/probes/") or topic == "/hetfluid/bodies/wrenches"
            if topic == TOPICS["status"]:
                key = path["value"].split('key=="')[1].split('"')[0]
                assert key in rates, key  # a key ~/status really carries


def _launch_module():
    spec = importlib.util.spec_from_file_location("hetfluid_launch", ROOT / "launch" / "hetfluid.launch.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_launch_file_declares_its_arguments_and_builds_the_node_parameters():
    launch_file = _launch_module()  # importable without ROS launch: its logic is tested here either way
    assert {"namespace", "params_file", "use_sim_time", "rviz", "scene", "mcap_path"} <= set(launch_file.ARGS)
    params_file, overrides = launch_file.node_parameters({"use_sim_time": "true", "scene": "dam_break",
                                                         "real_time_factor": "0", "publish_clock": "false"})
    assert Path(params_file).resolve() == PARAMS.resolve()  # the shipped file by default
    assert overrides == {"use_sim_time": True, "scene": "dam_break", "real_time_factor": 0.0,
                         "publish_clock": False}  # typed, and only what was given
    assert launch_file.node_parameters({"params_file": "/x.yaml", "use_sim_time": "false"}) == \
        ["/x.yaml", {"use_sim_time": False}]
    assert Path(launch_file.share_file("rviz", "hetfluid.rviz")).is_file()
    if importlib.util.find_spec("launch_ros") is not None:  # a ROS install: the launch description itself
        from launch import LaunchContext

        description = launch_file.generate_launch_description()
        declared = {a.name: a for a in description.get_launch_arguments()}
        assert set(declared) == set(launch_file.ARGS)
        ctx = LaunchContext()
        for name, arg in declared.items():
            ctx.launch_configurations[name] = arg.default_value[0].text if arg.default_value else ""
        ctx.launch_configurations["rviz"] = "true"
        actions = launch_file._launch_setup(ctx)
        assert [a.node_executable for a in actions] == ["hetfluid_node", "rviz2"]


def test_help_prints_the_parameters_and_exits_without_starting(capsys):
    from hetfluid_ros.ros import node

    assert node.main(["hetfluid_node", "--help"]) == 0  # the console script exits with this
    out = capsys.readouterr()
    for d in P.NODE_PARAMS:
        assert f"  {d.name}" in out.out, d.name
    assert "solver.spacing" in out.out and "params-file" in out.out
    assert "building scene" not in out.out + out.err and not rclpy.ok()  # no ROS context, no simulation
