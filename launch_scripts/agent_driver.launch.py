"""Starts the agent_driver node graph: the four perception adapters, tool_server,
memory_service and the planner, each with its parameter file.

    ros2 launch agent_driver agent_driver.launch.py
    ros2 launch agent_driver agent_driver.launch.py reasoner:=openai params_dir:=$PWD/params
    ros2 launch agent_driver agent_driver.launch.py use_sim_time:=true   # with ros2 bag play --clock

Each node gets `--ros-args --params-file <params_dir>/<node>.yaml` (plus the overrides
below), the same arguments `agent_driver launch` gives it on hosts without ROS 2
(docs/launch.md).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

PACKAGE = "agent_driver"

# In start order: the services before their clients (as `agent_driver launch`).
NODES = (
    "memory_service",
    "tool_server",
    "detection_adapter",
    "prediction_adapter",
    "occupancy_adapter",
    "map_adapter",
    "planner",
)


def generate_launch_description():
    share = get_package_share_directory(PACKAGE)
    params_dir = LaunchConfiguration("params_dir")
    use_sim_time = ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool)
    arguments = [
        DeclareLaunchArgument(
            "params_dir",
            default_value=os.path.join(share, "params"),
            description="directory of the <node>.yaml parameter files",
        ),
        DeclareLaunchArgument(
            "reasoner",
            default_value="embedded",
            choices=["embedded", "openai"],
            description="the planner's reasoner: embedded (offline, deterministic) or openai "
            "(any OpenAI-compatible server, configured by the planner's llm.* parameters)",
        ),
        DeclareLaunchArgument(
            "use_sim_time",
            default_value="false",
            choices=["true", "false"],
            description="follow /clock (bag replay)",
        ),
        DeclareLaunchArgument(
            "log_level",
            default_value="info",
            description="--log-level of every node",
        ),
    ]
    nodes = []
    for name in NODES:
        # the params file first; the launch arguments override it
        parameters = [PathJoinSubstitution([params_dir, name + ".yaml"]), {"use_sim_time": use_sim_time}]
        if name == "planner":
            parameters.append({"reasoner": ParameterValue(LaunchConfiguration("reasoner"), value_type=str)})
        nodes.append(
            Node(
                package=PACKAGE,
                executable=name,
                name=name,
                output="screen",
                parameters=parameters,
                ros_arguments=["--log-level", LaunchConfiguration("log_level")],
            )
        )
    return LaunchDescription(arguments + nodes)
