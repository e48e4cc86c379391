"""Pacing of fixed model steps from a steady clock (no ROS): how many steps are due now.

Paced mode (real-time factor r > 0): the simulated time due grows by the measured wall
time elapsed times r; whole steps of dt are taken from it. At most ``max_lag`` seconds
of wall time are caught up at once: beyond that the excess is dropped (never bursted)
and counted as an overrun. Free run (r = 0): a fixed chunk of steps each call.
"""
from __future__ import annotations

import math
import time


class StepPacer:
    """Steps due per call for a model step ``dt`` [s] at ``real_time_factor`` [1] (0: free run)."""

    def __init__(self, dt: float, real_time_factor: float, chunk: float = 0.01, max_lag: float = 0.05,
                 clock=time.monotonic):
        self.dt = dt
        self.chunk_steps = max(1, round(chunk / dt))
        self.max_lag = max_lag
        self.clock = clock
        self.overruns = 0
        self.set_real_time_factor(real_time_factor)

    def set_real_time_factor(self, real_time_factor: float) -> None:
        """Change the target factor; the time due restarts from now."""
        self.real_time_factor = real_time_factor
        self.last = self.clock()
        self.due = 0.0

    def steps_due(self) -> int:
        """Number of model steps to take now."""
        if self.real_time_factor == 0.0:
            return self.chunk_steps
        now = self.clock()
        elapsed, self.last = now - self.last, now
        if elapsed > self.max_lag:
            self.overruns += 1
            elapsed = self.max_lag
        self.due += elapsed * self.real_time_factor
        steps = math.floor(self.due / self.dt + 1e-9)
        self.due -= steps * self.dt
        return steps
