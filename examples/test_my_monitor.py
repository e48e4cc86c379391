"""Test a monitor against the twin (docs/testing.md): copy this file into your own tests and run pytest.

Installing the package (the README's set-up, ``pip install -e '.[ros,test]'``) installs the pytest plugin that
gives the fixtures ``conveyor_twin`` and ``sync_monitor``; nothing else is needed (no conftest.py, no ROS
setup). Here the monitor under test is the package's own ``sync_monitor`` on the twin's trough/imu; yours
subscribes to the same topic.

The default preset (Table 1 row "5b, 7c") needs a load difference to leave the desired state when the speed
falls: with ``loads.delta_m_load`` = 0 the symmetric pair stays on alpha = pi. The inverter slows down at
0.51 rad/s^2 (the paper's Fig. 7), slowly enough for the phase to follow; the twin runs at 5x real time.
"""
import pytest

TWIN = {"loads.delta_m_load": 0.02,   # [N m] M_load1 - M_load2 (eq 4.5): 2 % of the motors' rated torque
        "inverter.ramp_down": 0.51}   # [rad/s^2] as in Fig. 7


def test_slowing_from_50_to_40_hz_flips_the_conveyor_into_the_undesired_state(conveyor_twin, sync_monitor):
    twin = conveyor_twin(real_time_factor=5.0, params=TWIN)
    monitor = sync_monitor(twin)
    twin.set_speed(hz=50.0)
    assert twin.wait_for_state("desired", timeout=60)["omega_rad_s"] == pytest.approx(157.1, abs=2.0)
    monitor.wait_for_state("desired", timeout=60)

    twin.set_speed(hz=40.0)           # 125.7 rad/s: the inverter ramps down through the undesired band
    seen_by_twin = twin.wait_for_state("undesired", timeout=120)
    seen_by_monitor = monitor.wait_for_state("undesired", timeout=60)
    print(f"twin: undesired at {seen_by_twin['omega_rad_s']:.1f} rad/s, t = {seen_by_twin['sim_time_s']:.1f} s; "
          f"monitor: undesired at {seen_by_monitor['omega_rad_s']:.1f} rad/s "
          f"({seen_by_monitor['direction_deg']:.0f} deg from the trough's axis)")
    # The pair leaves the desired state at ~136 rad/s and locks into the undesired one a few rad/s lower.
    assert 126.0 < seen_by_twin["omega_rad_s"] < 137.0
    assert 126.0 < seen_by_monitor["omega_rad_s"] < 137.0
