"""pytest plugin of vibsync_ros (entry point ``pytest11``): fixtures that start the real twin and monitor.

    def test_my_monitor(conveyor_twin, sync_monitor):
        twin = conveyor_twin(params={"loads.delta_m_load": 0.02})
        ...

Loading the plugin imports pytest and the standard library only; ROS is imported by the first fixture a
test uses. Domains: the user's ROS_DOMAIN_ID when set, else a free one of ``--vibsync-domains`` (ini
``vibsync_domains``, environment VIBSYNC_TEST_DOMAINS, default 1-101), locked per test (domains.py).
"""
from __future__ import annotations

import pytest

from ..ros.testing.domains import RANGE_VARIABLE, lease_domain


def pytest_addoption(parser) -> None:
    group = parser.getgroup("vibsync_ros", "vibsync_ros test kit")
    group.addoption("--vibsync-domains", default=None, metavar="FIRST-LAST",
                    help=f"ROS_DOMAIN_IDs the kit leases when ROS_DOMAIN_ID is not set (default: ${RANGE_VARIABLE} "
                         f"or 1-101)")
    parser.addini("vibsync_domains", "ROS_DOMAIN_IDs the vibsync_ros kit leases when ROS_DOMAIN_ID is not set, "
                                     "FIRST-LAST", default="")


def _domain_range(config) -> str | None:
    return config.getoption("--vibsync-domains") or config.getini("vibsync_domains") or None


@pytest.fixture
def ros_domain_id(request):
    """The ROS_DOMAIN_ID of this test: the user's, or a free one locked for the test's duration."""
    with lease_domain(_domain_range(request.config)) as lease:
        yield lease.domain_id


@pytest.fixture
def vibsync_bench(ros_domain_id, tmp_path):
    """The test's Bench (bench.py): its nodes are stopped with SIGINT at teardown, and the test fails on a
    non-zero exit code or a traceback in a log, with the log's tail."""
    from ..ros.testing.bench import Bench

    bench = Bench(domain_id=ros_domain_id, log_dir=tmp_path)
    yield bench
    problems = bench.close()
    if problems:
        pytest.fail("\n\n".join(problems), pytrace=False)


@pytest.fixture
def conveyor_twin(vibsync_bench):
    """Factory ``conveyor_twin(preset=None, namespace=None, real_time_factor=1.0, params=None)``: starts the real
    conveyor_twin and returns its TwinHandle once it runs (set_speed, set_loads, set_parameters, trip, restore,
    play, reset, wait_for_state, diagnostics, log)."""
    return vibsync_bench.conveyor_twin


@pytest.fixture
def sync_monitor(vibsync_bench):
    """Factory ``sync_monitor(twin, **params)``: starts the real sync_monitor on that twin's trough/imu and returns
    its MonitorHandle (wait_for_state, diagnostics, log)."""
    return vibsync_bench.sync_monitor
