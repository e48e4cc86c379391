"""Issue 18 §4-6 in the node's parts without DDS: the look-ahead worker (ros/foresight.py) and the status text
(ros/interface.py): a tripped rotor that slips is out of step and no text gives it a margin; held, the margin is the
look-ahead's, the static one labelled; a forecast state change makes the status WARN."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402

from vibsync_ros.model import analysis, batch, lookahead  # noqa: E402
from vibsync_ros.model import equations as eq  # noqa: E402
from vibsync_ros.model.estimator import SynchronizationEstimator  # noqa: E402
from vibsync_ros.model.simulation import ConveyorSimulation  # noqa: E402
from vibsync_ros.ros.foresight import MAX_DUTY, Foresight  # noqa: E402
from vibsync_ros.ros.interface import ActiveFaults, Outlooks, synchronization_status  # noqa: E402
from vibsync_ros.scenario import load_preset  # noqa: E402
from vibsync_ros.testing import wait_until  # noqa: E402

OMEGA_S = 157.08


def _held_twin(faults=None):
    """Row 5b held desired at 50 Hz (started on the orbit, run 6 s) with its estimator, as the node has them."""
    parameters = load_preset("table1_5b_7c")
    if faults:
        parameters = parameters.replace("faults", **faults)
    sim = ConveyorSimulation(parameters)
    sim.set_speed_setpoint(OMEGA_S)
    omega = 156.6
    a = analysis.general_steady_state(parameters, omega, math.pi, damping=True)
    sim.y[:6], sim.y[eq.N_DOF:eq.N_DOF + 6] = a.real, (1j * omega * a).real
    sim.y[eq.PHI2], sim.y[eq.N_DOF + eq.PHI1], sim.y[eq.N_DOF + eq.PHI2], sim.omega_s = math.pi, omega, omega, OMEGA_S
    estimator = SynchronizationEstimator(parameters, 0.01)
    estimator.update(sim.sample())
    times = 0.01 * np.arange(1, 601)
    batch.advance(sim, estimator, times, np.full(600, 10, np.int64), np.full(600, OMEGA_S), np.zeros(600),
                  np.zeros(600))
    assert estimator.last_status.state == "desired"
    return sim, estimator


def _ask(foresight: Foresight, sim, estimator, key, held=True) -> Outlooks:
    """A request as the stepping thread makes it, and the outlooks once the worker is done."""
    supplied = tuple(sim.parameters.faults.motor_supply)
    foresight.request(lookahead.Snapshot.of(sim, estimator=estimator), key, held, supplied)
    assert foresight.idle.wait(30.0)
    return foresight.latest[2]


def test_the_worker_gives_both_trip_margins_and_the_forecast_from_a_copy():
    """Held desired at 50 Hz: a sudden trip of either motor survives 1.20 N m more resistance (0.0076 N m s/rad,
    test_lookahead.py); the forecast sees no change. A request in the trip period with the same inputs computes the
    forecast only and keeps the margins; new inputs (a fault, a load) compute the trips again at once."""
    sim, estimator = _held_twin()
    foresight = Foresight(forecast_period=4.0, trip_period=30.0, max_duty=1.0)
    try:
        y, key = sim.y.copy(), (sim.parameters, tuple(sim.rotor_loads))
        assert foresight.wanted(sim.t, key, True)
        foresight.offer(sim, estimator, "desired")
        assert foresight.idle.wait(30.0)
        np.testing.assert_array_equal(sim.y, y)
        outlooks = foresight.current(sim)
        assert outlooks.trip_margins == (pytest.approx(1.196, abs=0.01), pytest.approx(1.196, abs=0.01))
        assert outlooks.slip_after == (math.inf, math.inf)
        assert outlooks.forecast.state == "desired" and not outlooks.forecast.changes
        assert outlooks.forecast.horizon == pytest.approx(10.0)
        assert not foresight.wanted(sim.t + 3.9, key, True) and foresight.wanted(sim.t + 4.0, key, True)
        assert foresight.wanted(sim.t + 1.0, "a load", False)
        again = _ask(foresight, sim, estimator, key)                 # in the trip period: the forecast only
        assert again.trip_margins == outlooks.trip_margins and again.forecast is not outlooks.forecast
        assert math.isnan(_ask(foresight, sim, estimator, "a load", held=False).trip_margins[0])
        assert not math.isnan(_ask(foresight, sim, estimator, "a load").trip_margins[0])
        assert foresight.current(sim) == Outlooks()                  # made for other inputs than sim's
        assert not foresight.wanted(sim.t + 1.0, "a load", True)     # trips and forecast made for these inputs
        assert foresight.wanted(0.0, "a load", False)                # a reset: time starts again
    finally:
        foresight.close()


def test_the_worker_gives_a_tripped_rotors_maintenance_margin_by_look_ahead():
    """Motor 2 off with 0.012 N m s/rad more bearing loss: rotor 2 falls out of step (about a second later); the
    look-ahead's margin is negative, the other motor's trip is not computed (both would be off)."""
    sim, estimator = _held_twin()
    sim.set_parameters(sim.parameters.replace("faults", motor_supply=(True, False), bearing_loss=(0.0, 0.012)))
    foresight = Foresight(max_duty=1.0)
    try:
        outlooks = _ask(foresight, sim, estimator, "tripped")
    finally:
        foresight.close()
    assert math.isnan(outlooks.trip_margins[0]) and outlooks.trip_margins[1] < -0.5
    assert 0.3 < outlooks.slip_after[1] < 3.0
    assert outlooks.forecast.next_state == "unsynchronized" and outlooks.forecast.change_in < 3.0


def test_the_worker_computes_at_most_a_tenth_of_the_time_however_fast_it_is_asked():
    """A twin far faster than real time: a forecast due at every publication; the worker rests between jobs."""
    sim, estimator = _held_twin()
    foresight = Foresight(forecast_period=0.01, trip_period=3600.0)
    busy = []
    compute = foresight._compute

    def timed(*job):
        started = time.monotonic()
        result = compute(*job)
        busy.append(time.monotonic() - started)
        return result

    foresight._compute = timed
    key = (sim.parameters, tuple(sim.rotor_loads))
    try:
        started, t = time.monotonic(), sim.t
        while time.monotonic() - started < 3.0:
            t += 0.01
            if foresight.wanted(t, key, False):
                foresight.request(lookahead.Snapshot.of(sim, estimator=estimator), key, False, (True, True))
            time.sleep(0.001)
        wall = time.monotonic() - started
    finally:
        foresight.close()
    assert len(busy) >= 2 and sum(busy) / wall < 1.5 * MAX_DUTY, (busy, wall)


def test_new_parameters_end_the_workers_rest_so_a_trip_gets_its_margin_at_once():
    """After a job the worker rests 9x its time (MAX_DUTY); a trip (new parameters) offered meanwhile is computed
    when the current job ends, not after the rest."""
    sim, estimator = _held_twin()
    foresight = Foresight(forecast_period=4.0, trip_period=30.0)
    compute = foresight._compute

    def slow(*job):                     # a job of more than 1.5 s: a rest of more than 13.5 s after it
        time.sleep(1.5)
        return compute(*job)

    foresight._compute = slow
    try:
        foresight.offer(sim, estimator, "desired")
        tripped = sim.parameters.replace("faults", motor_supply=(True, False))
        sim.set_parameters(tripped)
        started = time.monotonic()
        wait_until(lambda: foresight.offer(sim, estimator, "desired") or foresight.current(sim) != Outlooks(),
                   40.0, "the tripped rotor's outlook", poll=0.01)
        assert time.monotonic() - started < 11.0        # two jobs (3 s and their look-aheads), no rest between
        assert foresight.current(sim).trip_margins[1] == pytest.approx(1.2, abs=0.1)
    finally:
        foresight.close()


def status_like(**values):
    from vibsync_ros.model.estimator import SyncStatus
    base = dict(t=1.0, state="desired", alpha=math.pi, alpha_rate=0.0, phase_lag=0.0, slip_count=0, omega=157.0,
                delta_m_load=0.0, m_sync_max=0.8, margin=0.8, c_factor=0.8, machine_class="conveyor",
                predicted_state="desired", nearest_transition=math.nan)
    return SyncStatus(**{**base, **values})


TRIPPED = ActiveFaults(("motor_supply[2] = false",), static_margin=1.57, tripped=2)
NOTHING_YET = Outlooks()


def _status(state="desired", faults=TRIPPED, outlooks=NOTHING_YET, **values):
    status = synchronization_status(status_like(state=state, **values), OMEGA_S, "twin", 0.1, 5.0, faults=faults,
                                    outlooks=outlooks)
    return status.level, status.message, {kv.key: kv.value for kv in status.values}


def test_a_tripped_rotor_that_slips_is_out_of_step_and_has_no_margin():
    for outlooks in (Outlooks(), Outlooks((math.nan, 1.2)), Outlooks((math.nan, -0.4), (math.inf, 1.1))):
        level, message, values = _status("unsynchronized", outlooks=outlooks, slip_count=3)
        assert level == DiagnosticStatus.ERROR
        assert message == ("unsynchronized state; fault: motor_supply[2] = false "
                           "(rotor 2 out of step: the trough does not keep it)")
        assert values["tripped_rotor"] == "out of step" and values["maintenance_margin_nm"] == "none"
        assert values["trip_margin_1_nm"] == values["trip_margin_2_nm"] == "none"
        assert values["static_maintenance_margin_nm"] == "1.57"       # labelled static, as a value only


def test_a_held_tripped_rotor_has_the_look_aheads_margin_and_the_static_one_labelled():
    level, message, values = _status(outlooks=Outlooks((math.nan, 1.196)))
    assert level == DiagnosticStatus.WARN
    assert message.endswith("(rotor 2 kept in step through the trough: maintenance margin +1.2 N m by look-ahead, "
                            "static +1.57 N m)")
    assert values["tripped_rotor"] == "in step" and values["maintenance_margin_nm"] == "1.196"
    _, message, _ = _status(outlooks=Outlooks((math.nan, -0.69), (math.inf, 1.08)))
    assert message.endswith("(rotor 2 in step now, out of step in 1.08 s by look-ahead: maintenance margin -0.69 N m, "
                            "static +1.57 N m)")
    _, message, values = _status()
    assert message.endswith("(rotor 2 in step through the trough; look-ahead pending, static +1.57 N m)")
    assert values["maintenance_margin_nm"] == "none"


def test_healthy_trip_margins_and_a_forecast_change_warn():
    healthy = ActiveFaults()
    level, message, values = _status(faults=healthy, outlooks=Outlooks((1.2, 1.19)))
    assert (level, message) == (DiagnosticStatus.OK, "desired")
    assert (values["trip_margin_1_nm"], values["trip_margin_2_nm"]) == ("1.2", "1.19")
    assert values["tripped_rotor"] == "none" and values["forecast_state"] == "none"
    ahead = lookahead.Forecast(1.0, 10.0, "undesired", ((3.2, "unsynchronized"), (4.0, "undesired")), -0.51)
    level, message, values = _status(faults=healthy, outlooks=Outlooks((1.2, 1.19), forecast=ahead))
    assert (level, message) == (DiagnosticStatus.WARN, "desired; forecast: unsynchronized in 3.2 s")
    assert (values["forecast_state"], values["next_state"], values["next_change_in_s"]) == (
        "undesired", "unsynchronized", "3.2")
    steady = lookahead.Forecast(1.0, 10.0, "desired", (), 0.0)
    level, _, values = _status(faults=healthy, outlooks=Outlooks(forecast=steady))
    assert level == DiagnosticStatus.OK and values["next_state"] == "none" and values["next_change_in_s"] == "none"
