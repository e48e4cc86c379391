"""The ROS 2 wing: every module that imports rclpy lives here, above the offline layer and the model.

Nodes: ``twin_node`` (conveyor_twin), ``scenario_player``, ``sync_monitor``; the command line
``status_cli`` (vibsync-status). Nothing outside this package imports rclpy (test_layers.py).
"""
