"""The vibration monitor (model/vibration_monitor.py) on synthetic IMU signals with known answers.

The synthetic trough is driven like eq 2.11: two counter-rotating unbalances give the forces
F_x = cos phi1 + cos phi2, F_y = sin phi1 - sin phi2; the trough answers with an acceleration
of GAIN_X F_x across and GAIN_Y F_y along the trough at C and a rocking acceleration GAIN_PSI F_x
about z (alpha = pi: straight line along y; alpha = 0: across, with rocking; eq 2.15). The IMU
reads the specific force at the sensor, with gravity, a small static tilt and some second-harmonic
content (second-order kinematics), and the angular velocity.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vibsync_ros.model.equations import PHI, PSI, THETA
from vibsync_ros.model.estimator import STATES
from vibsync_ros.model.estimator import STATES as TWIN_STATES
from vibsync_ros.model.parameters import ParameterError
from vibsync_ros.model.vibration_monitor import MonitorSettings, VibrationMonitor, horizontal_ellipse

RATE = 100.0             # [Hz] samples per second (the twin's publish_rate)
OMEGA = 150.0            # [rad/s] rotor speed
GAIN_X, GAIN_Y = -20.0, -25.0   # [m/s^2] acceleration at C per unit force (over resonance: opposite to the force)
GAIN_PSI = -60.0         # [rad/s^2] rocking acceleration per unit F_x
GRAVITY = 9.80665
TILT = (0.08, -0.05)     # [m/s^2] static specific force in x, y from a slightly tilted mounting
HARMONIC = 0.03          # second-harmonic content relative to the fundamental
NOISE = 0.1              # white noise: 10 % of the RMS of the vibration, per vector
DESIRED, UNDESIRED = math.pi, 0.0


def conveyor_imu(times, phi1, phi2, omega1, omega2, position=(0.0, 0.0, 0.0)):
    """(specific force N x 3 [m/s^2], angular velocity N x 3 [rad/s]) at a sensor at ``position`` from C."""
    f_x = np.cos(phi1) + np.cos(phi2)
    f_y = np.sin(phi1) - np.sin(phi2)
    psi_acc = GAIN_PSI * f_x
    psi_rate = GAIN_PSI * (np.sin(phi1) / omega1 + np.sin(phi2) / omega2)
    r_x, r_y, r_z = position
    force = np.column_stack([
        GAIN_X * f_x - psi_acc * r_y - psi_rate ** 2 * r_x + TILT[0],
        GAIN_Y * f_y + psi_acc * r_x - psi_rate ** 2 * r_y + TILT[1],
        np.full_like(times, GRAVITY)])
    force[:, :2] += HARMONIC * np.column_stack([GAIN_X * np.cos(2 * phi1), GAIN_Y * np.sin(2 * phi1)])
    rate = np.column_stack([np.zeros_like(times), np.zeros_like(times), psi_rate])
    return force, rate


def signals(alpha=DESIRED, seconds=6.0, omega1=OMEGA, omega2=None, rate=RATE, position=(0.0, 0.0, 0.0)):
    """Times and IMU samples of rotors at constant speeds, alpha = phi2 - phi1 at t = 0."""
    omega2 = omega1 if omega2 is None else omega2
    times = np.arange(0.0, seconds, 1.0 / rate)
    force, gyro = conveyor_imu(times, omega1 * times + 0.3, omega2 * times + 0.3 + alpha, omega1, omega2, position)
    return times, force, gyro


def with_noise(values, level=NOISE, seed=0):
    """White noise of ``level`` x the RMS of the vibration (about the mean) of each vector, on every axis."""
    rms = math.sqrt(np.sum(np.var(values, axis=0)))
    return values + level * rms * np.random.default_rng(seed).standard_normal(values.shape)


def run(times, force, gyro, **settings):
    """Feed every sample to a fresh monitor; returns it and the status after each sample."""
    monitor = VibrationMonitor(MonitorSettings(**settings))
    statuses = []
    for t, f, w in zip(times, force, gyro):
        monitor.add(t, f, w)
        statuses.append(monitor.status)
    return monitor, statuses


def final(times, force, gyro, **settings):
    return run(times, force, gyro, **settings)[0].status


def test_the_states_have_the_twins_names():
    assert STATES == TWIN_STATES


def test_straight_line_motion_along_the_trough_is_desired():
    status = final(*signals(DESIRED))
    assert status.state == "desired"
    assert status.direction == pytest.approx(0.0, abs=0.01)
    assert status.ellipticity == pytest.approx(0.0, abs=0.01)
    assert status.amplitude == pytest.approx(2 * abs(GAIN_Y), rel=0.01)
    assert status.along_amplitude == pytest.approx(2 * abs(GAIN_Y), rel=0.01)
    assert status.across_amplitude == pytest.approx(0.0, abs=0.05)
    assert status.displacement == pytest.approx(2 * abs(GAIN_Y) / OMEGA ** 2, rel=0.01)
    assert status.rotor_speed == pytest.approx(OMEGA, abs=0.05)
    assert status.frequency == pytest.approx(OMEGA / (2 * math.pi), abs=0.01)
    assert status.rocking == pytest.approx(0.0, abs=1e-6)
    assert status.sample_rate == pytest.approx(RATE)
    assert not status.sample_rate_low


def test_motion_across_the_trough_with_rocking_about_z_is_undesired():
    status = final(*signals(UNDESIRED))
    assert status.state == "undesired"
    assert abs(status.direction) == pytest.approx(math.pi / 2, abs=0.01)
    assert status.amplitude == pytest.approx(2 * abs(GAIN_X), rel=0.01)
    assert status.along_amplitude == pytest.approx(0.0, abs=0.05)
    assert status.rocking == pytest.approx(2 * abs(GAIN_PSI) / OMEGA ** 2, rel=0.01)


def test_the_sensor_position_takes_the_rocking_out_of_a_sensor_beside_the_centre_line():
    """At x = 0.5 m from C the rocking adds 2 x 60 x 0.5 = 60 m/s^2 along y, more than the 40 m/s^2 across."""
    position = (0.5, 0.4, 0.0)
    times, force, gyro = signals(UNDESIRED, position=position)
    fooled = final(times, force, gyro)
    assert fooled.state == "desired"  # what a monitor that does not know where its sensor is says
    status = final(times, force, gyro, sensor_position=position)
    assert status.state == "undesired"
    assert abs(status.direction) == pytest.approx(math.pi / 2, abs=0.02)
    assert status.amplitude == pytest.approx(2 * abs(GAIN_X), rel=0.02)


@pytest.mark.parametrize("alpha, state", [(DESIRED, "desired"), (UNDESIRED, "undesired")])
def test_white_noise_at_10_percent_of_the_signal_changes_neither_state_nor_figures(alpha, state):
    times, force, gyro = signals(alpha)
    clean = final(times, force, gyro)
    monitor, statuses = run(times, with_noise(force, seed=1), with_noise(gyro, seed=2))
    settled = [s for s, t in zip(statuses, times) if t > 2.5]
    assert {s.state for s in settled} == {state}
    noisy = monitor.status
    assert noisy.amplitude == pytest.approx(clean.amplitude, rel=0.03)
    assert noisy.rotor_speed == pytest.approx(clean.rotor_speed, abs=0.3)
    assert noisy.direction == pytest.approx(clean.direction, abs=0.05) or \
        abs(noisy.direction) == pytest.approx(abs(clean.direction), abs=0.05)
    assert noisy.ellipticity < 0.1
    assert noisy.rocking == pytest.approx(clean.rocking, rel=0.05, abs=1e-3)


def test_rotors_at_different_speeds_draw_an_ellipse_and_are_unsynchronized():
    """Twenty rad/s apart the window resolves the two speeds: at the dominant one a single rotating force."""
    status = final(*signals(omega1=OMEGA, omega2=OMEGA - 20.0))
    assert status.state == "unsynchronized"
    assert status.ellipticity == pytest.approx(abs(GAIN_X / GAIN_Y), abs=0.1)
    assert min(abs(status.rotor_speed - OMEGA), abs(status.rotor_speed - (OMEGA - 20.0))) < 0.5


def test_a_slow_beat_turns_the_vibration_direction_and_is_unsynchronized():
    """One rad/s apart (a 6.3 s beat): each window sees a straight line, but its direction turns."""
    times, force, gyro = signals(omega1=OMEGA + 0.5, omega2=OMEGA - 0.5, seconds=12.0)
    _, statuses = run(times, with_noise(force), with_noise(gyro, seed=3))
    late = [s for s, t in zip(statuses, times) if t > 3.0]
    assert sum(s.state == "unsynchronized" for s in late) / len(late) > 0.9
    assert max(s.drift_rate for s in late) > 0.3
    assert np.nanmedian([s.ellipticity for s in late]) < 0.2


def test_the_rotor_speed_follows_a_ramp_and_a_slow_ramp_is_no_start():
    """Fig. 7's 0.51 rad/s^2 down from 150 rad/s, locked in the desired state."""
    times = np.arange(0.0, 20.0, 1.0 / RATE)
    omega = OMEGA - 0.51 * times
    phase = OMEGA * times - 0.255 * times ** 2
    force, gyro = conveyor_imu(times, phase, phase + DESIRED, omega, omega)
    _, statuses = run(times, with_noise(force), with_noise(gyro, seed=4))
    settled = [(s, t) for s, t in zip(statuses, times) if t > 2.0]
    assert {s.state for s, _ in settled} == {"desired"}
    # The window's speed is that of its middle, half a window before its end.
    assert max(abs(s.rotor_speed - (OMEGA - 0.51 * (t - 0.5))) for s, t in settled) < 0.3
    assert np.median([s.rotor_acceleration for s, _ in settled]) == pytest.approx(-0.51, abs=0.1)


def test_a_start_up_is_starting_until_the_speed_has_settled():
    """Run-up at 30 rad/s^2 to 150 rad/s (reached at 5 s), then constant: starting, then desired."""
    times = np.arange(0.0, 10.0, 1.0 / RATE)
    ramp_end = OMEGA / 30.0
    omega = np.minimum(30.0 * times, OMEGA)
    phase = np.where(times < ramp_end, 15.0 * times ** 2, OMEGA * (times - ramp_end) + 15.0 * ramp_end ** 2)
    force, gyro = conveyor_imu(times, phase, phase + DESIRED, np.maximum(omega, 1.0), np.maximum(omega, 1.0))
    scale = np.minimum(omega / OMEGA, 1.0)[:, None] ** 2          # the unbalance force grows with omega^2
    force[:, :2] = (force[:, :2] - TILT) * scale + TILT
    gyro *= scale
    _, statuses = run(times, force, gyro)
    states = [s.state for s in statuses]
    assert set(states[: int(ramp_end * RATE)]) == {"starting"}
    assert states[-1] == "desired"
    first_desired = times[states.index("desired")]
    assert ramp_end < first_desired < ramp_end + 2.5


def test_irregular_and_missing_samples_give_the_same_answer():
    times, force, gyro = signals(UNDESIRED)
    rng = np.random.default_rng(5)
    jittered = times + rng.uniform(-0.3, 0.3, times.size) / RATE
    kept = rng.random(times.size) > 0.3                               # 30 % of the samples lost
    force, gyro = conveyor_imu(jittered, OMEGA * jittered + 0.3, OMEGA * jittered + 0.3 + UNDESIRED, OMEGA, OMEGA)
    regular = final(*signals(UNDESIRED))
    status = final(jittered[kept], force[kept], gyro[kept])
    assert status.state == "undesired"
    assert status.amplitude == pytest.approx(regular.amplitude, rel=0.01)
    assert status.rotor_speed == pytest.approx(regular.rotor_speed, abs=0.05)
    assert status.rocking == pytest.approx(regular.rocking, rel=0.01)
    assert status.received_rate == pytest.approx(0.7 * RATE, rel=0.1)
    assert status.sample_rate > 0.9 * RATE        # losses leave the sensor's rate as it is


def test_a_burst_of_lost_samples_holds_the_state_until_the_window_fills_again():
    """80 % of the samples lost for 1.5 s (a busy reader on a best-effort link): too few to judge."""
    times, force, gyro = signals(UNDESIRED, seconds=8.0)
    burst = (times > 4.0) & (times < 5.5)
    kept = ~burst | (np.arange(times.size) % 5 == 0)
    _, statuses = run(times[kept], force[kept], gyro[kept])
    during = [s for s, t in zip(statuses, times[kept]) if 4.8 < t < 5.5]
    assert during and all(s.held and s.state == "undesired" for s in during)
    assert all(s.received_rate < 0.5 * RATE and s.sample_rate == pytest.approx(RATE) for s in during)
    assert not statuses[-1].held and statuses[-1].state == "undesired"


def test_non_finite_and_out_of_order_samples_are_rejected_and_counted():
    times, force, gyro = signals(DESIRED)
    monitor = VibrationMonitor(MonitorSettings())
    bad = 0
    for i, (t, f, w) in enumerate(zip(times, force, gyro)):
        assert monitor.add(t, f, w)
        if i % 50 == 7:
            for sample in ((t + 0.001, (math.nan, 0.0, 9.8), w), (t + 0.001, f, (0.0, math.inf, 0.0)),
                           (math.nan, f, w), (t, f, w), (t - 0.005, f, w), (t + 0.001, (1.0, 2.0), w),
                           (t + 0.001, f, None)):
                assert not monitor.add(*sample)
                bad += 1
    status = monitor.status
    assert status.samples_rejected == monitor.samples_rejected == bad
    assert status.state == "desired"
    assert status.amplitude == pytest.approx(final(times, force, gyro).amplitude, rel=1e-6)


def test_a_source_restarting_its_clock_restarts_the_monitor():
    times, force, gyro = signals(DESIRED)
    monitor, _ = run(times, force, gyro)
    assert monitor.status.state == "desired"
    assert monitor.add(0.0, force[0], gyro[0])
    assert monitor.status.state == "starting"
    assert monitor.samples_rejected == 0


def test_a_sample_rate_below_three_per_period_of_max_rotor_speed_is_flagged():
    """60 Hz sampling of 15 Hz: fine for the fundamental, but below 3 x 30 Hz for rotor speeds up to 188.5 rad/s."""
    omega = 2 * math.pi * 15.0
    times, force, gyro = signals(UNDESIRED, omega1=omega, rate=60.0)
    status = final(times, force, gyro)
    assert status.state == "undesired" and status.rotor_speed == pytest.approx(omega, abs=0.1)
    assert status.sample_rate_low
    assert not final(times, force, gyro, max_rotor_speed=100.0).sample_rate_low   # needs 47.7 Hz


def test_no_vibration_is_starting():
    times = np.arange(0.0, 3.0, 1.0 / RATE)
    still = np.tile([TILT[0], TILT[1], GRAVITY], (times.size, 1))
    status = final(times, with_noise(still + 0.01 * np.random.default_rng(6).standard_normal(still.shape)),
                   np.zeros_like(still))
    assert status.state == "starting"
    assert math.isnan(status.amplitude)


def test_the_ellipse_of_known_phasors():
    line = horizontal_ellipse(0.0, 2.0)
    assert (line.major, line.minor, line.direction, line.ellipticity) == pytest.approx((2.0, 0.0, 0.0, 0.0))
    across = horizontal_ellipse(3.0j, 0.0)
    assert (across.major, across.direction) == pytest.approx((3.0, math.pi / 2))
    diagonal = horizontal_ellipse(1.0, -1.0)           # x = -y: from y towards -x
    assert (diagonal.major, diagonal.direction) == pytest.approx((math.sqrt(2), -math.pi / 4))
    circle = horizontal_ellipse(1.0, -1.0j)
    assert circle.ellipticity == pytest.approx(1.0)


@pytest.mark.parametrize("changes, message", [
    (dict(window=0.0), "window = 0.0 is out of range: allowed [0.2, 60] s"),
    (dict(min_snr=math.nan), "min_snr = nan is out of range"),
    (dict(sensor_position=(0.0, 0.1)), "sensor_position = (0.0, 0.1): expected 3 numbers [m]"),
    (dict(sensor_position=(0.0, 0.0, 500.0)), "allowed [-100, 100] m"),
    (dict(drift_exit=0.5, drift_enter=0.3), "drift_exit = 0.5 rad/s must not exceed drift_enter = 0.3 rad/s"),
    (dict(update_period=2.0), "update_period = 2 s must not exceed window = 1 s"),
    (dict(start_rate=20.0), "start_rate = 20 rad/s^2 must not exceed restart_rate = 10 rad/s^2"),
    (dict(max_ellipticity=True), "max_ellipticity = True is out of range"),
])
def test_settings_out_of_range_are_refused_with_the_field_and_its_range(changes, message):
    with pytest.raises(ParameterError) as error:
        MonitorSettings(**changes)
    assert message in str(error.value)


# --- the full model ---------------------------------------------------------------------------------------

def model_imu(sample, gravity=(0.0, 0.0, -GRAVITY)):
    """The twin's virtual IMU at P (docs/ros_interface.md: REP-145 specific force and angular velocity, body axes)."""
    body, rates = sample.body, sample.body_velocity
    to_body = Rotation.from_rotvec([body[PHI], body[THETA], body[PSI]]).inv()
    return (to_body.apply(sample.point_acceleration - np.asarray(gravity)),
            to_body.apply([rates[PHI], rates[THETA], rates[PSI]]))


@pytest.mark.slow
def test_over_the_fig7_ramp_with_10_percent_noise_the_monitor_agrees_with_the_twins_estimator():
    """Issue 14 §3 offline: >= 95 % agreement outside 2 s around each switch of the estimator's state."""
    from vibsync_ros.runner import run_scenario_per_sample
    from vibsync_ros.scenario import load_scenario

    times, twin, force, gyro = [], [], [], []

    def record(sample, status):
        f, w = model_imu(sample)
        times.append(sample.t), twin.append(status.state), force.append(f), gyro.append(w)

    run_scenario_per_sample(load_scenario("fig7"), [record])
    times = np.array(times)
    _, statuses = run(times, with_noise(np.array(force), seed=7), with_noise(np.array(gyro), seed=8))
    switches = [times[i] for i in range(1, len(twin)) if twin[i] != twin[i - 1]]
    compared = np.array([min(abs(t - s) for s in switches) > 2.0 for t in times])
    agree = np.array([s.state == state for s, state in zip(statuses, twin)])
    assert len(switches) == 7
    assert agree[compared].mean() >= 0.95, agree[compared].mean()
