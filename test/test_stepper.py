"""The twin's stepping thread (vibsync_ros/ros/stepper.py, no ROS) driven by hand with fakes: a fake model,
estimator, outputs, logger and clocks, the stepper's own loop called tick by tick (no thread).

Data flows commands -> model -> estimator -> outputs: a command waits in the inbox for the next tick,
each publish boundary samples the model, updates the estimator and hands both to the outputs with
the stamp of pacing.stamp_time; a failure halts the model with its reason until a parameter change.
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from vibsync_ros.model.simulation import InputError
from vibsync_ros.ros.pacing import stamp_time
from vibsync_ros.ros.stepper import MAX_PACED_SLEEP, Stepper

DT = 1e-3
WALL_OFFSET = 1.7e9   # wall clock less steady clock [s]


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


class FakeModel:
    """Counts its steps; set_speed_setpoint refuses a negative setpoint as the model does (InputError)."""

    def __init__(self):
        self.dt, self.steps, self.setpoint, self.calls = DT, 0, 0.0, []
        self.parameters = None

    @property
    def t(self) -> float:
        return self.steps * self.dt

    def step(self, steps: int) -> None:
        self.calls.append(steps)
        self.steps += steps

    def sample(self):
        return SimpleNamespace(t=self.t, setpoint=self.setpoint)

    def set_speed_setpoint(self, omega: float) -> None:
        if omega < 0.0:
            raise InputError(f"speed_setpoint = {omega!r} rad/s is out of range: allowed [0, 1000] rad/s")
        self.setpoint = omega


class FakeEstimator:
    """'starting' until the setpoint is above 100 rad/s, then 'desired'; records the samples it saw."""

    def __init__(self):
        self.samples, self.status = [], None

    def digest(self, sample):
        self.samples.append(sample)
        state = "desired" if sample.setpoint > 100.0 else "starting"
        self.status = SimpleNamespace(t=sample.t, state=state, omega=sample.setpoint, alpha=math.pi)
        return True

    @property
    def state(self):
        return self.status.state if self.status is not None else "starting"

    def current_status(self, sample):
        return self.status

    def reset(self):
        self.samples.clear()
        self.status = None


class FakeOutputs:
    def __init__(self):
        self.states, self.clocks, self.diagnostics_sent, self.events, self.settings = [], [], [], [], {}

    def state(self, sample, status, time):
        self.states.append((sample, status(), time))

    def clock(self, time):
        self.clocks.append(time)

    def diagnostics(self, time, status, figures, sim, analysis_error):
        self.diagnostics_sent.append((time, status, figures))

    def use_settings(self, names):
        self.settings.update(names)

    def event(self, text, level):
        self.events.append((level, text))


class FakeLogger:
    def __init__(self):
        self.lines = []

    def __getattr__(self, level):
        return lambda text, **_: self.lines.append((level, text))


def stepper(real_time_factor: float = 1.0, publish_clock: bool = True) -> tuple[Stepper, FakeClock]:
    clock = FakeClock()
    twin = Stepper(FakeModel(), FakeEstimator(), FakeOutputs(), FakeLogger(), steps_per_publish=10,
                   real_time_factor=real_time_factor, diagnostic_period=0.05, publish_clock=publish_clock,
                   initial_rotor_angles=(0.0, math.pi), monotonic=clock, wall_clock=lambda: clock.now + WALL_OFFSET)
    twin.pace.pacer.restart(0)
    return twin, clock


def test_each_publish_boundary_updates_the_estimator_then_the_outputs_stamped_when_the_step_was_due():
    twin, clock = stepper()
    clock.now += 0.0255                          # 25.5 ms due: two whole publish periods and half a chunk
    twin.step_or_wait()
    outputs = twin.outputs
    assert twin.step_count == 20 and twin.sim.calls == [10, 10]   # one model call per chunk, none past a boundary
    assert [sample for sample, _, _ in outputs.states] == twin.estimator.samples       # every sample, in order
    expected = [WALL_OFFSET + 100.010, WALL_OFFSET + 100.020]
    assert [time for _, _, time in outputs.states] == pytest.approx(expected, abs=1e-6)
    assert outputs.states[-1][2] == stamp_time(twin.pace.clock, twin.pace.pacer, twin.step_count, twin.pace.wall_offset)
    assert len(outputs.diagnostics_sent) == 1 and outputs.diagnostics_sent[0][2].sim_time == pytest.approx(0.01)
    assert not outputs.clocks                    # factor 1 from the start: no /clock


def test_a_command_waits_for_the_next_tick_and_a_bad_one_is_rejected_with_its_reason():
    twin, clock = stepper()
    twin.inbox.command("speed_setpoint", twin.sim.set_speed_setpoint, -1.0)
    twin.inbox.command("speed_setpoint", twin.sim.set_speed_setpoint, 150.0)
    assert twin.sim.setpoint == 0.0              # the executor thread only queues
    clock.now += 0.010
    twin.step_or_wait()
    assert twin.sim.setpoint == 150.0 and (twin.inbox.commands, twin.inbox.rejected_commands) == (1, 1)
    warning = ("rejected speed_setpoint = -1.0 rad/s is out of range: allowed [0, 1000] rad/s; "
               "keeping the last good value")
    assert ("warning", warning) in twin.logger.lines and ("warning", warning) in twin.outputs.events
    status = twin.outputs.states[-1][1]
    assert status.state == "desired" and twin.outputs.diagnostics_sent[-1][1] is status   # sent at the change


def test_a_failing_step_halts_reports_every_diagnostic_period_and_a_parameter_change_resumes():
    twin, clock = stepper()
    twin.sim.step = lambda steps: 1 / 0
    clock.now += 0.010
    twin.step_or_wait()
    assert twin.halted.startswith("ZeroDivisionError") and twin.pace.rate.value == 0.0
    sent = len(twin.outputs.diagnostics_sent)
    for _ in range(10):                          # 0.2 s of wall time halted: a report at 0, 0.06, 0.12, 0.18 s
        twin.step_or_wait()
        clock.now += MAX_PACED_SLEEP
    reports = twin.outputs.diagnostics_sent[sent:]
    assert len(reports) == 4 and all(r[2].halted == twin.halted for r in reports)
    del twin.sim.step                            # the model's own step again
    twin.inbox.request(twin.use_parameters, None, {"margin_warn": 0.2})
    twin.step_or_wait()
    assert not twin.halted and twin.outputs.settings == {"margin_warn": 0.2}
    clock.now += 0.010
    twin.step_or_wait()
    assert twin.step_count == 10                 # the halted time was not due


def test_in_free_run_clock_goes_forward_from_zero_once_per_chunk():
    twin, clock = stepper(real_time_factor=0.0)
    step = twin.sim.step

    def step_taking_1_ms(steps):
        step(steps)
        clock.now += 0.001

    twin.sim.step = step_taking_1_ms
    twin.step_or_wait()                          # a tick ends after TICK_BUDGET = 5 ms of wall time
    assert twin.step_count == 50 and len(twin.outputs.states) == 5
    assert twin.outputs.clocks == sorted(set(twin.outputs.clocks))
    assert twin.outputs.clocks[-1] == pytest.approx(twin.step_count * DT)
