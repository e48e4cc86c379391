"""The twin's stepping thread: inbox, pacing, stepping, halts and the achieved real-time factor (no ROS).

The Stepper owns the model and the estimator. Other threads never touch them: they append
requests to ``inbox``, which the stepping thread applies in order between chunks of steps. Each
chunk of model steps ends at a publish boundary, where the stepper takes a sample, updates the
estimator with it and hands both to its outputs (commands -> model -> estimator -> outputs). The
outputs object is duck-typed (outputs.TwinOutputs over ROS; a fake in test/test_stepper.py):

    state(sample, status, time)        the state topics at a publish boundary, stamped ``time`` [s]; ``status()``
                                       gives the estimator's SyncStatus (built when called: the live view's)
    imu(time, values)                  one IMU reading (with an ``imu`` sensor): messages.imu_values
    clock(time)                        /clock
    diagnostics(time, status, figures, sim, analysis_error)   /diagnostics
    use_settings(names)                accepted parameter values, by name
    event(text, level)                 an event for the live view

TablesBuilder builds the estimator's analysis tables in a third thread after a parameter change
(0.1-1 s); the stepper swaps them in when they arrive.
"""
from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable

from ..messages import imu_values
from ..model.estimator import AnalysisTables, analysis_tables, unknown_tables
from ..model.parameters import Parameters
from ..model.simulation import LOAD_LIMIT, ConveyorSimulation, InputError
from ..scenario import InitialState
from .pacing import StepPacer, TwinClock, stamp_time

MAX_PACED_SLEEP = 0.02
"""Longest sleep of the stepping thread [s]: paced, it wakes at each publish boundary (steps follow
measured time, not the sleep); halted, it looks at its inbox this often."""
TICK_BUDGET = 0.005
"""Wall time of stepping after which the stepping thread looks at its inbox again [s]: a run far ahead
of the wall (factor 1000) works in slices and drops what it cannot do as overruns."""
RTF_WINDOW = 1.0
"""Wall time over which the achieved real-time factor is measured [s]."""


@dataclass(frozen=True)
class RunFigures:
    """What the simulation status reports: model time, pace, overruns, commands, halt."""

    sim_time: float            # model time since start or reset [s]
    target_rtf: float          # real_time_factor [1], 0 = as fast as possible
    achieved_rtf: float        # over the last RTF window of wall time [1]
    overruns: int              # since start
    new_overruns: int          # in the last diagnostic period
    lost_time: float           # simulated time the overruns dropped, since start [s]
    commands: int              # commands applied, since start
    rejected_commands: int     # commands rejected (each logged with its reason), since start
    halted: str = ""           # why the model is halted ('' while running)

    @classmethod
    def of(cls, stepper: Stepper) -> RunFigures:
        """The figures of ``stepper`` now."""
        pacer, inbox = stepper.pace.pacer, stepper.inbox
        return cls(sim_time=stepper.sim.t, target_rtf=pacer.real_time_factor, achieved_rtf=stepper.pace.rate.value,
                   overruns=pacer.overruns, new_overruns=stepper.diagnostics.recent_overruns, lost_time=pacer.lost_time,
                   commands=inbox.commands, rejected_commands=inbox.rejected_commands, halted=stepper.halted)


def reset_model(sim: ConveyorSimulation, rotor_angles: tuple[float, float]) -> None:
    """Rotors at rest at ``rotor_angles`` [rad], body at equilibrium, inverter at 0 Hz (t = 0)."""
    phi1, phi2 = rotor_angles
    InitialState(phi1=phi1, phi2=phi2).apply(sim)


def reset_text(rotor_angles: tuple[float, float]) -> str:
    """What a reset does, for the log, the live view and the reset service's answer."""
    return f"reset: rotors at rest at {rotor_angles} rad, inverter at 0 Hz, setpoint and loads from the parameters"


def use_model_parameters(sim: ConveyorSimulation, parameters: Parameters, names: dict) -> None:
    """The model runs on with ``parameters``; the loads or the setpoint follow them when ``names`` (the
    accepted ROS names) include them (otherwise the commanded values stay)."""
    sim.set_parameters(parameters)
    loads = parameters.loads
    if {"loads.delta_m_load", "loads.m_load_common"} & names.keys():
        sim.set_loads(loads.delta_m_load, loads.m_load_common)
    if "inverter.omega_setpoint" in names:
        sim.set_speed_setpoint(parameters.inverter.omega_setpoint)


def rotor_loads_command(sim: ConveyorSimulation) -> Callable[..., None]:
    """The load_torques command: exactly two values (M_load1, M_load2) [N m]."""
    def apply(*values) -> None:
        if len(values) != 2:
            raise InputError(f"load_torques with {len(values)} values: expected 2 (M_load1, M_load2) [N m], "
                             f"each in [-{LOAD_LIMIT:g}, {LOAD_LIMIT:g}] N m")
        sim.set_rotor_loads(*values)
    return apply


class Inbox:
    """Requests and commands from other threads, applied in order by the stepping thread (``serve``).

    A command (from a topic) is counted when applied; one the model refuses (InputError) is counted as
    rejected and logged with its reason, the model keeping its last good value. Any other failure of a
    request is logged and the twin runs on. ``outputs.event`` shows rejections in the live view.
    """

    def __init__(self, logger, outputs):
        self.logger, self.outputs = logger, outputs
        self.queue = deque()  # (function, command topic or None, arguments); deque appends are thread-safe
        self.commands = self.rejected_commands = 0

    def __bool__(self) -> bool:
        return bool(self.queue)

    def command(self, topic: str, apply: Callable[..., None], *arguments) -> None:
        """A command from ``topic``: ``apply(*arguments)`` in the stepping thread, counted (or rejected)."""
        self.queue.append((apply, topic, arguments))

    def request(self, apply: Callable[..., None], *arguments) -> None:
        """``apply(*arguments)`` in the stepping thread (a reset, accepted parameters, new tables)."""
        self.queue.append((apply, None, arguments))

    def serve(self) -> None:
        """Apply everything waiting, in order (stepping thread)."""
        while self.queue:
            apply, topic, arguments = self.queue.popleft()
            try:
                apply(*arguments)
            except InputError as error:
                label = topic or apply.__name__
                self.rejected_commands += topic is not None
                text = str(error) if str(error).startswith(label) else f"{label}: {error}"
                text = f"rejected {text}; keeping the last good value"
                self.logger.warning(text)
                self.outputs.event(text, "warning")
                continue
            except Exception as error:  # noqa: BLE001 - the twin reports any failure and runs on
                self.logger.error(f"could not apply {topic or apply.__name__}: {type(error).__name__}: {error}")
                continue
            if topic is not None:
                self.commands += 1


class RateMeter:
    """The achieved real-time factor over the last RTF_WINDOW of wall time [1] (nan until a window ends)."""

    def __init__(self, dt: float, monotonic: Callable[[], float]):
        self.dt, self.monotonic = dt, monotonic
        self.value = math.nan
        self.restart(0)

    def restart(self, step: int) -> None:
        """A window begins now at ``step`` (at the start, after a halt)."""
        self.mark = (step, self.monotonic())  # (step, steady time) of the last measurement

    def measure(self, step: int, now: float) -> None:
        """At the end of a tick: ``step`` steps taken by steady time ``now`` [s]."""
        mark_step, wall = self.mark
        if now - wall >= RTF_WINDOW:
            self.value = (step - mark_step) * self.dt / (now - wall)
            self.mark = (step, now)


class DiagnosticSchedule:
    """When /diagnostics is due: every ``period`` [s] of twin time while running (and on a change of state,
    which the stepper decides), every ``period`` of steady-clock time while halted; and the overruns of the
    last period."""

    def __init__(self, period: float):
        self.period = period
        self.next = 0.0                # twin time of the next periodic /diagnostics [s]
        self.next_halted = 0.0         # steady-clock time of the next /diagnostics while halted [s]
        self.diagnosed_overruns = self.recent_overruns = 0

    def periodic_due(self, clock_time: float, overruns: int) -> bool:
        """Whether the periodic /diagnostics is due at twin time ``clock_time`` [s]; if so, the next one is
        a period later and ``recent_overruns`` counts those since the last one (of ``overruns`` in all)."""
        if clock_time < self.next - 1e-9:
            return False
        self.next = clock_time + self.period
        self.recent_overruns = overruns - self.diagnosed_overruns
        self.diagnosed_overruns = overruns
        return True

    def halted_due(self, now: float) -> bool:
        """While halted: whether /diagnostics is due at steady-clock time ``now`` [s]."""
        if now < self.next_halted:
            return False
        self.next_halted = now + self.period
        return True


class Pace:
    """The stepping thread's time: the twin clock (stamps, /clock), the pacer (the steps due on the steady clock), the
    achieved real-time factor and the offset of the ROS wall clock from the steady clock (renewed every tick)."""

    def __init__(self, dt: float, real_time_factor: float, monotonic: Callable[[], float],
                 wall_clock: Callable[[], float]):
        self.monotonic, self.wall_clock = monotonic, wall_clock
        self.clock = TwinClock(dt, real_time_factor)
        self.pacer = StepPacer(dt, real_time_factor, clock=monotonic)
        self.rate = RateMeter(dt, monotonic)
        self.renew_offset(monotonic())

    def renew_offset(self, now: float) -> None:
        """The wall clock's offset at steady time ``now`` [s]."""
        self.wall_offset = self.wall_clock() - now

    def restart(self, step: int) -> None:
        """Step ``step`` is due now, and the achieved factor is measured from here (a start, a resume)."""
        self.pacer.restart(step)
        self.rate.restart(step)

    def stamp_time(self, step: int) -> float:
        """The twin clock at step ``step`` [s] (pacing.stamp_time)."""
        return stamp_time(self.clock, self.pacer, step, self.wall_offset)

    def set_real_time_factor(self, factor: float, step: int) -> None:
        """The real-time factor from step ``step`` on, the twin clock continuous."""
        self.clock.set_real_time_factor(factor, step, self.stamp_time(step))
        self.pacer.set_real_time_factor(factor, step)

    def wait(self, step: int) -> float:
        """Wall time until step ``step`` is due [s], at most MAX_PACED_SLEEP."""
        return min(max(self.pacer.wall_time(step) - self.monotonic(), 0.0), MAX_PACED_SLEEP)


class ImuPath:
    """The model's steps through the IMU sensor ``sensor`` (model.imu.ImuSensor), whose kept readings go to
    ``outputs.imu`` each stamped at its step; plain model steps without a sensor."""

    def __init__(self, sensor, outputs):
        self.sensor, self.outputs = sensor, outputs

    def advance(self, sim, steps: int):
        """Step ``sim`` ``steps`` steps; the readings taken meanwhile (imu.ImuSamples), None without a sensor."""
        if self.sensor is None:
            sim.step(steps)
            return None
        return self.sensor.advance(sim, steps)

    def publish(self, readings, stamp: Callable[[int], float], first: int) -> None:
        """The kept ``readings`` of the steps after step ``first``, stamped ``stamp(step)`` [s]."""
        for step, *values, kept in zip(readings.steps.tolist(), *imu_values(
                readings.specific_force, readings.angular_velocity, readings.orientation), readings.kept.tolist()):
            if kept:
                self.outputs.imu(stamp(first + step), values)


class Stepper:
    """Steps ``sim`` paced at ``real_time_factor`` and hands every publish boundary to ``outputs``.

    ``fatal``: exception classes that end the thread (rclpy's RCLError): re-raised while ``alive()``,
    silently once a shutdown has begun. Any other failure halts the model until reset or a parameter
    change, with the reason in /diagnostics. ``monotonic`` and ``wall_clock`` are the steady and the
    wall clock [s] (fakes in tests).
    """

    def __init__(self, sim, estimator, outputs, logger, *, steps_per_publish: int, real_time_factor: float,
                 diagnostic_period: float, publish_clock: bool, initial_rotor_angles: tuple[float, float],
                 analysis_error: str = "", fatal: tuple[type, ...] = (), alive: Callable[[], bool] = lambda: True,
                 monotonic: Callable[[], float] = time.monotonic, wall_clock: Callable[[], float] = time.time,
                 foresight=None, imu=None):
        self.sim, self.estimator, self.outputs, self.logger = sim, estimator, outputs, logger
        self.foresight = foresight  # foresight.Foresight (the look-ahead thread), offered a copy at each boundary
        self.imu = ImuPath(imu, outputs)  # imu: model.imu.ImuSensor, or None
        self.steps_per_publish = steps_per_publish
        self.publish_clock = publish_clock
        self.initial_rotor_angles = tuple(initial_rotor_angles)
        self.analysis_error = analysis_error
        self.fatal, self.alive, self.monotonic = fatal, alive, monotonic
        self.step_count = 0  # all steps since start, never reset: the twin time of stamps and /clock
        self.pace = Pace(sim.dt, real_time_factor, monotonic, wall_clock)
        self.sample = self.state = None  # the last boundary's sample and estimator state (None after a reset)
        self.halted = ""
        self.diagnostics = DiagnosticSchedule(diagnostic_period)
        self.inbox = Inbox(logger, outputs)
        self.tables_wanted: Parameters | None = None  # the newest parameter set whose tables are wanted
        self.stopping = threading.Event()
        self.thread = threading.Thread(target=self.run, name="conveyor_twin_model", daemon=True)

    # --- other threads ------------------------------------------------------------------------------
    def deliver_tables(self, parameters: Parameters, tables: AnalysisTables, error: str) -> None:
        """From the tables builder: hand the tables to the stepping thread."""
        self.inbox.request(self._use_tables, parameters, tables, error)

    def start(self) -> None:
        """Start stepping: step 0 is due now (set-up time is not time due)."""
        self.pace.restart(self.step_count)
        self.thread.start()

    def close(self) -> None:
        """Stop the stepping thread (waits at most 1 s)."""
        self.stopping.set()
        if self.thread.is_alive():
            self.thread.join(timeout=1.0)

    def stamp_time(self, step: int | None = None) -> float:
        """The twin clock at step ``step``, the current one by default [s] (pacing.stamp_time)."""
        return self.pace.stamp_time(self.step_count if step is None else step)

    def sync_status(self):
        """The estimator's SyncStatus at the last publish boundary, built when asked (None after a reset)."""
        return None if self.state is None else self.estimator.current_status(self.sample)

    # --- requests (stepping thread) -----------------------------------------------------------------
    def reset(self) -> None:
        """Rotors at rest at the initial angles, estimator and status cleared; a halted model runs again."""
        reset_model(self.sim, self.initial_rotor_angles)
        self.estimator.reset()
        self.state = None
        self._resume()
        text = reset_text(self.initial_rotor_angles)
        self.logger.info(text)
        self.outputs.event(text, "info")

    def use_parameters(self, parameters: Parameters | None, names: dict) -> None:
        """Accepted parameter values ``names`` (by ROS name); ``parameters``: the new model set, or None."""
        if parameters is not None:
            use_model_parameters(self.sim, parameters, names)
        self.initial_rotor_angles = tuple(names.get("initial_rotor_angles", self.initial_rotor_angles))
        self.publish_clock = names.get("publish_clock", self.publish_clock)
        self.outputs.use_settings(names)
        if "real_time_factor" in names:
            self.pace.set_real_time_factor(names["real_time_factor"], self.step_count)
        self._resume()  # a halted model runs again after any accepted change

    def _use_tables(self, parameters: Parameters, tables: AnalysisTables, error: str) -> None:
        if parameters is not self.tables_wanted:
            return  # a newer parameter set is on its way
        self.estimator.set_tables(tables)
        if error != self.analysis_error:
            report_analysis(self.logger, error)
        self.analysis_error = error

    # --- stepping (stepping thread) ----------------------------------------------------------------
    def run(self) -> None:
        """The stepping thread: ticks until ``close``; paced, it sleeps to the next publish boundary."""
        try:
            while not self.stopping.is_set():
                try:
                    self.step_or_wait()
                except self.fatal:
                    raise
                except Exception as error:  # noqa: BLE001 - never silent: halt, and say why in /diagnostics
                    self._halt(f"internal error {type(error).__name__}: {error}")
                    self.stopping.wait(MAX_PACED_SLEEP)
        except self.fatal:
            if self.alive():  # else a signal shut ROS down between two publications: main() cleans up
                raise

    def step_or_wait(self) -> None:
        """Apply the inbox, then take the steps due and sleep to the next publish boundary (halted: report)."""
        self.inbox.serve()
        if self.halted:
            self._diagnose_halted()
            self.stopping.wait(MAX_PACED_SLEEP)
            return
        self.tick()
        wait = self._wait_for_next_publish()
        if wait > 0.0:
            time.sleep(wait)  # half the CPU of stopping.wait at 100 wake-ups a second; close() waits <= this

    def _wait_for_next_publish(self) -> float:
        """Wall time until the next publish boundary is due [s] (0 in free run), at most MAX_PACED_SLEEP."""
        if self.pace.pacer.real_time_factor == 0.0 or self.halted or self.inbox:
            return 0.0
        return self.pace.wait(self.step_count + self.steps_per_publish - self.step_count % self.steps_per_publish)

    def tick(self) -> None:
        """The whole chunks due now (ending at publish boundaries), for at most TICK_BUDGET of wall time."""
        started = self.monotonic()
        self.pace.renew_offset(started)  # for the stamps
        pacer = self.pace.pacer
        due = pacer.steps_due(self.step_count)
        while not self.halted:
            steps = min(pacer.chunk_steps, self.steps_per_publish - self.step_count % self.steps_per_publish)
            if due < steps:
                break  # the rest of a chunk stays due: one model call per chunk
            self._advance(steps)
            due -= steps
            if pacer.real_time_factor == 0.0:
                due = pacer.steps_due(self.step_count)
            if self.monotonic() - started >= TICK_BUDGET or self.inbox:
                break
        self.pace.rate.measure(self.step_count, self.monotonic())

    def _advance(self, steps: int) -> None:
        """Take ``steps`` steps (not past a publish boundary); the outputs at the boundary and on /clock."""
        first = self.step_count
        try:
            readings = self.imu.advance(self.sim, steps)
        except Exception as error:  # noqa: BLE001 - FloatingPointError when it diverges; anything else alike
            self._halt(f"{error}" if isinstance(error, FloatingPointError) else f"{type(error).__name__}: {error}")
            return
        self.step_count += steps
        if readings is not None:
            self.imu.publish(readings, self.stamp_time, first)
        if self.step_count % self.steps_per_publish == 0:
            self._publish_boundary()
        if self.publish_clock and self.pace.clock.in_use:
            now = self.stamp_time()
            if self.pace.clock.clock_message_due(now):
                self.outputs.clock(now)

    def _publish_boundary(self) -> None:
        """Sample the model, update the estimator, publish the state; /diagnostics when due or on a change."""
        try:
            sample = self.sim.sample()
            self.estimator.digest(sample)
        except Exception as error:  # noqa: BLE001 - a model or estimator failure halts the twin, loudly
            self._halt(f"{type(error).__name__}: {error}")
            return
        previous, self.sample, self.state = self.state, sample, self.estimator.state
        if self.foresight is not None:
            self.foresight.offer(self.sim, self.estimator, self.state)
        now = self.stamp_time()
        self.outputs.state(sample, self.sync_status, now)
        changed = self.state != previous
        if changed:
            status = self.sync_status()
            self.logger.info(f"synchronization: {previous or 'reset'} -> {status.state} at t = {status.t:.3f} s "
                             f"(omega = {status.omega:.4g} rad/s, alpha = {status.alpha:.3f} rad)")
        clock_time = self.step_count * self.sim.dt  # simulated time since start: a reset does not turn it back
        if self.diagnostics.periodic_due(clock_time, self.pace.pacer.overruns) or changed:
            self._send_diagnostics(now)

    # --- diagnostics, halts ---------------------------------------------------------------------------
    def _send_diagnostics(self, now: float) -> None:
        self.outputs.diagnostics(now, self.sync_status(), RunFigures.of(self), self.sim, self.analysis_error)

    def _halt(self, reason: str) -> None:
        self.halted = f"{reason}; halted until reset or a parameter change"
        self.logger.error(self.halted)
        self.pace.rate.value = 0.0
        self.diagnostics.next_halted = 0.0

    def _diagnose_halted(self) -> None:
        """While halted: /diagnostics with the ERROR and its reason every diagnostic_period of wall time."""
        now = self.monotonic()
        if self.diagnostics.halted_due(now):
            self.pace.renew_offset(now)
            self._send_diagnostics(self.pace.wall_offset + now if self.pace.clock.real_time else self.stamp_time())

    def _resume(self) -> None:
        if self.halted:
            self.halted = ""
            self.logger.info("resumed")
            self.pace.restart(self.step_count)


def report_analysis(logger, error: str) -> None:
    """Log that the analysis is not available (``error``), or available again (``error`` empty)."""
    if error:
        logger.warning(f"analysis not available for these parameters ({error}): the twin runs on, "
                       f"its diagnostics give no M_sync,max, margin or predicted state")
    else:
        logger.info("analysis available again")


def safe_analysis_tables(parameters: Parameters) -> tuple[AnalysisTables, str]:
    """The estimator's analysis tables and '' or, when the analysis raises, stand-in tables without it
    (estimator.unknown_tables) and the error: the twin runs whatever the analysis does."""
    try:
        return analysis_tables(parameters), ""
    except Exception as error:  # noqa: BLE001 - any failure of the analysis
        return unknown_tables(parameters), f"{type(error).__name__}: {error}"


class TablesBuilder:
    """Builds analysis tables in a thread of its own and hands each set to ``deliver(parameters, tables,
    error)``; of the requests made while it builds, only the newest is built next."""

    def __init__(self, deliver):
        self.deliver = deliver
        self.wanted: Parameters | None = None
        self.closing = False
        self.condition = threading.Condition()
        self.thread = threading.Thread(target=self._run, name="conveyor_twin_analysis", daemon=True)
        self.thread.start()

    def request(self, parameters: Parameters) -> None:
        with self.condition:
            self.wanted = parameters
            self.condition.notify()

    def _run(self) -> None:
        while True:
            with self.condition:
                self.condition.wait_for(lambda: self.wanted is not None or self.closing)
                if self.closing:
                    return
                parameters, self.wanted = self.wanted, None
            self.deliver(parameters, *safe_analysis_tables(parameters))

    def close(self) -> None:
        with self.condition:
            self.closing = True
            self.condition.notify()
