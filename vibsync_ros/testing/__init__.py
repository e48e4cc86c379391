"""Test kit: the real twin and monitor in your own tests (docs/testing.md).

pytest users get the fixtures ``conveyor_twin`` and ``sync_monitor`` from the installed plugin
(vibsync_ros.testing.plugin); everyone else uses ``Bench`` as a context manager::

    from vibsync_ros.testing import Bench
    with Bench() as bench:
        twin = bench.conveyor_twin(params={"loads.delta_m_load": 0.02})
        twin.set_speed(hz=40.0)
        print(twin.wait_for_state("undesired", timeout=60.0))

Importing this package imports no ROS module: ``Bench``, the handles and ``Probe`` load rclpy when first used.
"""
from __future__ import annotations

from .domains import DomainLease, lease_domain
from .waiting import WaitTimeout, wait_until

_LAZY = {"Bench": "bench", "TwinHandle": "bench", "MonitorHandle": "bench", "Probe": "probe",
         "RosProcess": "processes"}

__all__ = ["Bench", "DomainLease", "MonitorHandle", "Probe", "RosProcess", "TwinHandle", "WaitTimeout",
           "lease_domain", "wait_until"]


def __getattr__(name: str):
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
