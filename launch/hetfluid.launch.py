"""ros2 launch hetfluid_ros hetfluid.launch.py scene:=demo device:=auto mcap_path:=/tmp/run.mcap

Starts the hetfluid node with the most used parameters as launch arguments (see msg_docs/parameters.md).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

ARGS = {
    "scene": ("demo", "built-in scene name or YAML scene file"),
    "device": ("auto", "auto | cpu | cuda:N"),
    "real_time_factor": ("1.0", "1.0 = paced to wall time, 0 = as fast as possible"),
    "mcap_path": ("", "record to this MCAP file (empty = off)"),
    "publish_clock": ("false", "publish /clock (simulated time)"),
    "duration": ("0.0", "stop after this much simulated time (0 = run until shut down)"),
}


def generate_launch_description():
    args = [DeclareLaunchArgument(name, default_value=default, description=desc)
            for name, (default, desc) in ARGS.items()]
    node = Node(
        package="hetfluid_ros", executable="hetfluid_node", name="hetfluid", output="screen",
        parameters=[{
            # strings stay strings (an empty mcap_path would otherwise be parsed as YAML null)
            "scene": ParameterValue(LaunchConfiguration("scene"), value_type=str),
            "device": ParameterValue(LaunchConfiguration("device"), value_type=str),
            "real_time_factor": ParameterValue(LaunchConfiguration("real_time_factor"), value_type=float),
            "mcap.path": ParameterValue(LaunchConfiguration("mcap_path"), value_type=str),
            "publish_clock": ParameterValue(LaunchConfiguration("publish_clock"), value_type=bool),
            "duration": ParameterValue(LaunchConfiguration("duration"), value_type=float),
        }],
    )
    return LaunchDescription([*args, node])
