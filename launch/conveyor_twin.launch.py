"""Start the conveyor twin: `ros2 launch vibsync_ros conveyor_twin.launch.py preset:=fig9_a`.

Arguments: preset (a name from config/presets/), namespace (moves every topic, e.g. line1),
real_time_factor (1.0 = wall clock, 0.0 = as fast as possible; a double: write 2.0, not 2).
For a parameter file use `ros2 run vibsync_ros conveyor_twin --ros-args --params-file FILE`.
"""
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription
from vibsync_ros.model.parameters import DEFAULT_PRESET


def generate_launch_description() -> LaunchDescription:
    """The twin node with its preset, namespace and real-time factor."""
    return LaunchDescription([
        DeclareLaunchArgument("preset", default_value=DEFAULT_PRESET,
                              description="parameter preset from config/presets/"),
        DeclareLaunchArgument("namespace", default_value="",
                              description="namespace for all of the twin's topics"),
        DeclareLaunchArgument("real_time_factor", default_value="1.0",
                              description="simulated seconds per wall-clock second; 0.0 = free run"),
        Node(package="vibsync_ros", executable="conveyor_twin", name="conveyor_twin",
             namespace=LaunchConfiguration("namespace"),
             parameters=[{"preset": LaunchConfiguration("preset"),
                          "real_time_factor": LaunchConfiguration("real_time_factor")}],
             output="screen", emulate_tty=True),
    ])
