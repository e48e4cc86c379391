"""Look-ahead: the twin's own compiled model run ahead from a copy of its state (issue 18 §4, §5).

Two predictions made by simulation, not by the averaged analysis (docs/predictions.md):

* ``trip_outlook`` / ``outlook``: what a sudden change of the drive does from the current state --
  a supply trip of motor i, or any new parameter set -- the pair keeps rotor i in step (alpha does
  not move a full turn within ``horizon``) or not, and the margin: the extra viscous bearing loss
  db [N m s/rad] on rotor i that the change still survives (bisection), also given as the extra
  resistance db omega_i [N m] at the rotor's present speed. The static maintenance margin
  (analysis.maintenance_margin: eq 4.2 averaged over the held orbit) assumes the tripped rotor
  reaches that orbit; after a sudden trip the trough must first catch it while it decelerates, and
  that needs more or less than the orbit does: on row 5b at 50 Hz the static figure allows
  b = 0.0100, a sudden trip survives 0.0076 N m s/rad; at 40 Hz 0.0011 against 0.0012.
* ``forecast``: the synchronization state a horizon ahead under the current inputs (the setpoint,
  a ramp of it at a given rate, the loads, the faults) and the time of the next state change, a
  copy of the synchronization estimator run along the look-ahead (batch._advance).

Both are the same compiled RK4 step (fast.rk4_steps) from the same state as the run itself, so they
hold exactly as long as the inputs stay as assumed and nothing happens later than the horizon.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import batch, fast
from . import equations as eq
from .estimator import S_STATE, STATES, SynchronizationEstimator
from .jit import numba
from .parameters import Parameters

TRIP_HORIZON = 8.0
"""[s] of simulated time a trip outlook runs ahead: on rows 5b at 40-50 Hz a trip 3e-6 N m s/rad beyond the
boundary slips after 2.5-3.9 s, one 1e-4 beyond it after 1.2-2.2 s (docs/predictions.md)."""
MARGIN_TOLERANCE = 1e-5
"""[N m s/rad] width of the bisection's last interval for the boundary of the extra bearing loss."""
FIRST_TRY = 1e-3
"""[N m s/rad] the first extra bearing loss tried above (or below) the current one; doubled until the outcome
changes."""
MAX_EXTRA = 1.0
"""[N m s/rad] the largest extra bearing loss tried: a margin beyond it is reported as this value."""
CHECK_STEPS = 10
"""Model steps between two looks at alpha in a trip outlook (the slip time's resolution)."""
FORECAST_HORIZON = 10.0
"""[s] of simulated time the forecast runs ahead by default (node parameter forecast_horizon)."""

TWO_PI = 2.0 * math.pi
_compile = numba.njit(cache=True, nogil=True, error_model="numpy")


@dataclass(frozen=True)
class Snapshot:
    """A copy of what the model runs on: state y, inverter speed omega_s [rad/s], setpoint [rad/s],
    rotor loads (M_load1, M_load2) [N m] and step dt [s]."""

    y: np.ndarray
    omega_s: float
    setpoint: float
    rotor_loads: np.ndarray
    dt: float

    @classmethod
    def of(cls, simulation, setpoint: float | None = None, rotor_loads=None) -> "Snapshot":
        """The simulation as it is now (``setpoint``, ``rotor_loads``: the inputs from now on, if not its own)."""
        return cls(simulation.y.copy(), float(simulation.omega_s),
                   float(simulation.setpoint if setpoint is None else setpoint),
                   np.array(simulation.rotor_loads if rotor_loads is None else rotor_loads, float),
                   float(simulation.dt))


@dataclass(frozen=True)
class Outlook:
    """What a sudden change does to rotor ``rotor`` from a snapshot (``outlook``)."""

    rotor: int                  # 1 or 2: the rotor whose extra bearing loss is the margin
    in_step: bool               # alpha does not move a full turn (2 pi) within the horizon
    out_of_step_after: float    # [s] from the change to that full turn; inf when in step, nan if it diverged
    margin_bearing_loss: float  # [N m s/rad] extra viscous loss on the rotor the change still survives (< 0:
    #                             that much must go); +-MAX_EXTRA or -(its whole bearing loss) at the ends
    margin: float               # [N m] margin_bearing_loss x the rotor's speed now: the extra resistance
    horizon: float              # [s]


def outlook(snapshot: Snapshot, packed: np.ndarray, rotor: int, horizon: float = TRIP_HORIZON,
            tolerance: float = MARGIN_TOLERANCE) -> Outlook:
    """The pair's outcome when the model continues from ``snapshot`` with the packed parameters ``packed``
    (equations.pack, with the change applied) and the snapshot's inputs held; the margin by bisection over an
    extra bearing loss on ``rotor`` (1 or 2). Costs one look-ahead of ``horizon`` per bisection step (~1 ms per
    second ahead; 10-15 steps)."""
    if rotor not in (1, 2):
        raise ValueError(f"rotor = {rotor!r}: expected 1 or 2")
    friction = eq.P_FRICTION.start + rotor - 1
    base = float(packed[friction])

    def slip_after(extra: float) -> float:
        trial = packed.copy()
        trial[friction] = base + extra
        return _slip_time(snapshot.y.copy(), snapshot.omega_s, snapshot.setpoint, snapshot.rotor_loads, trial,
                          snapshot.dt, round(horizon / snapshot.dt), CHECK_STEPS, fast.new_work())

    slip = slip_after(0.0)
    in_step = slip == math.inf
    low, high = _bracket(slip_after, in_step, -base)
    while high - low > tolerance and math.isfinite(low) and math.isfinite(high):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if slip_after(middle) == math.inf else (low, middle)
    margin = 0.5 * (low + high) if math.isfinite(low) and math.isfinite(high) else (high if in_step else low)
    speed = abs(float(snapshot.y[eq.N_DOF + eq.ROTOR_INDEX[rotor - 1]]))
    return Outlook(rotor, in_step, slip, margin, margin * speed, horizon)


def _bracket(slip_after, in_step: bool, lowest: float) -> tuple[float, float]:
    """(surviving, failing) extra bearing losses around the boundary; the missing end is +-inf (beyond
    MAX_EXTRA, or below ``lowest``: a frictionless rotor fails too), the other then the end tried."""
    step, known = FIRST_TRY, 0.0
    while True:
        trial = known + step if in_step else max(known - step, lowest)
        if (slip_after(trial) == math.inf) != in_step:
            return (known, trial) if in_step else (trial, known)
        known, step = trial, 2.0 * step
        if in_step and known >= MAX_EXTRA:
            return known, math.inf
        if not in_step and known <= lowest:
            return -math.inf, known


def trip_outlook(snapshot: Snapshot, parameters: Parameters, rotor: int, horizon: float = TRIP_HORIZON,
                 tolerance: float = MARGIN_TOLERANCE) -> Outlook:
    """``outlook`` of a sudden supply trip of motor ``rotor`` (its torque 0 from the snapshot on) with the
    faults of ``parameters`` otherwise; a motor already without supply gives the margin of the present state."""
    packed = eq.pack(parameters)
    packed[eq.P_BREAKDOWN_TORQUE.start + rotor - 1] = 0.0
    return outlook(snapshot, packed, rotor, horizon, tolerance)


@_compile
def _slip_time(y, omega_s, setpoint, rotor_loads, p, dt, steps, check, work):
    """Step y in place (at most ``steps`` steps of dt [s], a look at alpha every ``check``); the time [s] until
    alpha has moved a full turn from its start, inf if it does not, nan if the model diverged."""
    start = y[eq.PHI2] - y[eq.PHI1]
    done = 0
    while done < steps:
        n = min(check, steps - done)
        omega_s, finite = fast.rk4_steps(y, omega_s, setpoint, rotor_loads, p, dt, n, work)
        done += n
        if not finite:
            return math.nan
        if abs(y[eq.PHI2] - y[eq.PHI1] - start) >= TWO_PI:
            return done * dt
    return math.inf


@dataclass(frozen=True)
class Forecast:
    """The synchronization state ahead (``forecast``)."""

    t: float              # [s] simulated time the forecast starts from
    horizon: float        # [s] how far it looked (less if the model diverged on the way)
    state: str            # the estimator's state at t + horizon
    changes: tuple        # ((seconds from t [s], new state), ...): every state change within the horizon
    setpoint_rate: float  # [rad/s^2] the setpoint ramp it assumed

    @property
    def change_in(self) -> float:
        """[s] from t to the next state change; inf if none within the horizon."""
        return self.changes[0][0] if self.changes else math.inf

    @property
    def next_state(self) -> str:
        """The state of the next change; "" if none within the horizon."""
        return self.changes[0][1] if self.changes else ""


def forecast(simulation, estimator: SynchronizationEstimator, horizon: float = FORECAST_HORIZON,
             setpoint_rate: float = 0.0) -> Forecast:
    """Run copies of ``simulation`` and ``estimator`` ``horizon`` [s] ahead with the loads held and the setpoint
    ramped at ``setpoint_rate`` [rad/s^2] (within [0, omega_max]); the estimator is sampled at its own interval
    (estimator.dt), as the node and the runner sample it. Neither original changes. ~1.2 ms per second ahead."""
    steps_per_sample = max(1, round(estimator.dt / simulation.dt))
    interval = steps_per_sample * simulation.dt
    count = max(1, round(horizon / interval))
    ahead = np.arange(1, count + 1) * interval
    setpoints = np.clip(simulation.setpoint + setpoint_rate * (ahead - interval), 0.0, simulation.parameters.omega_max)
    loads = simulation.rotor_loads
    rows = np.empty((count, len(batch.ROW_FIELDS)))
    done, _ = batch._advance(
        simulation.y.copy(), simulation.omega_s, fast.new_work(), simulation.packed, simulation.dt,
        simulation.point_p, simulation.gravity, simulation.t + ahead, np.full(count, steps_per_sample, np.int64),
        setpoints, np.full(count, loads[0] - loads[1]), np.full(count, 0.5 * (loads[0] + loads[1])),
        estimator.memory.copy(), estimator.packed_tables, estimator.status_values.copy(), rows)
    states = np.concatenate([[estimator.status_values[S_STATE]], rows[:done, batch.ROW.state]])
    changed = np.flatnonzero(np.diff(states)) + 1
    changes = tuple((float(ahead[i - 1]), STATES[int(states[i])]) for i in changed)
    return Forecast(float(simulation.t), float(ahead[done - 1]) if done else 0.0, STATES[int(states[-1])], changes,
                    float(setpoint_rate))
