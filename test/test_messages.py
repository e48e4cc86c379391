"""messages.py: the synchronization status values both nodes and vibsync-sim's /diagnostics publish."""
from __future__ import annotations

import math

from vibsync_ros.messages import synchronization_values
from vibsync_ros.model.estimator import SyncStatus


def held_desired(alpha_rate: float, phase_lag: float) -> SyncStatus:
    return SyncStatus(t=6.5, state="desired", alpha=math.pi + phase_lag, alpha_rate=alpha_rate, phase_lag=phase_lag,
                      slip_count=0, omega=157.08, delta_m_load=0.0, m_sync_max=7.5472, margin=7.5472,
                      c_factor=3.5, machine_class="sifter", predicted_state="desired", nearest_transition=math.nan)


def test_a_pair_held_at_pi_reads_0_not_round_off():
    """A symmetric pair's alpha_rate was published as '-3.20449e-13' and its phase lag as '-1.68951e-11'
    (seen with ros2 topic echo /diagnostics)."""
    values = synchronization_values(held_desired(-3.20449e-13, -2.94877e-13), setpoint=157.08)
    assert (values["alpha_rate_rad_s"], values["phase_lag_deg"]) == ("0", "0")
    values = synchronization_values(held_desired(-0.191597, math.radians(-2.5)), setpoint=157.08)
    assert (values["alpha_rate_rad_s"], values["phase_lag_deg"]) == ("-0.191597", "-2.5")
    values = synchronization_values(held_desired(math.nan, math.nan), setpoint=157.08)
    assert (values["alpha_rate_rad_s"], values["phase_lag_deg"]) == ("none", "none")
