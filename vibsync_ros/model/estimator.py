"""Synchronization state of a running simulation, estimated step by step from its samples.

``SynchronizationEstimator.update(sample)`` is called every model step (scenario runner,
dt = 1e-3 s) or at 100 Hz (node). It unwraps alpha = phi2 - phi1, counts 2 pi slips,
filters the rates, classifies the state and adds the analysis of the current speed,
precomputed on a speed grid in ``set_parameters`` so that ``update`` only does scalar
arithmetic. The analysis is the general-motion form of analysis.py (eq 4.2 on the
linearized full model, damped): where eta10 = 0 it is the plane form (eqs 2.15, 3.3, 4.2)
with the rotors' spin inertia added to J_eta*, and it also covers Fig. 9 cases D and E. M_sync,max is |M_s|, the load the
stable synchronous state carries; the predicted state is the sign of M_s (eq 3.4).

States and thresholds (module constants; the rates are filtered, see below):
  starting        after reset or below STOPPED_SPEED, until the rotors' filtered
                  acceleration has stayed below ACCEL_THRESHOLD for START_HOLD. (No
                  fraction of the setpoint: an overloaded or resonance-captured drive never
                  reaches it, and a deceleration by the inverter is not a start.)
  unsynchronized  |alpha_rate| > RATE_ENTER, or a slip within the last SLIP_HOLD; left
                  only when |alpha_rate| < RATE_EXIT.
  desired         |alpha - pi| < pi/2 - BAND_HYSTERESIS (alpha near pi).
  undesired       |alpha - pi| > pi/2 + BAND_HYSTERESIS (alpha near 0); in the band
                  between, the previous locked state is kept.
  A locked state that the analysis does not predict at the current speed is reported as
  unsynchronized while alpha still drifts (|alpha_rate| > DRIFT_RATE): that is a slow slip
  (a load above M_sync,max, Fig. 9) passing through the other band, not a lock. For the
  same reason a pair that is unsynchronized does not lock again while alpha drifts and
  the load is above M_sync,max (margin < 0): the slow part of each slip (Fig. 9 A at
  0.8 N m crawls through the desired band at ~0.15 rad/s) is no lock either.
A new state is adopted only after it has been indicated for STATE_HOLD (debounce), except
that a slip switches to unsynchronized at once.

Slips: alpha is unwrapped by its wrapped increments; a slip is counted each time the
unwrapped alpha has moved a full 2 pi away from its anchor, which is set when starting
ends and whenever a locked state (desired/undesired) is entered, and moved by 2 pi at a slip.

Filters: first-order low-passes (exact exponential discretization). Rotor speeds and
alpha oscillate at 2 omega within a revolution; the rates are the derivatives of
low-passed signals (time constant SIGNAL_TAU), low-passed again (RATE_TAU).

Bad samples (non-finite angles, speeds, time or load) are ignored: the last status is
returned and ``rejected_samples`` counts them. A sample whose time is not after the
previous one restarts the estimator (the simulation was reset).
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from . import analysis
from .parameters import Parameters

STATES = ("starting", "desired", "undesired", "unsynchronized")

STOPPED_SPEED = 5.0        # [rad/s] below: the rotors are (re)starting
ACCEL_THRESHOLD = 2.0      # [rad/s^2] filtered |d omega/dt| below which the start-up has ended
START_HOLD = 0.5           # [s]
RATE_ENTER = 1.0           # [rad/s] |alpha_rate| above: unsynchronized
RATE_EXIT = 0.3            # [rad/s] |alpha_rate| below: may lock again
DRIFT_RATE = 0.05          # [rad/s] |alpha_rate| above: a state the analysis does not predict is no lock
SLIP_HOLD = 1.0            # [s] unsynchronized for at least this long after a slip
BAND_HYSTERESIS = 0.2      # [rad] around |alpha - pi| = pi/2 between desired and undesired
STATE_HOLD = 0.2           # [s] debounce of state changes
SIGNAL_TAU = 0.1           # [s] low-pass of alpha and omega before differentiating
RATE_TAU = 0.3             # [s] low-pass of the differentiated rates
GRID_POINTS = 2049         # speeds of the precomputed M_sync,max table in [0, 1.05 omega_max]

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class SyncStatus:
    t: float                   # [s]
    state: str                 # one of STATES
    alpha: float               # phi2 - phi1 wrapped to (-pi, pi] [rad]
    alpha_rate: float          # filtered d alpha/dt [rad/s]
    phase_lag: float           # delta = alpha - pi wrapped to (-pi, pi] [rad] (eq 4.3)
    slip_count: int            # number of 2*pi slips of alpha since reset
    omega: float               # mean rotor speed [rad/s] (low-passed, SIGNAL_TAU)
    delta_m_load: float        # [N m]
    m_sync_max: float          # M_sync,max at the current speed [N m] (full form, eq 4.2)
    margin: float              # m_sync_max - |delta_m_load| [N m]
    c_factor: float            # m_sync_max / M_n (eq 4.4)
    machine_class: str         # highest Table 2 class whose lower c bound is met: "sifter"|"feeder"|"conveyor"|"none"
    predicted_state: str       # "desired"|"undesired" predicted at the current speed
    nearest_transition: float  # speed [rad/s] nearest to omega where the prediction changes; math.nan if none in [0, omega_max]


def _wrap(angle: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    wrapped = math.remainder(angle, TWO_PI)
    return math.pi if wrapped == -math.pi else wrapped


def _blend(tau: float, dt: float) -> float:
    """Weight of the new value in a first-order low-pass of time constant tau over a step dt."""
    return 1.0 - math.exp(-dt / tau)


@dataclass(frozen=True)
class AnalysisTables:
    """What the estimator needs of the analysis for one parameter set, precomputed on a speed grid.

    Built by ``analysis_tables`` (costly: do it off any real-time thread) and handed to
    ``SynchronizationEstimator.set_tables`` (free).
    """

    parameters: Parameters
    grid_step: float                # [rad/s] spacing of the uniform speed grid from 0
    m_sync_max: list                # |M_s| (eq 4.2, full form, damped) on the grid [N m]
    transitions: list               # speeds where the predicted state changes, ascending [rad/s]
    desired_at_rest: bool           # predicted state below the first transition
    rated_torque: float             # M_n (eq 4.4) [N m]


def analysis_tables(parameters: Parameters) -> AnalysisTables:
    """The estimator's speed tables of ``parameters`` (see AnalysisTables)."""
    omega_max = parameters.omega_max
    grid = np.linspace(0.0, 1.05 * omega_max, GRID_POINTS)
    transitions = [float(w) for w in analysis.general_transition_speeds(parameters, omega_max)]
    probe = 0.5 * (transitions[0] if transitions else omega_max)
    return AnalysisTables(
        parameters=parameters, grid_step=float(grid[1]),
        m_sync_max=np.abs(analysis.general_sync_moment_amplitude(parameters, grid, damping=True)).tolist(),
        transitions=transitions,
        desired_at_rest=bool(analysis.general_sync_moment_amplitude(parameters, probe) > 0.0),
        rated_torque=parameters.motor.rated_torque)


class SynchronizationEstimator:
    """Step-by-step estimate of the vibrators' synchronization state (see the module docstring)."""

    def __init__(self, parameters: Parameters, dt: float, tables: AnalysisTables | None = None):
        """``tables``: ``analysis_tables(parameters)`` built beforehand (or a stand-in); built here when None."""
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt = {dt!r} s is out of range: allowed (0, inf) s")
        self.dt = float(dt)
        self.set_tables(tables if tables is not None else analysis_tables(parameters))
        self.reset()

    # --- configuration --------------------------------------------------------------
    def set_parameters(self, parameters: Parameters) -> None:
        """Precompute the speed tables of the analysis for a new parameter set (the state is kept)."""
        self.set_tables(analysis_tables(parameters))

    def set_tables(self, tables: "AnalysisTables") -> None:
        """Use tables built by ``analysis_tables`` (e.g. in another thread); the state is kept. Costs nothing."""
        self.tables = tables
        self.parameters = tables.parameters
        self._grid_step = tables.grid_step
        self._m_sync_max = tables.m_sync_max
        self._transitions = tables.transitions
        self._desired_at_rest = tables.desired_at_rest
        self._rated_torque = tables.rated_torque

    def reset(self) -> None:
        """Forget the history: the next sample starts a new run."""
        self._last: SyncStatus | None = None
        self._t = math.nan
        self._phi_difference = math.nan
        self._alpha = math.nan          # unwrapped
        self._alpha_filtered = math.nan
        self._omega_filtered = math.nan
        self._alpha_rate = 0.0
        self._acceleration = 0.0
        self._anchor = math.nan
        self._slips = 0
        self._last_slip = -math.inf
        self._steady_since = math.nan   # time since which |acceleration| < ACCEL_THRESHOLD
        self._state = "starting"
        self._candidate = "starting"
        self._candidate_since = math.nan
        self.rejected_samples = 0

    # --- update ---------------------------------------------------------------------
    def update(self, sample) -> SyncStatus:
        """Digest one ``simulation.Sample`` and return the current status."""
        values = _read(sample)
        if values is None:
            self.rejected_samples += 1
            return self._last if self._last is not None else self._empty_status(sample)
        t, phi_difference, omega, delta_m = values
        if not (self._t < t):                        # first sample, or time went back: restart
            if self._last is not None:
                rejected = self.rejected_samples
                self.reset()
                self.rejected_samples = rejected
            self._start(t, phi_difference, omega)
        else:
            self._advance(t, phi_difference, omega)
        self._classify(t, omega, delta_m)
        self._last = self._status(t, delta_m)
        return self._last

    def _start(self, t: float, phi_difference: float, omega: float) -> None:
        self._t, self._phi_difference = t, phi_difference
        self._alpha = self._alpha_filtered = phi_difference
        self._omega_filtered = omega
        self._steady_since = t
        self._candidate_since = t

    def _advance(self, t: float, phi_difference: float, omega: float) -> None:
        step = t - self._t
        self._t = t
        self._alpha += _wrap(phi_difference - self._phi_difference)
        self._phi_difference = phi_difference
        k_signal, k_rate = _blend(SIGNAL_TAU, step), _blend(RATE_TAU, step)
        alpha_filtered = self._alpha_filtered + k_signal * (self._alpha - self._alpha_filtered)
        omega_filtered = self._omega_filtered + k_signal * (omega - self._omega_filtered)
        self._alpha_rate += k_rate * ((alpha_filtered - self._alpha_filtered) / step - self._alpha_rate)
        self._acceleration += k_rate * ((omega_filtered - self._omega_filtered) / step - self._acceleration)
        self._alpha_filtered, self._omega_filtered = alpha_filtered, omega_filtered
        if abs(self._acceleration) >= ACCEL_THRESHOLD:
            self._steady_since = t
        self._count_slips(t)

    def _count_slips(self, t: float) -> None:
        if self._state == "starting":
            return
        while abs(self._alpha - self._anchor) >= TWO_PI:
            self._anchor += math.copysign(TWO_PI, self._alpha - self._anchor)
            self._slips += 1
            self._last_slip = t

    # --- classification -------------------------------------------------------------
    def _indicated(self, t: float, omega: float, delta_m: float) -> str:
        """The state the current signals indicate, before the debounce."""
        starting = self._state == "starting"
        if omega < STOPPED_SPEED or (starting and t - self._steady_since < START_HOLD):
            return "starting"
        rate = abs(self._alpha_rate)
        if rate > RATE_ENTER or t - self._last_slip < SLIP_HOLD:
            return "unsynchronized"
        if self._state == "unsynchronized" and rate >= RATE_EXIT:
            return "unsynchronized"
        locked = self._locked_band()
        overloaded = self._state == "unsynchronized" and abs(delta_m) > self._m_sync_max_at(omega)
        if (locked != self._predicted(omega) or overloaded) and rate > DRIFT_RATE:
            return "unsynchronized"
        return locked

    def _locked_band(self) -> str:
        """desired or undesired, by the band alpha is in (with hysteresis)."""
        distance = abs(_wrap(self._alpha - math.pi))
        if distance < 0.5 * math.pi - BAND_HYSTERESIS:
            return "desired"
        if distance > 0.5 * math.pi + BAND_HYSTERESIS:
            return "undesired"
        return self._state if self._state in ("desired", "undesired") else \
            ("desired" if distance < 0.5 * math.pi else "undesired")

    def _classify(self, t: float, omega: float, delta_m: float) -> None:
        indicated = self._indicated(t, omega, delta_m)
        if indicated != self._candidate:
            self._candidate, self._candidate_since = indicated, t
        slipped = indicated == "unsynchronized" and self._last_slip == t
        if indicated != self._state and (slipped or t - self._candidate_since >= STATE_HOLD - 1e-12
                                         or self._state == "starting" and indicated != "starting"):
            self._enter(indicated)

    def _enter(self, state: str) -> None:
        if state in ("desired", "undesired") or self._state == "starting":
            self._anchor = self._alpha
        self._state = state

    # --- output ---------------------------------------------------------------------
    def _status(self, t: float, delta_m: float) -> SyncStatus:
        omega = self._omega_filtered
        m_sync_max = self._m_sync_max_at(omega)
        c = m_sync_max / self._rated_torque
        alpha = _wrap(self._alpha)
        return SyncStatus(
            t=t, state=self._state, alpha=alpha, alpha_rate=self._alpha_rate,
            phase_lag=_wrap(alpha - math.pi), slip_count=self._slips, omega=omega,
            delta_m_load=delta_m, m_sync_max=m_sync_max, margin=m_sync_max - abs(delta_m),
            c_factor=c, machine_class=analysis.machine_class(c),
            predicted_state=self._predicted(omega), nearest_transition=self._nearest_transition(omega))

    def _m_sync_max_at(self, omega: float) -> float:
        """M_sync,max at ``omega`` by linear interpolation in the uniform speed grid (plain floats: cheap)."""
        position = min(max(omega / self._grid_step, 0.0), GRID_POINTS - 1.0)
        index = min(int(position), GRID_POINTS - 2)
        fraction = position - index
        return (1.0 - fraction) * self._m_sync_max[index] + fraction * self._m_sync_max[index + 1]

    def _predicted(self, omega: float) -> str:
        crossed = bisect.bisect_left(self._transitions, abs(omega))
        return "desired" if self._desired_at_rest ^ (crossed % 2 == 1) else "undesired"

    def _nearest_transition(self, omega: float) -> float:
        if not self._transitions:
            return math.nan
        return min(self._transitions, key=lambda speed: abs(speed - omega))

    def _empty_status(self, sample) -> SyncStatus:
        t = getattr(sample, "t", math.nan)
        t = float(t) if isinstance(t, (int, float)) and math.isfinite(t) else math.nan
        nan = math.nan
        return SyncStatus(t=t, state="starting", alpha=nan, alpha_rate=nan, phase_lag=nan, slip_count=0,
                          omega=nan, delta_m_load=nan, m_sync_max=nan, margin=nan, c_factor=nan,
                          machine_class="none", predicted_state=self._predicted(0.0),
                          nearest_transition=self._nearest_transition(0.0))


def _read(sample) -> tuple[float, float, float, float] | None:
    """(t, phi2 - phi1, mean rotor speed, dM) of a sample, or None if any of them is not finite."""
    try:
        t = float(sample.t)
        phi_difference = float(sample.phi[1]) - float(sample.phi[0])
        omega = 0.5 * (float(sample.omega[0]) + float(sample.omega[1]))
        delta_m = float(sample.delta_m_load)
    except (AttributeError, TypeError, ValueError, IndexError):
        return None
    if all(math.isfinite(v) for v in (t, phi_difference, omega, delta_m)):
        return t, phi_difference, omega, delta_m
    return None
