"""Synchronization state of a running simulation, estimated step by step from its samples.

``SynchronizationEstimator.update(sample)`` is called every model step (scenario runner,
dt = 1e-3 s) or at 100 Hz (node). It unwraps alpha = phi2 - phi1, counts 2 pi slips,
filters the rates, classifies the state and adds the analysis of the current speed,
precomputed on a speed grid in ``set_parameters`` so that ``update`` only does scalar
arithmetic. The analysis is the general-motion form of analysis.py (eq 4.2 on the
linearized full model with the twin's drive, damped): where eta10 = 0 it is the plane form
(eqs 2.15, 3.3, 4.2) with the rotors' speed ripple, and it also covers Fig. 9 cases D and E.
M_sync,max is the largest load the statically stable synchronous state carries. The predicted
state uses both criteria: the statically stable state (eq 3.4, the sign of dM_sync/d alpha)
if it is also dynamically stable (stability.py), else "unsynchronized". For a held (locked)
state the status says whether it is stable there and its dynamic margin.

States and thresholds (module constants; the rates are filtered, see below):
  starting        after reset or below STOPPED_SPEED, until the rotors' filtered
                  acceleration has stayed below ACCEL_THRESHOLD for START_HOLD, or they have
                  run START_TIMEOUT above STOPPED_SPEED (a pair captured below a resonance keeps
                  swinging in speed). (No fraction of the setpoint: an overloaded or
                  resonance-captured drive never reaches it, and a deceleration by the inverter
                  is not a start.)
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
that a slip switches to unsynchronized at once. Beside the state, ``motion`` (MOTIONS) says
what the rotors do: held, captured, oscillating or slipping.

Slips: alpha is unwrapped by its wrapped increments; a slip is counted each time the
unwrapped alpha has moved a full 2 pi away from its anchor, which is set when starting
ends and whenever a locked state (desired/undesired) is entered, and moved by 2 pi at a slip.

Filters: first-order low-passes (exact exponential discretization). Rotor speeds and
alpha oscillate at 2 omega within a revolution; the rates are the derivatives of
low-passed signals (time constant SIGNAL_TAU), low-passed again (RATE_TAU).

Bad samples (non-finite angles, speeds, time or load) are ignored: the last status is
returned and ``rejected_samples`` counts them. A sample whose time is not after the
previous one restarts the estimator (the simulation was reset).

Compiled: the state machine (``digest`` and the functions it calls) is numba code on two
float arrays, the estimator's memory (indices M_*) and the tables it reads (``pack_tables``),
so that batch.py runs it inside its compiled loop and ``update`` costs one compiled call;
the same source runs as plain Python with NUMBA_DISABLE_JIT=1 (test/test_estimator.py holds
the two together), and interpreted while it compiles in the background (precompile.py).
"""
from __future__ import annotations

import bisect
import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from . import analysis, drivability, jit, stability
from .jit import numba
from .parameters import FaultParameters, ImuParameters, Parameters

STATES = ("starting", "desired", "undesired", "unsynchronized")
MOTIONS = ("starting", "held", "captured", "oscillating", "slipping")
"""SyncStatus.motion (issue 18 §3): starting; held (a lock, alpha steady); captured (a lock whose orbit's load holds
the speed more than drivability.CAPTURE_SLIP below the suspension-free speed: below a resonance, the Sommerfeld
effect); oscillating (alpha swings by SWING_LIMIT or more about its mean and has not slipped within MOTION_WINDOW);
slipping (a 2 pi slip within MOTION_WINDOW)."""

STOPPED_SPEED = 5.0        # [rad/s] below: the rotors are (re)starting
ACCEL_THRESHOLD = 2.0      # [rad/s^2] filtered |d omega/dt| below which the start-up has ended
START_HOLD = 0.5           # [s]
RATE_ENTER = 1.0           # [rad/s] |alpha_rate| above: unsynchronized
RATE_EXIT = 0.3            # [rad/s] |alpha_rate| below: may lock again
DRIFT_RATE = 0.05          # [rad/s] |alpha_rate| above: a state the analysis does not predict is no lock
SLIP_HOLD = 1.0            # [s] unsynchronized for at least this long after a slip
BAND_HYSTERESIS = 0.2      # [rad] around |alpha - pi| = pi/2 between desired and undesired
STATE_HOLD = 0.2           # [s] debounce of state changes
START_TIMEOUT = 20.0       # [s] above STOPPED_SPEED: start-up ends even if the speed still swings (a captured pair)
MOTION_WINDOW = 10.0       # [s] a slip within it: the pair is slipping
SWING_TAU = 5.0            # [s] time constant of the swing's mean and decay
SWING_LIMIT = 0.125        # [rad] swing amplitude from which a pair that does not slip is oscillating
SIGNAL_TAU = 0.1           # [s] low-pass of alpha and omega before differentiating
RATE_TAU = 0.3             # [s] low-pass of the differentiated rates
GRID_POINTS = 2049         # speeds of the precomputed M_sync,max table in [0, 1.05 omega_max]
STABILITY_POINTS = 49      # speeds of the precomputed dynamic-stability table in [0, 1.05 omega_max]

TWO_PI = 2.0 * math.pi
STARTING, DESIRED, UNDESIRED, UNSYNCHRONIZED = range(4)   # codes of STATES in the compiled state machine

_compile = numba.njit(cache=True, nogil=True)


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
    predicted_state: str       # "desired"|"undesired"|"unsynchronized" predicted at the current speed
    #                            (static and dynamic)
    nearest_transition: float  # speed [rad/s] nearest to omega where the prediction changes; math.nan if none
    #                            in [0, omega_max]
    held_stable: bool = False  # the held (locked) state is the predicted one: statically and dynamically stable;
    #                            False if none held
    dynamic_margin: float = math.nan  # decay rate of the slowest perturbation of the held state [1/s]
    #                                   (< 0: it grows); nan if none held
    motion: str = "starting"   # one of MOTIONS: what the rotors do where the state is not a clean lock
    alpha_swing: float = 0.0   # amplitude of alpha about its mean over SWING_TAU [rad]


@_compile
def wrap_to_pi(angle: float) -> float:
    """Angle wrapped to (-pi, pi]: math.remainder(angle, 2 pi) as CPython computes it (exact; numba lacks it)."""
    magnitude = abs(angle)
    rest = np.fmod(magnitude, TWO_PI)
    complement = TWO_PI - rest
    if rest < complement:
        wrapped = rest
    elif rest > complement:
        wrapped = -complement
    else:  # half way: round to even
        wrapped = rest - 2.0 * np.fmod(0.5 * (magnitude - rest), TWO_PI)
    wrapped = math.copysign(1.0, angle) * wrapped
    return math.pi if wrapped == -math.pi else wrapped


@_compile
def _blend(tau: float, dt: float) -> float:
    """Weight of the new value in a first-order low-pass of time constant tau over a step dt."""
    return 1.0 - math.exp(-dt / tau)


@dataclass(frozen=True)
class AnalysisTables:
    """What the estimator needs of the analysis for one parameter set, precomputed on speed grids.

    Built by ``analysis_tables`` (~20-80 ms: do it off any real-time thread) and handed to
    ``SynchronizationEstimator.set_tables`` (free). The per-sample path reads, at the mean speed:
    ``m_sync_max`` (linear interpolation, step ``grid_step`` from 0), the predicted state (bisect in
    ``transitions``, then ``predicted_states``) and the held state's margin (``desired_margin`` or
    ``undesired_margin``, linear interpolation, step ``stability_step`` from 0); both grids are clamped
    at their ends.
    """

    parameters: Parameters
    grid_step: float                # [rad/s] spacing of the uniform speed grid from 0
    m_sync_max: list                # largest load of the statically stable state (eq 4.2, general form, damped) [N m]
    transitions: list               # speeds where the predicted state changes, ascending [rad/s]
    predicted_states: tuple         # predicted state below, between and above the transitions (len + 1)
    stability_step: float           # [rad/s] spacing of the uniform stability grid from 0
    desired_margin: list            # -max Re lambda of the desired state's non-neutral roots [1/s] (stability.py)
    undesired_margin: list          # the same for the undesired state [1/s]
    rated_torque: float             # M_n (eq 4.4) [N m]
    desired_capture_slip: list = ()  # how far the desired orbit's load holds the speed below the suspension-free one,
    #                                  (M_hold - b_r omega - M_load,common) / D on the fine grid [rad/s] (drivability)
    undesired_capture_slip: list = ()  # the same for the undesired orbit [rad/s]


def analysis_tables(parameters: Parameters) -> AnalysisTables:
    """The estimator's speed tables of ``parameters`` (see AnalysisTables).

    Static part on GRID_POINTS speeds (analysis.general_sync_moment_branches), dynamic part on
    STABILITY_POINTS speeds (stability.synchronous_eigenvalues), interpolated onto the fine grid.
    Where a value cannot be computed (a free body at rest) the tables hold nan.
    """
    omega_max = parameters.omega_max
    grid = np.linspace(0.0, 1.05 * omega_max, GRID_POINTS)
    branches = analysis.general_sync_moment_branches(parameters, grid, damping=True)
    stiffness = np.nan_to_num(branches.stiffness)
    coarse = np.linspace(0.0, 1.05 * omega_max, STABILITY_POINTS)
    coarse_stiffness = np.interp(coarse, grid, stiffness)
    margins, dynamic, holding = {}, {}, {}
    for state, sign in (("desired", 1.0), ("undesired", -1.0)):
        roots = stability.synchronous_eigenvalues(parameters, coarse[1:], stability.STATES[state])
        roots = np.concatenate([roots[:1], roots])       # at rest as just above it
        margins[state] = -np.max(roots.real, axis=-1)
        growth = stability.dynamic_growth_rates(roots, sign * coarse_stiffness > 0)
        neutral = stability.NEUTRAL_TOLERANCE * np.maximum(1.0, coarse)      # a free body's modes: Re = 0
        averaged = np.interp(grid, coarse, neutral - growth)
        held, holding[state] = _held_criterion(analysis_parameters(parameters), grid, state,
                                               (sign * stiffness > 0) & (averaged > 0))
        dynamic[state] = np.minimum(averaged, held)
    criteria = np.stack([stiffness, dynamic["desired"], dynamic["undesired"]])   # each changes sign somewhere
    criteria[:, 0] = criteria[:, 1]                      # at rest nothing synchronizes: as just above it
    states = stability.predicted_states(np.sign(criteria[0]), criteria[1] > 0, criteria[2] > 0)
    changes = np.flatnonzero(states[1:] != states[:-1])
    transitions = [_crossing(grid, criteria, i) for i in changes if grid[i + 1] <= omega_max]
    kept = [0] + [i + 1 for i in changes if grid[i + 1] <= omega_max]
    return AnalysisTables(
        parameters=parameters, grid_step=float(grid[1]),
        m_sync_max=np.where(stiffness > 0, branches.desired_max, branches.undesired_max).tolist(),
        transitions=transitions, predicted_states=tuple(str(states[i]) for i in kept),
        stability_step=float(coarse[1]),
        desired_margin=margins["desired"].tolist(), undesired_margin=margins["undesired"].tolist(),
        rated_torque=parameters.motor.rated_torque,
        desired_capture_slip=_capture_slip(parameters, grid, holding["desired"]),
        undesired_capture_slip=_capture_slip(parameters, grid, holding["undesired"]))


def _capture_slip(parameters: Parameters, grid: np.ndarray, holding: np.ndarray) -> list:
    """The slip [rad/s] that the suspension's share of M_hold adds on the Kloss curve's light-load slope D."""
    suspension = holding - parameters.motor.friction * grid - parameters.loads.m_load_common
    with np.errstate(all="ignore"):
        return np.nan_to_num(suspension / analysis.drive_slopes(parameters, grid)[0], nan=0.0).tolist()


def _held_criterion(parameters: Parameters, grid: np.ndarray, state: str,
                    stable: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(criterion, M_hold [N m] at the breakdown point, 0 where not computable) of ``state`` on the grid; criterion
    > 0 where the motors can hold ``state`` (drivability.drivable: M_k - M_hold at the breakdown point [N m])
    and no Floquet multiplier of its orbit grows (-stability.floquet_growth_table [1/s], computed where the state
    is ``stable`` otherwise: statically and in the averaged model); the two signs are what the predicted state
    needs (issue 18 §1, §2). ``parameters`` without the faults the tables do not read (``analysis_parameters``):
    the Floquet check runs the full model."""
    top = grid + parameters.motor.breakdown_slip * parameters.omega_base
    holding = drivability.holding_torque(parameters, grid, state, top)
    with np.errstate(invalid="ignore"):
        reserve = drivability.breakdown_torque(parameters, top) - holding
    reserve = np.where(np.isfinite(reserve), reserve, 1.0)      # at rest: as just above it (nothing is held)
    floquet = stability.floquet_growth_table(parameters, grid, state, np.where(stable & (reserve > 0), -1.0, 1.0))
    return np.minimum(reserve, np.where(floquet > 0.0, -floquet, np.inf)), np.nan_to_num(holding, nan=0.0)


FAULTS_OUTSIDE_THE_ANALYSIS = ("motor_supply", "bearing_loss", "rated_torque_factor", "rated_slip_factor")
"""The FaultParameters fields that ``analysis_tables`` does not read: of the faults it reads only the unbalance
(the vibrators' masses in the mass matrix) and takes both motors as ``parameters.motor`` describes them,
supplied, with motor.friction (test_faults.py holds it to that)."""


def analysis_parameters(parameters: Parameters) -> Parameters:
    """The part of ``parameters`` that ``analysis_tables`` reads: FAULTS_OUTSIDE_THE_ANALYSIS made healthy, the IMU
    ideal.

    So a supply loss, a bearing loss, a motor factor or the sensor needs no new tables: parameter sets equal here
    share them.
    """
    healthy = FaultParameters()
    return dataclasses.replace(parameters, imu=ImuParameters(), faults=dataclasses.replace(
        parameters.faults, **{name: getattr(healthy, name) for name in FAULTS_OUTSIDE_THE_ANALYSIS}))


def unknown_tables(parameters: Parameters) -> AnalysisTables:
    """Stand-in tables for a parameter set the analysis could not handle: M_sync,max and the margins unknown
    (nan), no transitions, the desired state taken as the predicted one (the estimator then classifies by
    the phase alone)."""
    omega_top = 1.05 * parameters.omega_max
    return AnalysisTables(parameters=parameters, grid_step=omega_top / (GRID_POINTS - 1),
                          m_sync_max=[math.nan] * GRID_POINTS, transitions=[], predicted_states=("desired",),
                          stability_step=omega_top / (STABILITY_POINTS - 1),
                          desired_margin=[math.nan] * STABILITY_POINTS, undesired_margin=[math.nan] * STABILITY_POINTS,
                          rated_torque=parameters.motor.rated_torque)


def _crossing(grid: np.ndarray, criteria: np.ndarray, i: int) -> float:
    """Where between grid[i] and grid[i + 1] the criterion that changes sign there passes zero (linear) [rad/s];
    the midpoint where none does so finitely (a criterion that cannot be computed there)."""
    left, right = criteria[:, i], criteria[:, i + 1]
    changed = np.flatnonzero((np.sign(left) != np.sign(right)) & np.isfinite(left) & np.isfinite(right))
    fraction = 0.5
    if changed.size and left[changed[0]] != right[changed[0]]:
        fraction = min(max(left[changed[0]] / (left[changed[0]] - right[changed[0]]), 0.0), 1.0)
    return float(grid[i] + (grid[i + 1] - grid[i]) * fraction)


# --- the arrays the compiled state machine works on ---------------------------------------

(M_T, M_PHI_DIFFERENCE, M_ALPHA, M_ALPHA_FILTERED, M_OMEGA_FILTERED, M_ALPHA_RATE, M_ACCELERATION, M_ANCHOR,
 M_SLIPS, M_LAST_SLIP, M_STEADY_SINCE, M_STATE, M_CANDIDATE, M_CANDIDATE_SINCE, M_DELTA_M, M_REJECTED, M_RUNNING_SINCE,
 M_ALPHA_MEAN, M_SWING) = range(19)
MEMORY_SIZE = 19
"""The estimator's memory, one float each: time [s] and phi2 - phi1 [rad] of the last sample; alpha
unwrapped by its wrapped increments, and low-passed; low-passed mean rotor speed [rad/s]; the
filtered rates d alpha/dt [rad/s] and d omega/dt [rad/s^2]; the unwrapped alpha slips are counted
from [rad]; the slip count; time of the last slip; time since which |d omega/dt| < ACCEL_THRESHOLD;
state and candidate state (codes of STATES) and since when the candidate is indicated [s]; dM of
the last sample [N m]; samples rejected as not finite; time since which the rotors run above STOPPED_SPEED [s];
alpha low-passed over SWING_TAU and the peak of |alpha - that| decaying over SWING_TAU [rad] (the swing)."""

(T_GRID_STEP, T_RATED_TORQUE, T_GRID_POINTS, T_TRANSITION_COUNT) = range(4)
T_GRID = 4
"""Packed tables (``pack_tables``): grid step [rad/s], M_n [N m], the number of grid points, the number
of transitions; then M_sync,max on the grid [N m] from index T_GRID, the transition speeds [rad/s] and
the codes (STATES) of the predicted states below, between and above them."""

STATUS_FIELDS = ("t", "state", "alpha", "alpha_rate", "phase_lag", "slip_count", "omega", "delta_m_load",
                 "m_sync_max", "margin", "c_factor")
"""The SyncStatus fields that ``digest`` writes into its ``status`` array, in this order (state as its code)."""
(S_T, S_STATE, S_ALPHA, S_ALPHA_RATE, S_PHASE_LAG, S_SLIP_COUNT, S_OMEGA, S_DELTA_M_LOAD, S_M_SYNC_MAX, S_MARGIN,
 S_C_FACTOR) = range(len(STATUS_FIELDS))


def pack_tables(tables: AnalysisTables) -> np.ndarray:
    """The AnalysisTables fields the compiled state machine reads, as one float array (layout T_*)."""
    header = [tables.grid_step, tables.rated_torque, len(tables.m_sync_max), len(tables.transitions)]
    codes = [STATES.index(state) for state in tables.predicted_states]
    return np.array(header + list(tables.m_sync_max) + list(tables.transitions) + codes, float)


class SynchronizationEstimator:
    """Step-by-step estimate of the vibrators' synchronization state (see the module docstring)."""

    def __init__(self, parameters: Parameters, dt: float, tables: AnalysisTables | None = None,
                 compiler: jit.Background | None = None):
        """``tables``: ``analysis_tables(parameters)`` built beforehand (a study reuses them, the node builds them
        off its stepping thread, or a stand-in); built here when None. ``compiler`` (precompile.background()):
        do not wait for numba (~2 s on an empty cache): the state machine runs interpreted until it is done."""
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt = {dt!r} s is out of range: allowed (0, inf) s")
        self.dt = float(dt)
        self.memory = np.empty(MEMORY_SIZE)
        self.status_values = np.empty(len(STATUS_FIELDS))
        self._last: SyncStatus | None = None
        self._pending = False                  # a sample digested whose SyncStatus is not built yet
        self.set_tables(tables if tables is not None else analysis_tables(parameters))
        self._compiler = compiler
        self.reset()

    # --- configuration --------------------------------------------------------------
    def set_parameters(self, parameters: Parameters) -> None:
        """Precompute the speed tables of the analysis for a new parameter set (the state is kept)."""
        self.set_tables(analysis_tables(parameters))

    def set_tables(self, tables: "AnalysisTables") -> None:
        """Use tables built by ``analysis_tables`` (e.g. in another thread); the state is kept. Costs nothing."""
        self._build_status()   # the last sample's status is that of the tables it was digested with
        self.tables = tables
        self.parameters = tables.parameters
        self._transitions = tables.transitions
        self._predicted_states = tables.predicted_states
        self._stability_step = tables.stability_step
        self._margins = {"desired": tables.desired_margin, "undesired": tables.undesired_margin}
        self._capture_slip = {"desired": tables.desired_capture_slip, "undesired": tables.undesired_capture_slip}
        self.packed_tables = pack_tables(tables)

    def reset(self) -> None:
        """Forget the history: the next sample starts a new run."""
        self._last, self._pending = None, False
        self._compiled(_forget)(self.memory)
        self.memory[M_REJECTED] = 0.0
        self.status_values[:] = math.nan      # as _empty_status
        self.status_values[[S_STATE, S_SLIP_COUNT]] = STARTING, 0

    @property
    def rejected_samples(self) -> int:
        """Samples ignored since the last reset because a value was not finite."""
        return int(self.memory[M_REJECTED])

    # --- update ---------------------------------------------------------------------
    def update(self, sample) -> SyncStatus:
        """Digest one ``simulation.Sample`` and return the current status."""
        self.digest(sample)
        return self.current_status(sample)

    def current_status(self, sample) -> SyncStatus:
        """The status after the last sample digested, ``sample`` (what ``update(sample)`` returns)."""
        status = self.last_status
        return status if status is not None else self._empty_status(sample)

    def digest(self, sample) -> bool:
        """Digest one ``simulation.Sample`` as ``update`` does, without building its SyncStatus (``last_status``
        builds it when asked, ``state`` is at hand): False when the sample was rejected (a value not finite)."""
        values = _read(sample)
        if values is None:
            self.memory[M_REJECTED] += 1.0
            return False
        self._compiled(digest)(self.memory, self.packed_tables, *values, self.status_values)
        self._pending = True
        return True

    @property
    def state(self) -> str:
        """The state (STATES) after the last sample: SyncStatus.state ('starting' before the first)."""
        return STATES[int(self.status_values[S_STATE])]

    def _compiled(self, function):
        """A function of the compiled state machine, or its interpreted source while it compiles in the background."""
        return function if self._compiler is None else self._compiler.pick(function)

    @property
    def last_status(self) -> SyncStatus | None:
        """The status after the last sample (None before the first)."""
        self._build_status()
        return self._last

    def _build_status(self) -> None:
        if self._pending:
            self._last, self._pending = self._status(), False

    def resume(self) -> None:
        """Take up the status after samples that batch.advance gave the compiled state machine directly."""
        if math.isfinite(self.memory[M_T]):
            self._pending = True

    # --- output ---------------------------------------------------------------------
    def _status(self) -> SyncStatus:
        t, state, alpha, alpha_rate, phase_lag, slips, omega, delta_m, m_sync_max, margin, c = \
            self.status_values.tolist()
        return SyncStatus(
            t=t, state=STATES[int(state)], alpha=alpha, alpha_rate=alpha_rate, phase_lag=phase_lag,
            slip_count=int(slips), omega=omega, delta_m_load=delta_m, m_sync_max=m_sync_max, margin=margin,
            c_factor=c, machine_class=analysis.machine_class(c),
            predicted_state=self._predicted(omega), nearest_transition=self._nearest_transition(omega),
            **self._held_stability(STATES[int(state)], omega), motion=self._motion(STATES[int(state)], t, omega),
            alpha_swing=float(self.memory[M_SWING]))

    def _motion(self, state: str, t: float, omega: float) -> str:
        """What the rotors do (MOTIONS) in ``state`` at time t and mean speed omega."""
        if state == "starting":
            return "starting"
        if t - self.memory[M_LAST_SLIP] < MOTION_WINDOW:
            return "slipping"
        if state == "unsynchronized" or self.memory[M_SWING] >= SWING_LIMIT:
            return "oscillating"
        slip = self._capture_slip[state]
        if len(slip) and _interpolate(slip, self.tables.grid_step, omega) > drivability.CAPTURE_SLIP:
            return "captured"
        return "held"

    def prediction(self, omega: float) -> tuple[str, float]:
        """(the state predicted at the mean rotor speed omega [rad/s], the speed nearest to omega where the
        prediction changes [rad/s], nan if none): SyncStatus.predicted_state and .nearest_transition."""
        return self._predicted(omega), self._nearest_transition(omega)

    def _predicted(self, omega: float) -> str:
        return self._predicted_states[bisect.bisect_left(self._transitions, abs(omega))]

    def _held_stability(self, state: str, omega: float) -> dict:
        """held_stable (the held state is the predicted one) and its dynamic margin [1/s] at ``omega``;
        (False, nan) if none is held."""
        if state not in self._margins:
            return dict(held_stable=False, dynamic_margin=math.nan)
        return dict(held_stable=self._predicted(omega) == state,
                    dynamic_margin=_interpolate(self._margins[state], self._stability_step, omega))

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
                          nearest_transition=self._nearest_transition(0.0), held_stable=False, dynamic_margin=nan,
                          motion="starting", alpha_swing=0.0)


def _interpolate(table: list, step: float, omega: float) -> float:
    """table (uniform from 0 with ``step``) at ``omega`` by linear interpolation, clamped at both ends."""
    last = len(table) - 1
    position = min(max(omega / step, 0.0), float(last))
    index = min(int(position), last - 1)
    fraction = position - index
    return (1.0 - fraction) * table[index] + fraction * table[index + 1]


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


# --- the compiled state machine: m is the memory (M_*), tables the packed tables (T_*) -------

@_compile
def _forget(m) -> None:
    """The memory of a new run (the count of rejected samples is kept)."""
    for index in (M_T, M_PHI_DIFFERENCE, M_ALPHA, M_ALPHA_FILTERED, M_OMEGA_FILTERED, M_ANCHOR, M_STEADY_SINCE,
                  M_CANDIDATE_SINCE, M_DELTA_M, M_RUNNING_SINCE, M_ALPHA_MEAN):
        m[index] = math.nan
    m[M_ALPHA_RATE] = m[M_ACCELERATION] = m[M_SLIPS] = m[M_SWING] = 0.0
    m[M_LAST_SLIP] = -math.inf
    m[M_STATE] = m[M_CANDIDATE] = STARTING


@_compile
def digest(m, tables, t: float, phi_difference: float, omega: float, delta_m: float, status) -> None:
    """Digest one sample's (t, phi2 - phi1, mean rotor speed, dM), all finite; status[:] = its STATUS_FIELDS."""
    if not (m[M_T] < t):                     # first sample, or time went back: restart
        _forget(m)
        _start(m, t, phi_difference, omega)
    else:
        _advance(m, t, phi_difference, omega)
    _classify(m, tables, t, omega, delta_m)
    m[M_DELTA_M] = delta_m
    _status_into(m, tables, status)


@_compile
def _start(m, t: float, phi_difference: float, omega: float) -> None:
    m[M_T] = m[M_STEADY_SINCE] = m[M_CANDIDATE_SINCE] = m[M_RUNNING_SINCE] = t
    m[M_PHI_DIFFERENCE] = m[M_ALPHA] = m[M_ALPHA_FILTERED] = m[M_ALPHA_MEAN] = phi_difference
    m[M_OMEGA_FILTERED] = omega


@_compile
def _advance(m, t: float, phi_difference: float, omega: float) -> None:
    step = t - m[M_T]
    m[M_T] = t
    m[M_ALPHA] += wrap_to_pi(phi_difference - m[M_PHI_DIFFERENCE])
    m[M_PHI_DIFFERENCE] = phi_difference
    k_signal, k_rate = _blend(SIGNAL_TAU, step), _blend(RATE_TAU, step)
    alpha_filtered = m[M_ALPHA_FILTERED] + k_signal * (m[M_ALPHA] - m[M_ALPHA_FILTERED])
    omega_filtered = m[M_OMEGA_FILTERED] + k_signal * (omega - m[M_OMEGA_FILTERED])
    m[M_ALPHA_RATE] += k_rate * ((alpha_filtered - m[M_ALPHA_FILTERED]) / step - m[M_ALPHA_RATE])
    m[M_ACCELERATION] += k_rate * ((omega_filtered - m[M_OMEGA_FILTERED]) / step - m[M_ACCELERATION])
    m[M_ALPHA_FILTERED], m[M_OMEGA_FILTERED] = alpha_filtered, omega_filtered
    if abs(m[M_ACCELERATION]) >= ACCEL_THRESHOLD:
        m[M_STEADY_SINCE] = t
    if omega < STOPPED_SPEED:
        m[M_RUNNING_SINCE] = t
    k_swing = _blend(SWING_TAU, step)
    m[M_ALPHA_MEAN] += k_swing * (m[M_ALPHA] - m[M_ALPHA_MEAN])
    m[M_SWING] = max(abs(m[M_ALPHA] - m[M_ALPHA_MEAN]), m[M_SWING] * (1.0 - k_swing))
    _count_slips(m, t)


@_compile
def _count_slips(m, t: float) -> None:
    if m[M_STATE] == STARTING:
        return
    while abs(m[M_ALPHA] - m[M_ANCHOR]) >= TWO_PI:
        m[M_ANCHOR] += math.copysign(TWO_PI, m[M_ALPHA] - m[M_ANCHOR])
        m[M_SLIPS] += 1.0
        m[M_LAST_SLIP] = t


@_compile
def _indicated(m, tables, t: float, omega: float, delta_m: float) -> int:
    """The state the current signals indicate, before the debounce."""
    state = m[M_STATE]
    if omega < STOPPED_SPEED or (state == STARTING and t - m[M_STEADY_SINCE] < START_HOLD
                                 and t - m[M_RUNNING_SINCE] < START_TIMEOUT):
        return STARTING
    rate = abs(m[M_ALPHA_RATE])
    if rate > RATE_ENTER or t - m[M_LAST_SLIP] < SLIP_HOLD:
        return UNSYNCHRONIZED
    if state == UNSYNCHRONIZED and rate >= RATE_EXIT:
        return UNSYNCHRONIZED
    locked = _locked_band(m)
    predicted = predicted_at(tables, omega)
    overloaded = state == UNSYNCHRONIZED and abs(delta_m) > m_sync_max_at(tables, omega)
    if (locked != predicted or overloaded) and rate > DRIFT_RATE:
        return UNSYNCHRONIZED
    return locked


@_compile
def _locked_band(m) -> int:
    """DESIRED or UNDESIRED, by the band alpha is in (with hysteresis)."""
    distance = abs(wrap_to_pi(m[M_ALPHA] - math.pi))
    if distance < 0.5 * math.pi - BAND_HYSTERESIS:
        return DESIRED
    if distance > 0.5 * math.pi + BAND_HYSTERESIS:
        return UNDESIRED
    if m[M_STATE] == DESIRED or m[M_STATE] == UNDESIRED:
        return int(m[M_STATE])
    return DESIRED if distance < 0.5 * math.pi else UNDESIRED


@_compile
def _classify(m, tables, t: float, omega: float, delta_m: float) -> None:
    indicated = _indicated(m, tables, t, omega, delta_m)
    if indicated != m[M_CANDIDATE]:
        m[M_CANDIDATE], m[M_CANDIDATE_SINCE] = indicated, t
    slipped = indicated == UNSYNCHRONIZED and m[M_LAST_SLIP] == t
    if indicated != m[M_STATE] and (slipped or t - m[M_CANDIDATE_SINCE] >= STATE_HOLD - 1e-12
                                    or m[M_STATE] == STARTING and indicated != STARTING):
        _enter(m, indicated)


@_compile
def _enter(m, state: int) -> None:
    if state == DESIRED or state == UNDESIRED or m[M_STATE] == STARTING:
        m[M_ANCHOR] = m[M_ALPHA]
    m[M_STATE] = state


@_compile
def m_sync_max_at(tables, omega: float) -> float:
    """M_sync,max at ``omega`` by linear interpolation in the uniform speed grid [N m]."""
    last = int(tables[T_GRID_POINTS]) - 1
    position = min(max(omega / tables[T_GRID_STEP], 0.0), float(last))
    index = min(int(position), last - 1)
    fraction = position - index
    return (1.0 - fraction) * tables[T_GRID + index] + fraction * tables[T_GRID + index + 1]


@_compile
def predicted_at(tables, omega: float) -> int:
    """Code (STATES) of the state the analysis predicts at ``omega`` (as SynchronizationEstimator._predicted)."""
    start = T_GRID + int(tables[T_GRID_POINTS])
    count = int(tables[T_TRANSITION_COUNT])
    crossed = np.searchsorted(tables[start:start + count], abs(omega))
    return int(tables[start + count + crossed])


@_compile
def _status_into(m, tables, status) -> None:
    """status[:] = the STATUS_FIELDS after the last sample."""
    omega, delta_m = m[M_OMEGA_FILTERED], m[M_DELTA_M]
    m_sync_max = m_sync_max_at(tables, omega)
    alpha = wrap_to_pi(m[M_ALPHA])
    status[S_T], status[S_STATE], status[S_ALPHA], status[S_ALPHA_RATE] = m[M_T], m[M_STATE], alpha, m[M_ALPHA_RATE]
    status[S_PHASE_LAG], status[S_SLIP_COUNT] = wrap_to_pi(alpha - math.pi), m[M_SLIPS]
    status[S_OMEGA], status[S_DELTA_M_LOAD], status[S_M_SYNC_MAX] = omega, delta_m, m_sync_max
    status[S_MARGIN], status[S_C_FACTOR] = m_sync_max - abs(delta_m), m_sync_max / tables[T_RATED_TORQUE]
