"""Run a scenario (scenario.py) to its end and summarize it: the compiled path and the per-sample path.

``run_scenario`` (vibsync-sim, vibsync-sweep, the reproduction tests) evaluates the input
programs for a block of output samples at once and hands the block to batch.advance, which
steps the model, samples it and updates the synchronization estimator in compiled code;
each block of rows (batch.ROW_FIELDS) goes to the summary and the observers.
``run_scenario_per_sample`` is the readable path: before each output sample it applies the
scenario's faults, setpoint and loads, steps ConveyorSimulation by ``decimation`` steps, takes a
Sample and updates SynchronizationEstimator with it, and hands both to the observers (the
Rerun logger needs them). The two give the same CSV and JSON bit for bit (test_sim_cli.py).
A fault step changes the simulation's parameters (``apply_faults``) between two output samples:
on the compiled path it ends a block.
"""
from __future__ import annotations

import collections
import functools
import math
import time
from typing import Callable, Iterable, Iterator

import numpy as np

from .fault_log import FaultLog
from .model import batch
from .model.batch import ROW
from .model.estimator import STATES, AnalysisTables, SynchronizationEstimator, analysis_parameters, analysis_tables
from .model.imu import ImuSamples, ImuSensor
from .model.lookahead import Snapshot
from .model.parameters import Parameters
from .model.simulation import Sample
from .scenario import Scenario

SYNCHRONIZED = ("desired", "undesired")
BLOCK_SAMPLES = 1000
"""Output samples per compiled call (10 s of simulated time at the default 100 Hz output)."""
AMPLITUDE_WINDOW = 2.0
"""[s] the end of a run over which the summary's steady vibration amplitudes are taken."""
_AMPLITUDE_COLUMNS = [getattr(ROW, name) for name in
                      ("t", "phi1", "omega1", "x_c", "y_c", "psi", "x_c_rate", "y_c_rate", "psi_rate")]

RowsObserver = Callable[[np.ndarray], None]
SampleObserver = Callable[[Sample, object], None]
ImuObserver = Callable[[ImuSensor, float, ImuSamples], None]


class RunSummary:
    """What the JSON summary reports: state changes, loss of synchronism, final values.

    Fed rows (``add_rows``, the compiled path) or one Sample and SyncStatus at a time (a call,
    the per-sample path). The rotor speed of a state change is the estimator's (mean of both
    rotors, low-passed over a tenth of a second), free of the ripple within a revolution.
    Synchronism counts as lost when a locked state turns unsynchronized and the rotors then
    slip a full turn before they lock again; the loss is dated at the turn to unsynchronized.
    (A switch between the desired and the undesired state, Fig. 7, may pass through
    unsynchronized without a slip.) Loads are reported as the scenario gives them (``as_given``);
    the vibration amplitudes are those of the run's last AMPLITUDE_WINDOW (``steady_amplitudes``).
    Fault steps (``add_fault``, before the steps they act on) go to a fault_log.FaultLog.
    """

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.state_changes: list[dict] = []
        self.synchronism_lost: dict | None = None
        self._unlocked: dict | None = None  # the last turn from a locked state to unsynchronized
        self._state: str | None = None
        self._slips = 0
        self.final: dict | None = None
        self.wall_time = math.nan
        self.interrupted = False            # the run was stopped before its end
        self._window = collections.deque(maxlen=math.ceil(AMPLITUDE_WINDOW / scenario.output_interval) + 1)
        self.faults = FaultLog()
        self.estimator = None               # the run's SynchronizationEstimator (its predictions), once it runs

    def __call__(self, sample: Sample, status) -> None:
        self._observe(sample.t, status.state, status.omega, sample.delta_m_load, status.slip_count)
        self.final = {"t": sample.t, "omega1": sample.omega[0], "omega2": sample.omega[1], "alpha": sample.alpha,
                      "state": status.state, "predicted_state": status.predicted_state, "motion": status.motion,
                      "phase_lag": status.phase_lag, "slip_count": status.slip_count,
                      "delta_m_load": sample.delta_m_load, "m_sync_max": status.m_sync_max, "margin": status.margin,
                      "omega": status.omega}
        self.faults.observe(np.array([sample.t]), sample.omega[:1], sample.omega[1:], np.array([status.slip_count]))
        q, rate = sample.body, sample.body_velocity
        self._window.append((sample.t, sample.phi[0], sample.omega[0], q[0], q[1], q[3], rate[0], rate[1], rate[3]))

    def add_rows(self, rows: np.ndarray, last_status) -> None:
        """The rows of a block (batch.ROW_FIELDS) and the estimator's SyncStatus after its last row.

        Only the rows where the state or the slip count changes matter for the state changes.
        """
        if not len(rows):
            return
        before = -1 if self._state is None else STATES.index(self._state)
        changed = ((np.diff(rows[:, ROW.state], prepend=before) != 0)
                   | (np.diff(rows[:, ROW.slip_count], prepend=self._slips) != 0))
        for i in np.flatnonzero(changed).tolist():
            row = rows[i]
            self._observe(row[ROW.t], STATES[int(row[ROW.state])], row[ROW.omega], row[ROW.delta_m_load],
                          int(row[ROW.slip_count]))
        last = rows[-1]
        self.final = {"t": last[ROW.t], "omega1": last[ROW.omega1], "omega2": last[ROW.omega2],
                      "alpha": last[ROW.alpha], "state": STATES[int(last[ROW.state])],
                      "predicted_state": last_status.predicted_state if last_status else None,
                      "motion": last_status.motion if last_status else None,
                      "phase_lag": last[ROW.phase_lag], "slip_count": last[ROW.slip_count],
                      "delta_m_load": last[ROW.delta_m_load], "m_sync_max": last[ROW.m_sync_max],
                      "margin": last[ROW.margin], "omega": last[ROW.omega]}
        self.faults.observe(rows[:, ROW.t], rows[:, ROW.omega1], rows[:, ROW.omega2], rows[:, ROW.slip_count])
        self._window.extend(rows[-self._window.maxlen:, _AMPLITUDE_COLUMNS].tolist())

    def add_fault(self, t: float, before: Parameters, after: Parameters, simulation) -> None:
        """A fault step takes effect at t [s] (the time of the last sample seen), before the steps that follow it;
        ``simulation`` is the model then (the look-ahead starts from a copy of it, with the scenario's inputs at t)."""
        delta_m_load, common = self.scenario.loads_at(t)
        loads = (common + 0.5 * delta_m_load, common - 0.5 * delta_m_load)
        snapshot = Snapshot.of(simulation, self.scenario.setpoint.at(t), loads)
        self.faults.add(t, before, after, self.final, loads, snapshot)

    def _observe(self, t: float, state: str, omega: float, delta_m_load: float, slip_count: int) -> None:
        previous = self._state
        if previous is not None and state != previous:
            t = round(float(t), 9)  # without the float error accumulated over many steps
            change = {"t": t, "omega": float(omega), "from": previous, "to": state,
                      "delta_m_load": as_given(delta_m_load)}
            self.state_changes.append(change)
            self._unlocked = change if state == "unsynchronized" and previous in SYNCHRONIZED else None
        slipped = previous is not None and slip_count > self._slips
        if slipped and self._unlocked is not None and self.synchronism_lost is None:
            unlocked = self._unlocked
            self.synchronism_lost = {"t": unlocked["t"], "delta_m_load": unlocked["delta_m_load"],
                                     "omega": unlocked["omega"]}
        self._state, self._slips = state, slip_count

    def as_dict(self) -> dict:
        final, scenario = self.final, self.scenario
        faults = self.faults.as_list(final, self.state_changes)
        return {
            **scenario.provenance(),
            "duration": scenario.duration, "dt": scenario.dt, "decimation": scenario.decimation,
            "final": {"t": round(float(final["t"]), 9), "omega1": float(final["omega1"]),
                      "omega2": float(final["omega2"]), "alpha": float(final["alpha"]), "state": final["state"],
                      "predicted_state": final["predicted_state"], "phase_lag": float(final["phase_lag"]),
                      "slip_count": int(final["slip_count"]), "delta_m_load": as_given(final["delta_m_load"]),
                      "m_sync_max": float(final["m_sync_max"]), "margin": float(final["margin"]),
                      "motion": final["motion"]},
            "amplitudes": steady_amplitudes(np.array(self._window)),
            "state_changes": self.state_changes,
            "synchronism_lost": _with_cause(self.synchronism_lost, faults),
            "faults": faults,
            "interrupted": self.interrupted,
            "wall_time_s": self.wall_time,
            "real_time_factor": final["t"] / self.wall_time if self.wall_time > 0 else math.inf,
        }


def _with_cause(lost: dict | None, faults: list[dict]) -> dict | None:
    """The loss of synchronism with its ``cause``: the last fault step at or before it ("fault", its changes
    and time), else the load ("load": the differential load dM exceeded M_sync,max, eq 4.2)."""
    if lost is None:
        return None
    before = [record for record in faults if record["t"] <= lost["t"]]
    if not before:
        return {**lost, "cause": {"kind": "load"}}
    t = before[-1]["t"]
    changes = [f"{r['kind']}[{r['rotor']}] = {str(r['value']).lower()}" for r in before if r["t"] == t]
    return {**lost, "cause": {"kind": "fault", "t": t, "changes": changes}}


def as_given(value: float) -> float:
    """An input value without the float error of its arithmetic: 12 significant digits [its unit].

    A staircase's 0.1 + 6 x 0.1 N m is 0.7000000000000001 in floats, and dM of a common load
    split over the rotors (eq 4.5) comes back with an error of its own; the scenario says 0.7.
    """
    return float(f"{float(value):.12g}")


def steady_amplitudes(window: np.ndarray) -> dict | None:
    """First-harmonic amplitudes of x_C, y_C [m] and Psi [rad] over the rows of ``window``; None at rest.

    Rows: t, phi1, omega1, then x_C, y_C, Psi and their rates, the last AMPLITUDE_WINDOW of a run.
    With q = q0 + Re[A exp(i phi1)] each sample gives A = ((q - q0) - i q'/omega1) exp(-i phi1),
    whatever the sampling (output samples at 100 Hz hit a 25 Hz vibration at four fixed phases),
    and the mean over the window averages out what is not the first harmonic. |A| is half the
    peak-to-peak of the steady vibration, free of the start-up transient that an eye on the
    CSV would take in (eq 2.15 gives it for the plane model).
    """
    window = window[window[:, 0] >= window[-1, 0] - AMPLITUDE_WINDOW - 1e-9] if len(window) else window
    if len(window) < 2 or np.min(window[:, 2]) < 1.0:   # rotor 1 (nearly) at rest: no vibration to speak of
        return None
    t, phi1, omega1, q, rate = window[:, 0], window[:, 1], window[:, 2], window[:, 3:6], window[:, 6:9]
    phasors = ((q - q.mean(axis=0)) - 1j * rate / omega1[:, None]) * np.exp(-1j * phi1)[:, None]
    x_c, y_c, psi = np.abs(phasors.mean(axis=0)).tolist()
    return {"x_c": x_c, "y_c": y_c, "psi": psi, "from_t": round(float(t[0]), 9), "to_t": round(float(t[-1]), 9)}


def locked_switches(summary: dict, after: float = 0.0) -> list[tuple[float, str, str]]:
    """(speed, from, to) for each change between desired and undesired after ``after`` [s] in a summary (``as_dict``).

    The speed is the one at which the phase leaves the old locked state (the switch starts;
    the paper reads it off Fig. 7 the same way); a passage through "unsynchronized" on the way
    is part of the switch.
    """
    switches, locked, left_at = [], None, None
    for change in summary["state_changes"]:
        if change["from"] == locked:
            left_at = change["omega"]
        if change["to"] not in SYNCHRONIZED:
            continue
        if locked is not None and change["to"] != locked and change["t"] >= after:
            switches.append((left_at, locked, change["to"]))
        locked = change["to"]
    return switches


def run_scenario(scenario: Scenario, observers: Iterable[RowsObserver] = (),
                 stop: Callable[[], bool] = lambda: False, summary: "RunSummary | None" = None) -> RunSummary:
    """Run ``scenario`` on the compiled path; every block of rows goes to the summary and the observers.

    The run ends early, its summary marked ``interrupted``, when ``stop()`` is true after a block.
    ``summary``: a RunSummary of ``scenario`` to fill (observers may read its faults and its
    ``estimator``'s predictions).
    """
    summary = RunSummary(scenario) if summary is None else summary
    blocks = _blocks(scenario, summary)
    started = time.perf_counter()
    for rows, last_status in blocks:
        summary.add_rows(rows, last_status)
        for observe in observers:
            observe(rows)
        if stop():
            summary.interrupted = True
            break
    summary.wall_time = time.perf_counter() - started
    return summary


def _blocks(scenario: Scenario, summary: "RunSummary") -> Iterator[tuple[np.ndarray, object]]:
    """The output rows of ``scenario``, at most BLOCK_SAMPLES at a time (the first row: the state at t = 0),
    each block with the estimator's SyncStatus after its last row.

    The simulation and the estimator are made before the first block is asked for (they are
    not part of the run's wall time). Each sample's inputs are the programs' values at the
    time before its steps (rounded to 1e-9 s against the float error accumulated in t), as
    ``Scenario.apply_inputs`` sets them. A fault step ends a block: the next one starts with its
    faults (``apply_faults``), as the per-sample path applies them before the sample's steps.
    """
    simulation = scenario.create_simulation()
    synchronization = SynchronizationEstimator(scenario.parameters, scenario.output_interval,
                                               _analysis_tables(analysis_parameters(scenario.parameters)))
    summary.estimator = synchronization
    steps = _steps_before_each_output(scenario)
    fault_times = np.array([step.t for step in scenario.faults.steps])

    def generate():
        t, first = 0.0, 0
        while first < len(steps):
            block = steps[first:first + BLOCK_SAMPLES]
            times = np.add.accumulate(np.concatenate([[t], block * scenario.dt]))   # t += n dt, in order
            inputs_at = rounded_to_nanoseconds(times[:-1])
            apply_faults(scenario, float(inputs_at[0]), simulation, synchronization, summary)
            upcoming = fault_times[fault_times > inputs_at[0]]
            if upcoming.size:
                count = int(np.searchsorted(inputs_at, upcoming[0]))   # the samples before the next fault step
                block, times, inputs_at = block[:count], times[:count + 1], inputs_at[:count]
            rows = batch.advance(simulation, synchronization, times[1:], block, scenario.setpoint.at(inputs_at),
                                 scenario.delta_m_load.at(inputs_at), scenario.m_load_common.at(inputs_at))
            yield rows, synchronization.last_status
            if len(rows) < len(block):
                raise FloatingPointError(f"the model diverged at t = {simulation.t:.6g} s; "
                                         "state kept at the last finite step")
            t, first = times[-1], first + len(block)

    return generate()


def apply_faults(scenario: Scenario, t: float, simulation, estimator: SynchronizationEstimator,
                 summary: "RunSummary") -> None:
    """Give ``simulation`` the faults of ``scenario`` in effect at t [s] (from its next step, the state kept) and
    the estimator the analysis tables they make, if they changed; the summary records the change first.

    A change the analysis does not read (a motor's supply, a bearing loss, the motor factors:
    estimator.analysis_parameters) keeps the tables.
    """
    faults = scenario.faults.at(t)
    if faults == simulation.parameters.faults:
        return
    parameters = scenario.parameters_at(t)
    summary.add_fault(t, simulation.parameters, parameters, simulation)
    simulation.set_parameters(parameters)
    analysed = analysis_parameters(parameters)
    if analysed != analysis_parameters(estimator.parameters):
        estimator.set_tables(_analysis_tables(analysed))


@functools.lru_cache(maxsize=8)
def _analysis_tables(parameters: Parameters) -> AnalysisTables:
    """The estimator's tables, built once per parameter set in a process (the runs of a study share them)."""
    return analysis_tables(parameters)


def _steps_before_each_output(scenario: Scenario) -> np.ndarray:
    """Model steps before each output sample: none before the first, then ``decimation`` (the last: the rest)."""
    whole, rest = divmod(scenario.n_steps, scenario.decimation)
    return np.array([0] + [scenario.decimation] * whole + ([rest] if rest else []), np.int64)


def rounded_to_nanoseconds(times: np.ndarray) -> np.ndarray:
    """Python's round(t, 9) of each time [s] (|t| < 1e6 s), vectorized.

    Python rounds the exact decimal value half to even; np.rint(t * 1e9) rounds the product,
    which is within 1/16 of it below 1e15. Where the product lies within 1/4 of a tie the two
    may differ: Python rounds those.
    """
    scaled = times * 1e9
    rounded = np.rint(scaled) / 1e9
    near_tie = np.abs(scaled - np.floor(scaled) - 0.5) < 0.25
    rounded[near_tie] = [round(t, 9) for t in times[near_tie].tolist()]
    return rounded


def run_scenario_per_sample(scenario: Scenario, observers: Iterable[SampleObserver] = (),
                            stop: Callable[[], bool] = lambda: False,
                            imu_observers: Iterable[ImuObserver] = ()) -> RunSummary:
    """Run ``scenario`` one output sample at a time; each Sample and SyncStatus goes to the observers (``stop``: as
    above). With ``imu_observers`` the model steps through an imu.ImuSensor of the scenario's imu parameters
    (the same steps, bit for bit), and each observer gets (sensor, time before the steps [s], ImuSamples) of
    every stretch of steps."""
    simulation = scenario.create_simulation()
    imu_observers = tuple(imu_observers)
    sensor = ImuSensor(scenario.parameters.imu, scenario.dt, scenario.decimation) if imu_observers else None
    estimator = SynchronizationEstimator(scenario.parameters, scenario.output_interval)
    summary = RunSummary(scenario)
    targets = (summary, *observers)
    started = time.perf_counter()

    def emit() -> None:
        sample = simulation.sample()
        status = estimator.update(sample)
        for observe in targets:
            observe(sample, status)

    emit()
    if sensor is not None:
        first = sensor.read(simulation)
        for observe in imu_observers:
            observe(sensor, simulation.t, first)
    steps_left = scenario.n_steps
    while steps_left > 0:
        chunk = min(scenario.decimation, steps_left)
        apply_faults(scenario, round(simulation.t, 9), simulation, estimator, summary)
        scenario.apply_inputs(simulation)
        if sensor is None:
            simulation.step(chunk)
        else:
            before, readings = simulation.t, sensor.advance(simulation, chunk)
            for observe in imu_observers:
                observe(sensor, before, readings)
        steps_left -= chunk
        emit()
        if stop():
            summary.interrupted = True
            break
    summary.wall_time = time.perf_counter() - started
    return summary
