"""Test kit: the real twin and monitor in your own tests (docs/testing.md).

pytest users get the fixtures ``conveyor_twin`` and ``sync_monitor`` from the installed plugin
(vibsync_ros.testing.plugin); everyone else uses ``Bench`` as a context manager::

    from vibsync_ros.testing import Bench
    with Bench() as bench:
        twin = bench.conveyor_twin(params={"loads.delta_m_load": 0.02})
        twin.set_speed(hz=40.0)
        print(twin.wait_for_state("undesired", timeout=60.0))

Importing this package imports no ROS module: ``Bench``, the handles and ``Probe`` load rclpy when first
asked for. The machinery lives in the ROS wing (vibsync_ros/ros/testing/); this package is the kit's
public face, the top layer of test_layers.py: nothing in vibsync_ros imports it.
"""
from __future__ import annotations

from ..ros.testing.domains import DomainLease, lease_domain
from ..ros.testing.values import typed
from ..ros.testing.waiting import WaitTimeout, wait_until

__all__ = ["Bench", "DomainLease", "MonitorHandle", "Probe", "TwinHandle", "WaitTimeout", "lease_domain",
           "typed", "wait_until"]


def __getattr__(name: str):
    """``Bench``, ``TwinHandle``, ``MonitorHandle`` and ``Probe``, imported (with rclpy) at first use."""
    if name in ("Bench", "TwinHandle", "MonitorHandle"):
        from ..ros.testing import bench
        return getattr(bench, name)
    if name == "Probe":
        from ..ros.testing.probe import Probe
        return Probe
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
