"""launch_testing example for the workspace route (docs/testing.md): the twin at 50 Hz with a load
difference and ``sync_monitor`` beside it; both report the desired state and exit cleanly.

    source install/setup.bash
    launch_test src/vibsync_ros/examples/launch_test_my_monitor.py

Needs launch, launch_ros and launch_testing (a ROS 2 installation; PyPI has none of them).
"""
import unittest

import launch_testing.actions
import launch_testing.asserts
import pytest
from launch_ros.actions import Node

from launch import LaunchDescription

TWIN = {"rerun": "off", "real_time_factor": 5.0,
        "inverter.omega_setpoint": 157.08,   # [rad/s] 50 Hz with p = 2, from the start
        "loads.delta_m_load": 0.02}          # [N m] eq 4.5


@pytest.mark.launch_test
def generate_test_description():
    twin = Node(package="vibsync_ros", executable="conveyor_twin", parameters=[TWIN], output="screen")
    monitor = Node(package="vibsync_ros", executable="sync_monitor", output="screen")
    return (LaunchDescription([twin, monitor, launch_testing.actions.ReadyToTest()]),
            {"twin": twin, "monitor": monitor})


class TestBothReportTheDesiredState(unittest.TestCase):

    def test_the_twin_reaches_the_desired_state(self, proc_output, twin):
        proc_output.assertWaitFor("-> desired", process=twin, timeout=120)

    def test_the_monitor_sees_it(self, proc_output, monitor):
        proc_output.assertWaitFor("state desired", process=monitor, timeout=120)


@launch_testing.post_shutdown_test()
class TestCleanExit(unittest.TestCase):

    def test_every_node_exits_with_code_0(self, proc_info):
        launch_testing.asserts.assertExitCodes(proc_info)
