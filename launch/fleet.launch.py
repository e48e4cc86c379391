"""Two conveyor twins in one domain, each with its monitor: `ros2 launch vibsync_ros fleet.launch.py`.

The lines line1 and line2 each run conveyor_twin.launch.py in their own namespace (topics /line1/...,
/line2/...; statuses '/line1/conveyor_twin: synchronization', ...). Only line1 publishes /clock (one clock per
domain). Arguments: real_time_factor (both lines), monitor (default true), rerun (default off).
"""
from pathlib import Path

from launch.actions import DeclareLaunchArgument, GroupAction, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration

from launch import LaunchDescription

LINES = (("line1", "true"), ("line2", "false"))
"""(namespace, publish_clock) of each twin."""


def generate_launch_description() -> LaunchDescription:
    twin_launch = str(Path(__file__).with_name("conveyor_twin.launch.py"))
    shared = {name: LaunchConfiguration(name) for name in ("real_time_factor", "monitor", "rerun")}
    lines = [GroupAction([IncludeLaunchDescription(
        PythonLaunchDescriptionSource(twin_launch),
        launch_arguments={"namespace": namespace, "publish_clock": clock, **shared}.items())])
        for namespace, clock in LINES]
    return LaunchDescription([
        DeclareLaunchArgument("real_time_factor", default_value="1.0", description="of both twins"),
        DeclareLaunchArgument("monitor", default_value="true", description="sync_monitor beside each twin"),
        DeclareLaunchArgument("rerun", default_value="off", description="Rerun live view of both twins"),
        *lines,
    ])
