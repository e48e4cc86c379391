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
    """A copy of what the model runs on, taken between two steps: state y, inverter speed omega_s [rad/s],
    setpoint [rad/s], rotor loads (M_load1, M_load2) [N m], step dt [s], time t [s], packed parameters
    (equations.pack), point P and gravity, the setpoint's upper limit omega_max [rad/s]; and of the
    synchronization estimator, if given: its memory and status arrays, tables and sample interval [s]."""

    y: np.ndarray
    omega_s: float
    setpoint: float
    rotor_loads: np.ndarray
    dt: float
    t: float
    packed: np.ndarray
    point_p: np.ndarray
    gravity: np.ndarray
    omega_max: float
    estimator: tuple | None = None   # (memory, status_values, packed_tables, dt)

    @classmethod
    def of(cls, simulation, setpoint: float | None = None, rotor_loads=None,
           estimator: SynchronizationEstimator | None = None) -> "Snapshot":
        """The simulation (and the estimator) as they are now; ``setpoint``, ``rotor_loads``: the inputs from now
        on, if not the simulation's own."""
        copied = None if estimator is None else (estimator.memory.copy(), estimator.status_values.copy(),
                                                 estimator.packed_tables, estimator.dt)
        return cls(simulation.y.copy(), float(simulation.omega_s),
                   float(simulation.setpoint if setpoint is None else setpoint),
                   np.array(simulation.rotor_loads if rotor_loads is None else rotor_loads, float),
                   float(simulation.dt), float(simulation.t), simulation.packed.copy(), simulation.point_p.copy(),
                   simulation.gravity.copy(), float(simulation.parameters.omega_max), copied)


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
            tolerance: float = MARGIN_TOLERANCE, guess: float | None = None) -> Outlook:
    """The pair's outcome when the model continues from ``snapshot`` with the packed parameters ``packed``
    (equations.pack, with the change applied) and the snapshot's inputs held; the margin by bisection over an
    extra bearing loss on ``rotor`` (1 or 2), the search started around ``guess`` [N m s/rad] (an earlier
    margin) if given. Costs one look-ahead of ``horizon`` per bisection step (~1 ms per second ahead; 10-15
    steps, 6 from a good guess: the outcome at 0, guess +- 4 tolerances, 3 halvings)."""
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
    low, high = _bracket(lambda extra: (slip_after(extra) == math.inf) == in_step, in_step, -base,
                         guess, 4.0 * tolerance)
    while high - low > tolerance and math.isfinite(low) and math.isfinite(high):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if slip_after(middle) == math.inf else (low, middle)
    margin = 0.5 * (low + high) if math.isfinite(low) and math.isfinite(high) else (low if in_step else high)
    speed = abs(float(snapshot.y[eq.N_DOF + eq.ROTOR_INDEX[rotor - 1]]))
    return Outlook(rotor, in_step, slip, margin, margin * speed, horizon)


def _bracket(as_at_zero, in_step: bool, lowest: float, guess: float | None, near: float) -> tuple[float, float]:
    """(surviving, failing) extra bearing losses around the boundary, searched from 0 (whose outcome is
    ``in_step``) upwards if it survives, else downwards to ``lowest`` (a frictionless rotor); ``as_at_zero(x)``:
    x has the outcome of 0. From ``guess`` +- ``near`` first when it lies on that side; then steps that double
    from FIRST_TRY. A missing end is +-inf (beyond MAX_EXTRA, or a frictionless rotor fails too); the other is
    then the last one tried."""
    direction = 1.0 if in_step else -1.0

    def ordered(same: float, other: float) -> tuple[float, float]:
        return (same, other) if in_step else (other, same)

    known, step = 0.0, FIRST_TRY
    if guess is not None and direction * guess > 0.0:
        far = max(guess + direction * near, lowest)
        if not as_at_zero(far):
            closer = guess - direction * near
            return ordered(closer, far) if direction * closer > 0.0 and as_at_zero(closer) else \
                ordered(known, closer if direction * closer > 0.0 else far)
        known = far
    while True:
        if in_step and known >= MAX_EXTRA:
            return known, math.inf
        if not in_step and known <= lowest:
            return -math.inf, known
        trial = known + step if in_step else max(known - step, lowest)
        if not as_at_zero(trial):
            return ordered(known, trial)
        known, step = trial, 2.0 * step


def trip_outlook(snapshot: Snapshot, rotor: int, packed: np.ndarray | None = None, horizon: float = TRIP_HORIZON,
                 tolerance: float = MARGIN_TOLERANCE, guess: float | None = None) -> Outlook:
    """``outlook`` of a sudden supply trip of motor ``rotor`` (its torque 0 from the snapshot on) with the
    snapshot's parameters, or ``packed`` (equations.pack); a motor already without supply gives the margin of
    the present state."""
    packed = (snapshot.packed if packed is None else packed).copy()
    packed[eq.P_BREAKDOWN_TORQUE.start + rotor - 1] = 0.0
    return outlook(snapshot, packed, rotor, horizon, tolerance, guess)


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


def forecast(snapshot: Snapshot, horizon: float = FORECAST_HORIZON, setpoint_rate: float = 0.0) -> Forecast:
    """Run the snapshot's model and estimator (Snapshot.of with an estimator) ``horizon`` [s] ahead with the loads
    held and the setpoint ramped at ``setpoint_rate`` [rad/s^2] (within [0, omega_max]); the estimator sampled at
    its own interval, as the node and the runner sample it. ~1.2 ms per second ahead."""
    memory, status, tables, sample_interval = snapshot.estimator
    steps_per_sample = max(1, round(sample_interval / snapshot.dt))
    interval = steps_per_sample * snapshot.dt
    count = max(1, round(horizon / interval))
    ahead = np.arange(1, count + 1) * interval
    setpoints = np.clip(snapshot.setpoint + setpoint_rate * (ahead - interval), 0.0, snapshot.omega_max)
    loads = snapshot.rotor_loads
    rows = np.empty((count, len(batch.ROW_FIELDS)))
    done, _ = batch._advance(
        snapshot.y.copy(), snapshot.omega_s, fast.new_work(), snapshot.packed, snapshot.dt, snapshot.point_p,
        snapshot.gravity, snapshot.t + ahead, np.full(count, steps_per_sample, np.int64), setpoints,
        np.full(count, loads[0] - loads[1]), np.full(count, 0.5 * (loads[0] + loads[1])), memory.copy(), tables,
        status.copy(), rows)
    states = np.concatenate([[status[S_STATE]], rows[:done, batch.ROW.state]])
    changed = np.flatnonzero(np.diff(states)) + 1
    changes = tuple((float(ahead[i - 1]), STATES[int(states[i])]) for i in changed)
    return Forecast(snapshot.t, float(ahead[done - 1]) if done else 0.0, STATES[int(states[-1])], changes,
                    float(setpoint_rate))
