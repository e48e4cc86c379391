"""Pacing of fixed model steps from a steady clock, and the twin's clock (no ROS).

StepPacer: how many steps of dt are due now. Paced (real-time factor r > 0), step n is due at
the steady-clock time ``wall_time(n)`` of an anchor (wall time, step) set when the factor
changes: the twin follows the measured wall time, never the timer period. When it has fallen
more than ``max_lag`` of wall time behind, the excess is dropped (never run as a burst),
counted as an overrun, and the simulated time lost is summed in ``lost_time``. Free run
(r = 0): a fixed chunk of steps each call.

TwinClock: the time of every header stamp and of /clock (docs/ros_interface.md, "Time base"). At r = 1 it
is the wall clock (ROS time) at which the step was due, so that stamps agree with every
other node's clock however much simulated time overruns drop; at r != 1 it is simulated
time, counted from 0 when the twin starts at r != 1 and from the last stamp when r leaves 1,
so that /clock never goes backwards.
"""
from __future__ import annotations

import math
import time


class StepPacer:
    """Steps due for a model step ``dt`` [s] at ``real_time_factor`` [1] (0: free run)."""

    def __init__(self, dt: float, real_time_factor: float, chunk: float = 0.01, max_lag: float = 0.05,
                 clock=time.monotonic):
        self.dt = dt
        self.chunk_steps = max(1, round(chunk / dt))
        self.max_lag = max_lag
        self.clock = clock
        self.overruns = 0
        self.lost_time = 0.0  # simulated time dropped by overruns [s]
        self.set_real_time_factor(real_time_factor, 0)

    def set_real_time_factor(self, real_time_factor: float, step: int) -> None:
        """Change the target factor at step ``step``: that step is due now."""
        self.real_time_factor = real_time_factor
        self.restart(step)

    def restart(self, step: int) -> None:
        """Step ``step`` is due now (after a halt: the halted time is not due)."""
        self.anchor = (self.clock(), step)

    def wall_time(self, step: int) -> float:
        """Steady-clock time at which ``step`` is due [s] (paced only)."""
        wall, anchor_step = self.anchor
        return wall + (step - anchor_step) * self.dt / self.real_time_factor

    def steps_due(self, step: int) -> int:
        """Number of steps to take now, the next one being ``step``."""
        if self.real_time_factor == 0.0:
            return self.chunk_steps
        now = self.clock()
        lag = now - self.wall_time(step)
        if lag > self.max_lag:
            self.overruns += 1
            self.lost_time += (lag - self.max_lag) * self.real_time_factor
            self.anchor = (now - self.max_lag, step)
        wall, anchor_step = self.anchor
        return max(0, math.floor((now - wall) * self.real_time_factor / self.dt + 1e-9) - (step - anchor_step))


class TwinClock:
    """Time of the stamps and of /clock [s] for model step ``dt`` (see the module docstring)."""

    def __init__(self, dt: float, real_time_factor: float):
        self.dt = dt
        self.real_time = real_time_factor == 1.0
        self.base = (0.0, 0)          # (clock, step) from which simulated time counts when not real time
        self.latest_clock = -math.inf  # newest time published on /clock

    def at(self, step: int, wall: float) -> float:
        """The clock at ``step``, whose due time on the wall clock is ``wall`` [s] (used at factor 1)."""
        if self.real_time:
            return wall
        clock, base_step = self.base
        return clock + (step - base_step) * self.dt

    def set_real_time_factor(self, real_time_factor: float, step: int, wall: float) -> None:
        """The factor changes at ``step`` (due at ``wall``): simulated time goes on from here, never back."""
        now = self.at(step, wall)
        self.real_time = real_time_factor == 1.0
        if not self.real_time:
            self.base = (max(now, self.latest_clock), step)

    @property
    def in_use(self) -> bool:
        """Whether /clock is published: at factor != 1, and at 1 once it has been."""
        return not self.real_time or self.latest_clock != -math.inf

    def clock_message_due(self, time_now: float) -> bool:
        """Whether /clock should carry ``time_now``: while in use, and never backwards (after a fast run it
        waits until the wall clock has caught up)."""
        if not self.in_use or time_now <= self.latest_clock:
            return False
        self.latest_clock = time_now
        return True


def stamp_time(clock: TwinClock, pacer: StepPacer, step: int, wall_offset: float) -> float:
    """The twin clock at ``step`` [s]: at factor 1 the ROS wall time at which the step was due (its steady-clock
    due time plus ``wall_offset``, the wall clock less the steady clock [s]), else simulated time."""
    wall = wall_offset + pacer.wall_time(step) if clock.real_time else 0.0
    return clock.at(step, wall)
