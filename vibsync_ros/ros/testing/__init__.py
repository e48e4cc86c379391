"""The test kit's machinery (docs/testing.md): real twins and monitors as subprocesses on one ROS domain,
driven and watched from an in-process probe node.

``bench`` and ``probe`` import rclpy; ``domains``, ``processes``, ``values`` and ``waiting`` use the standard
library (and yaml) only, so that the pytest plugin (vibsync_ros.testing.plugin) loads without ROS. Users
import from ``vibsync_ros.testing``.
"""
