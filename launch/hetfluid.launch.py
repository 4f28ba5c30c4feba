"""ros2 launch hetfluid_ros hetfluid.launch.py [scene:=demo] [namespace:=sim1] [params_file:=F] [rviz:=true]

Starts the hetfluid node (and, with ``rviz:=true``, RViz2 with the shipped ``rviz/hetfluid.rviz``).
Parameters come from ``params_file`` (default: the shipped ``config/hetfluid.params.yaml``, every
parameter at its default); a launch argument given on the command line overrides the file. See
msg_docs/parameters.md.

- ``namespace``: the node's namespace; its topics become ``/<namespace>/hetfluid/...`` and its
  body frames ``<namespace>/<body>`` (msg_docs/bodies_frames.md). The shipped RViz config shows
  the root namespace's topics.
- ``use_sim_time`` (default true): the node and RViz follow ``/clock``, which the node publishes
  (every stamp is simulated time).
"""

import os

PACKAGE = "hetfluid_ros"
UNSET = ""  # a node-parameter argument left at this is not passed: the params file (or the default) holds

NODE_ARGS = {  # launch argument -> (node parameter, type, description)
    "scene": ("scene", str, "built-in scene name or YAML scene file"),
    "device": ("device", str, "auto | cpu | cuda:N"),
    "real_time_factor": ("real_time_factor", float, "1.0 = paced to wall time, 0 = as fast as possible"),
    "mcap_path": ("mcap.path", str, "record to this MCAP file"),
    "publish_clock": ("publish_clock", bool, "publish /clock (simulated time); default true"),
    "duration": ("duration", float, "stop after this much simulated time (0 = run until shut down)"),
}
ARGS = {  # launch argument -> (default, description)
    "namespace": ("", "namespace of the node (topics /<namespace>/hetfluid/..., frames <namespace>/<body>)"),
    "params_file": ("", "parameter file (default: the package's config/hetfluid.params.yaml)"),
    "use_sim_time": ("true", "the node and RViz follow /clock (the node publishes it)"),
    "rviz": ("false", "also start rviz2 with the package's rviz/hetfluid.rviz"),
    **{name: (UNSET, desc + " (default: from params_file)") for name, (_, _, desc) in NODE_ARGS.items()},
}


def share_file(*parts: str) -> str:
    """A file installed with the package (share/hetfluid_ros/...), or beside this launch file in a source tree."""
    try:
        from ament_index_python.packages import get_package_share_directory
        base = get_package_share_directory(PACKAGE)
    except (ImportError, LookupError, OSError):  # a source checkout: launch/ sits beside config/ and rviz/
        base = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    return os.path.join(base, *parts)


def _truth(text: str) -> bool:
    if text.lower() not in ("true", "false", "1", "0"):
        raise ValueError(f"expected true or false, got {text!r}")
    return text.lower() in ("true", "1")


def node_parameters(config: dict) -> list:
    """The node's ``parameters`` list for launch configurations ``config`` (argument name -> text):
    the params file first, then the arguments given, typed, which override it."""
    overrides = {"use_sim_time": _truth(config.get("use_sim_time", "true"))}
    for arg, (param, kind, _) in NODE_ARGS.items():
        text = config.get(arg, UNSET)
        if text != UNSET:
            overrides[param] = _truth(text) if kind is bool else kind(text)
    return [config.get("params_file") or share_file("config", "hetfluid.params.yaml"), overrides]


def _launch_setup(context, *_args, **_kwargs):
    from launch_ros.actions import Node  # imported here: node_parameters() is usable without ROS launch

    config = context.launch_configurations
    actions = [Node(package=PACKAGE, executable="hetfluid_node", name="hetfluid", namespace=config["namespace"],
                    output="screen", parameters=node_parameters(config))]
    if _truth(config["rviz"]):
        actions.append(Node(package="rviz2", executable="rviz2", name="rviz2", output="screen",
                            arguments=["-d", share_file("rviz", "hetfluid.rviz")],
                            parameters=[{"use_sim_time": _truth(config["use_sim_time"])}]))
    return actions


def generate_launch_description():
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    args = [DeclareLaunchArgument(name, default_value=default, description=desc)
            for name, (default, desc) in ARGS.items()]
    return LaunchDescription([*args, OpaqueFunction(function=_launch_setup)])
