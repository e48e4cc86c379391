"""The twin's look-ahead (model/lookahead.py) in a thread of its own (issue 18 §4-5); no ROS here.

The stepping thread calls ``offer`` at each publish boundary; when a look-ahead is due it takes a
copy of the model and the estimator (lookahead.Snapshot, ~20 us) and hands it over. The worker
thread then runs, from that copy, the forecast (every ``forecast_period`` of simulated time and on
new inputs) and, while the rotors are held in step, the sudden-trip outlook of each motor (every
``trip_period``, and at once when the parameters or the loads change). ``current`` gives the
outputs the latest interface.Outlooks made for the model's present inputs (parameters and loads)
and not before a reset. The compiled look-ahead releases the GIL, so the stepping thread is not
held up; what the worker costs is CPU: ~17 ms per 10 s forecast, 60-100 ms per trip outlook on the
loaded 2-core machine (bench/bench_lookahead_cpu.py measures the node with it on and off), at most MAX_DUTY
of a core however fast the twin runs (at factor 1 its rests, 0.2-2 s, are shorter than the periods).
"""
from __future__ import annotations

import math
import threading
import time

from ..messages import HELD_STATES
from ..model import lookahead
from .interface import Outlooks

MAX_DUTY = 0.1
"""Largest share of the wall time the worker computes: after a job it rests (1 / MAX_DUTY - 1) x the job's time
before it takes the next, so that a twin run far faster than real time (where the periods of simulated time
come by quickly) spends at most a tenth of a core on its look-ahead. New model parameters (a fault, a trip: rare,
set one by one) end the rest: their outlook is what a plant asks for at that moment."""


class Foresight:
    """Look-ahead requests from the stepping thread, computed in a worker thread (module docstring)."""

    def __init__(self, *, forecast_horizon: float = lookahead.FORECAST_HORIZON, forecast_period: float = 4.0,
                 trip_period: float = 30.0, max_duty: float = MAX_DUTY, compiled: threading.Event | None = None):
        """``compiled``: set once the compiled model is there (precompile.background().done); the first look-ahead
        waits for it (it would compile in this process, beside the twin)."""
        self.compiled = compiled
        self.forecast_horizon = forecast_horizon
        self.rest = 1.0 / max_duty - 1.0   # the worker's rest after a job, in units of the job's time
        self.forecast_period = forecast_period
        self.trip_period = trip_period
        self.last_forecast = self.last_trips = -math.inf   # simulated time of the last requests [s]
        self.key = self.trip_key = None                    # the inputs of the last request, of the last trips
        self.setpoint_mark: tuple[float, float] | None = None   # (t, setpoint) of the last request
        self.margins: tuple = (None, None)                 # the last margins [N m s/rad]: the next search's guess
        self.latest = (None, math.inf, Outlooks())         # (key, snapshot time [s], outlooks): one assignment
        self.job = None
        self.idle = threading.Event()
        self.idle.set()
        self.closing = False
        self.new_parameters = False   # set by the stepping thread: the rest ends
        self.condition = threading.Condition()
        self.thread = threading.Thread(target=self._run, name="conveyor_twin_lookahead", daemon=True)
        self.thread.start()

    # --- the stepping thread -------------------------------------------------------------------------
    def offer(self, sim, estimator, state: str) -> None:
        """At a publish boundary: a copy of ``sim`` and ``estimator`` to the worker if a look-ahead is due."""
        key, held = (sim.parameters, tuple(sim.rotor_loads)), state in HELD_STATES
        if self.key is not None and key[0] is not self.key[0] and not self.idle.is_set():
            with self.condition:
                self.new_parameters = True
                self.condition.notify()
        if self.wanted(sim.t, key, held):
            self.request(lookahead.Snapshot.of(sim, estimator=estimator), key, held, sim.parameters.faults.motor_supply)

    def current(self, sim) -> Outlooks:
        """The latest outlooks if made for the present parameters and loads of ``sim`` and not before a reset."""
        key, t, outlooks = self.latest
        fresh = key == (sim.parameters, tuple(sim.rotor_loads)) and t <= sim.t
        return outlooks if fresh else Outlooks()

    def wanted(self, t: float, key, held: bool) -> bool:
        """Whether a request is due at simulated time t [s] for inputs ``key`` (parameters and loads), none in
        flight: a forecast every forecast_period or on new inputs; ``held`` in step, the trip outlooks every
        trip_period or on new inputs. A t before the last request (a reset) starts the periods again."""
        if t < self.last_forecast:
            self.last_forecast = self.last_trips = -math.inf
            self.setpoint_mark = None
        return self.idle.is_set() and (t >= self.last_forecast + self.forecast_period or key != self.key
                                       or self._trips_due(t, key, held))

    def _trips_due(self, t: float, key, held: bool) -> bool:
        return held and (key != self.trip_key or t >= self.last_trips + self.trip_period)

    def request(self, snapshot: lookahead.Snapshot, key, held: bool, supplied: tuple[bool, bool]) -> None:
        """Compute from ``snapshot`` (Snapshot.of with the estimator): the forecast, and, when due (``wanted``),
        the trip outlook of each supplied motor (both: ``supplied``) or, one without supply, of that one (its
        maintenance margin). The setpoint ramp assumed is the one since the last request."""
        t = snapshot.t
        rate = 0.0
        if self.setpoint_mark is not None and t > self.setpoint_mark[0]:
            rate = (snapshot.setpoint - self.setpoint_mark[1]) / (t - self.setpoint_mark[0])
        self.setpoint_mark = (t, snapshot.setpoint)
        rotors = None
        if self._trips_due(t, key, held):
            rotors = tuple(r for r in (1, 2) if supplied[r - 1] == all(supplied)) if any(supplied) else ()
            if key != self.trip_key:
                self.margins = (None, None)
            self.last_trips, self.trip_key = t, key
        self.last_forecast, self.key = t, key
        with self.condition:
            self.idle.clear()
            self.job = (snapshot, key, rate, rotors)
            self.condition.notify()

    # --- the worker thread ---------------------------------------------------------------------------
    def _run(self) -> None:
        if self.compiled is not None:
            self.compiled.wait()
        while True:
            with self.condition:
                self.condition.wait_for(lambda: self.job is not None or self.closing)
                if self.closing:
                    return
                job, self.job = self.job, None
            started = time.monotonic()
            self.latest = self._compute(*job)
            with self.condition:
                self.condition.wait_for(lambda: self.closing or self.new_parameters,
                                        (time.monotonic() - started) * self.rest)
                self.new_parameters = False
            self.idle.set()

    def _compute(self, snapshot: lookahead.Snapshot, key, rate: float, rotors: tuple | None) -> tuple:
        """(key, snapshot time, Outlooks); ``rotors`` None: the forecast only, the trip margins kept from the
        latest outlooks if made for the same inputs."""
        forecast = lookahead.forecast(snapshot, self.forecast_horizon, rate)
        if rotors is None:
            kept_key, _, kept = self.latest
            margins, slips = (kept.trip_margins, kept.slip_after) if kept_key == key else \
                ((math.nan, math.nan), (math.inf, math.inf))
            return key, snapshot.t, Outlooks(margins, slips, forecast)
        margins, slips = [math.nan, math.nan], [math.inf, math.inf]
        for rotor in rotors:
            outlook = lookahead.trip_outlook(snapshot, rotor, guess=self.margins[rotor - 1])
            margins[rotor - 1], slips[rotor - 1] = outlook.margin, outlook.out_of_step_after
            guesses = list(self.margins)
            guesses[rotor - 1] = outlook.margin_bearing_loss
            self.margins = tuple(guesses)
        return key, snapshot.t, Outlooks(tuple(margins), tuple(slips), forecast)

    def close(self) -> None:
        with self.condition:
            self.closing = True
            self.condition.notify()
