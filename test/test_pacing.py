"""Pacing and the twin's clock (vibsync_ros/ros/pacing.py, no ROS): issue 10 §1 "Time base".

At real_time_factor 1 the stamps follow the wall clock whatever overruns drop; at other factors
/clock is simulated time and never goes backwards; a change of the factor never puts a factor-1
stamp ahead of the wall clock.
"""
from __future__ import annotations

import math

from vibsync_ros.ros.pacing import StepPacer, TwinClock, stamp_time

DT = 1e-3


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def take(pacer: StepPacer, step: int) -> int:
    """Take every step due now; return the next step."""
    return step + pacer.steps_due(step)


def test_the_pacer_takes_measured_time_times_the_factor_and_drops_a_long_lag():
    clock = FakeClock()
    pacer = StepPacer(DT, 2.0, max_lag=0.05, clock=clock)
    clock.now += 0.0105
    assert pacer.steps_due(0) == 21             # 10.5 ms x 2 = 21 steps of 1 ms
    clock.now += 0.0002
    assert pacer.steps_due(21) == 0             # 0.4 ms due: kept for later
    clock.now += 0.0003
    assert pacer.steps_due(21) == 1             # 0.4 + 0.6 ms
    assert pacer.overruns == 0
    clock.now += 3.0
    assert pacer.steps_due(22) == 100           # capped at 50 ms of wall time, never a 6000-step burst
    assert pacer.overruns == 1
    assert math.isclose(pacer.lost_time, (3.0 - 0.05) * 2.0, rel_tol=1e-6)   # the dropped simulated time
    pacer.set_real_time_factor(0.0, 122)
    clock.now += 10.0
    assert pacer.steps_due(122) == 10           # free run: chunks of 10 ms of simulated time


def test_steps_not_taken_stay_due_without_drift():
    """A tick that stops early (its wall budget spent) leaves the rest due; due times do not drift."""
    clock = FakeClock()
    pacer = StepPacer(DT, 1.0, clock=clock)
    clock.now += 0.010
    assert pacer.steps_due(0) == 10
    assert pacer.steps_due(3) == 7               # only 3 taken: 7 still due
    step = 10
    for _ in range(100000):                      # 100 s more in ticks of 1 ms: one step each, no drift
        clock.now += 0.001
        due = pacer.steps_due(step)
        assert due == 1
        step += due
    assert pacer.overruns == 0 and math.isclose(pacer.wall_time(step), clock.now, abs_tol=1e-9)


def test_at_factor_1_stamps_are_the_wall_time_the_step_was_due_even_after_an_overrun():
    clock = FakeClock()
    pacer, twin = StepPacer(DT, 1.0, clock=clock), TwinClock(DT, 1.0)
    offset = 1.7e9 - clock.now           # steady clock -> wall clock
    step = take(pacer, 0)
    clock.now += 2.0                     # the twin stalls for 2 s
    step = take(pacer, step)
    assert pacer.overruns == 1
    # The stamp of the newest step is at most max_lag behind the wall clock, not 1.95 s.
    assert 0.0 <= (clock.now + offset) - stamp_time(twin, pacer, step, offset) <= 0.05 + 1e-9


def test_a_run_at_factor_0_then_1_never_stamps_ahead_of_the_wall_and_clock_never_goes_back():
    clock = FakeClock()
    offset = 1.7e9 - clock.now
    pacer, twin = StepPacer(DT, 1.0, clock=clock), TwinClock(DT, 1.0)
    published = []

    def stamp(step):
        return stamp_time(twin, pacer, step, offset)

    def publish_clock(step):
        if twin.clock_message_due(stamp(step)):
            published.append(stamp(step))

    clock.now += 1.0
    step = take(pacer, 0)
    publish_clock(step)
    assert not published                                  # factor 1 from the start: no /clock
    twin.set_real_time_factor(0.0, step, stamp(step))
    pacer.set_real_time_factor(0.0, step)
    for _ in range(1000):                                 # 10 s of simulated time in 0.1 s of wall time
        clock.now += 0.0001
        step += pacer.steps_due(step)
        publish_clock(step)
    assert published[0] >= offset + 101.0 - 1e-6          # /clock goes on from the wall time it left 1 at
    assert stamp(step) > clock.now + offset + 9.0          # running ahead of the wall clock
    twin.set_real_time_factor(1.0, step, stamp(step))
    pacer.set_real_time_factor(1.0, step)
    for _ in range(20000):                                # back at 1: 20 s of wall time
        clock.now += 0.001
        step += pacer.steps_due(step)
        assert stamp(step) <= clock.now + offset + 1e-6   # never ahead of the wall clock
        publish_clock(step)
    assert all(b > a for a, b in zip(published, published[1:]))   # /clock never went backwards
    assert published[-1] == stamp(step)                   # and follows the wall clock again once it caught up
    twin.set_real_time_factor(2.0, step, stamp(step))
    assert stamp(step) >= published[-1]


def test_a_twin_started_at_factor_0_counts_clock_from_zero():
    twin = TwinClock(DT, 0.0)
    assert twin.at(0, 5.0) == 0.0
    assert math.isclose(twin.at(1500, 5.0), 1.5)
    assert twin.clock_message_due(1.5) and not twin.clock_message_due(1.5)
