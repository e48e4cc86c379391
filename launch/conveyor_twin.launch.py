"""Start the conveyor twin: `ros2 launch vibsync_ros conveyor_twin.launch.py preset:=fig9_a`.

Arguments (vibsync_ros/launch_arguments.py): preset, namespace, real_time_factor, rerun, publish_clock,
params_file (a ROS parameter file; its values win) and monitor (true: sync_monitor beside the twin, in its
namespace, on its trough/imu). Two twins side by side: fleet.launch.py.
"""
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription
from vibsync_ros.launch_arguments import ARGUMENTS, starts_monitor, twin_parameters


def nodes(context) -> list:
    """The twin, and the monitor if asked for, from the resolved arguments."""
    values = {argument.name: LaunchConfiguration(argument.name).perform(context) for argument in ARGUMENTS}
    namespace = values["namespace"]
    started = [Node(package="vibsync_ros", executable="conveyor_twin", name="conveyor_twin", namespace=namespace,
                    parameters=twin_parameters(values), output="screen", emulate_tty=True)]
    if starts_monitor(values):
        started.append(Node(package="vibsync_ros", executable="sync_monitor", name="sync_monitor",
                            namespace=namespace, output="screen", emulate_tty=True))
    return started


def generate_launch_description() -> LaunchDescription:
    """Every argument of launch_arguments.ARGUMENTS, then the nodes they ask for."""
    return LaunchDescription([
        *(DeclareLaunchArgument(argument.name, default_value=argument.default, description=argument.description)
          for argument in ARGUMENTS),
        OpaqueFunction(function=nodes),
    ])
