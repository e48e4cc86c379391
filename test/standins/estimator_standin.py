"""Test-only stand-in for vibsync_ros.model.estimator until the real module lands (same API, crude rules)."""
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class SyncStatus:
    t: float
    state: str
    alpha: float
    alpha_rate: float
    phase_lag: float
    slip_count: int
    omega: float
    delta_m_load: float
    m_sync_max: float
    margin: float
    c_factor: float
    machine_class: str
    predicted_state: str
    nearest_transition: float


class SynchronizationEstimator:
    def __init__(self, parameters, dt):
        self.parameters, self.dt = parameters, dt
        self.reset()

    def reset(self):
        self.previous = None

    def set_parameters(self, parameters):
        self.parameters = parameters

    def update(self, sample):
        rate = 0.0 if self.previous is None else math.remainder(sample.alpha - self.previous, 2 * math.pi) / self.dt
        self.previous = sample.alpha
        omega = float(sample.omega.mean())
        m_sync_max = 0.5
        if omega < 0.9 * max(sample.setpoint, 1e-9):
            state = "starting"
        elif abs(rate) > 1.0:
            state = "unsynchronized"
        else:
            state = "desired" if abs(sample.alpha) > math.pi / 2 else "undesired"
        lag = math.remainder(sample.alpha - math.pi, 2 * math.pi)
        margin = m_sync_max - abs(sample.delta_m_load)
        return SyncStatus(sample.t, state, sample.alpha, rate, lag, 0, omega, sample.delta_m_load, m_sync_max,
                          margin, m_sync_max / self.parameters.motor.rated_torque, "conveyor", "desired", math.nan)
