"""The IMU as a real sensor (model/imu.py, issue 19 §4): rate, noise density, bias, saturation, quantization,
dropouts and the seed, each against numbers; the default sensor is today's ideal IMU bit for bit."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import signal

from vibsync_ros.model.imu import ImuSensor
from vibsync_ros.model.parameters import ImuParameters, ParameterError, from_dict, load_preset, to_dict
from vibsync_ros.model.simulation import ConveyorSimulation

DT = 1e-3


@pytest.fixture(scope="module")
def parameters():
    return load_preset("fig9_a")


def running(parameters, path="fast", dt=DT, seconds=1.0):
    """A simulation whose rotors have run up for ``seconds`` (a vibrating trough)."""
    simulation = ConveyorSimulation(parameters, dt=dt, point_p=(0.1, 0.4, 0.05), path=path)
    simulation.set_speed_setpoint(0.9 * parameters.omega_base)
    simulation.step(round(seconds / dt))
    return simulation


@pytest.mark.parametrize("path", ["fast", "reference"])
def test_the_default_sensor_reads_the_model_bit_for_bit(parameters, path):
    """Noise-free by default, at the state rate (here every 10 steps of 1 ms): the readings equal Sample.imu_* at
    those samples, exactly."""
    sensed, sampled = running(parameters, path, seconds=0.2), running(parameters, path, seconds=0.2)
    sensor = ImuSensor(ImuParameters(), DT, output_steps=10)
    for n in (10, 30, 7, 13):   # calls that do not end on a sample: the sensor keeps its own period
        samples = sensor.advance(sensed, n)
        truth, done = [], 0
        for steps in samples.steps.tolist():
            sampled.step(steps - done)
            done = steps
            sample = sampled.sample()
            truth.append((sample.imu_specific_force, sample.imu_angular_velocity, sample.imu_orientation))
        sampled.step(n - done)
        assert samples.kept.all()
        for i, (force, rate, orientation) in enumerate(truth):
            assert np.array_equal(samples.specific_force[i], force)
            assert np.array_equal(samples.angular_velocity[i], rate)
            assert np.array_equal(samples.orientation[i], orientation)
        assert np.array_equal(sensed.y, sampled.y) and sensed.t == pytest.approx(sampled.t, abs=1e-12)
    assert [len(sensor.advance(sensed, n)) for n in (10, 5, 5, 4)] == [1, 0, 1, 0]


def test_stepping_with_the_sensor_is_stepping_without_it(parameters):
    """The sensor reads the state between steps: the state after n steps is the same as ``step(n)``'s, bit for bit."""
    sensed, plain = running(parameters, seconds=0.3), running(parameters, seconds=0.3)
    sensor = ImuSensor(ImuParameters(rate=1000.0, accel_noise_density=0.01), DT)
    sensor.advance(sensed, 777)
    plain.step(777)
    assert np.array_equal(sensed.y, plain.y) and sensed.omega_s == plain.omega_s and sensed.t == plain.t


def test_rate_is_independent_of_the_output_rate_and_bounded_by_the_step():
    assert ImuSensor(ImuParameters(rate=2000.0), 5e-4).steps_per_sample == 1
    assert ImuSensor(ImuParameters(rate=1000.0), 1e-4).steps_per_sample == 10
    assert ImuSensor(ImuParameters(rate=300.0), 1e-3).rate == pytest.approx(1000.0 / 3)   # rounded to whole steps
    assert ImuSensor(ImuParameters(), 1e-3, output_steps=20).rate == pytest.approx(50.0)  # 0: the output rate
    with pytest.raises(ParameterError, match=r"imu.rate = 2000 Hz is out of range: allowed \(0, 1000\] Hz"):
        ImuSensor(ImuParameters(rate=2000.0), 1e-3)


def noise(parameters: ImuParameters, n: int, truth: float = 0.0) -> tuple:
    """(sensor, accelerometer, gyroscope readings, kept) of n samples of a constant truth."""
    sensor = ImuSensor(parameters, 1.0 / parameters.rate if parameters.rate else 0.01)
    zeros = np.full((n, 3), truth)
    return (sensor, *sensor.measure(zeros, zeros))


def test_noise_density_gives_the_measured_psd_and_sigma():
    """One-sided density D: the Welch PSD of the readings is D^2 across the band, sigma = D sqrt(rate / 2)."""
    density_a, density_g, rate = 0.02, 0.003, 2000.0
    sensor, accel, gyro, _ = noise(ImuParameters(rate=rate, accel_noise_density=density_a,
                                                 gyro_noise_density=density_g, seed=7), 200_000)
    for readings, density, sigma in ((accel, density_a, sensor.accel_sigma), (gyro, density_g, sensor.gyro_sigma)):
        assert sigma == pytest.approx(density * math.sqrt(rate / 2.0))
        assert readings.std(axis=0) == pytest.approx([sigma] * 3, rel=0.01)   # 200,000 samples: 0.16 % per sigma
        frequencies, psd = signal.welch(readings, fs=rate, nperseg=1024, axis=0)
        band = (frequencies > 10.0) & (frequencies < 0.9 * rate / 2)
        assert np.sqrt(psd[band].mean(axis=0)) == pytest.approx([density] * 3, rel=0.02)


def test_bias_is_constant():
    bias = (0.3, -0.2, 0.05)
    _, accel, gyro, _ = noise(ImuParameters(accel_bias=bias, gyro_bias=(0.01, 0.0, -0.02)), 1000)
    assert np.array_equal(accel, np.tile(bias, (1000, 1)))
    assert np.array_equal(gyro, np.tile((0.01, 0.0, -0.02), (1000, 1)))


def test_saturation_clips_at_the_full_scale():
    sensor = ImuSensor(ImuParameters(accel_range=16 * 9.80665, gyro_range=34.9), 1e-2)
    force = np.array([[200.0, -200.0, 5.0], [156.0, -157.0, 0.0]])
    accel, gyro, _ = sensor.measure(force, np.array([[40.0, -40.0, 1.0], [0.0, 0.0, 34.0]]))
    full = 16 * 9.80665
    assert accel.tolist() == [[full, -full, 5.0], [156.0, -full, 0.0]]
    assert gyro.tolist() == [[34.9, -34.9, 1.0], [0.0, 0.0, 34.0]]


def test_quantization_rounds_to_the_lsb():
    """16-bit codes over +-2 g: every reading is a whole number of LSBs, within half an LSB of the truth, and the
    rounding error has the variance LSB^2 / 12."""
    full = 2 * 9.80665
    lsb = full / 2 ** 15
    sensor = ImuSensor(ImuParameters(accel_range=full, accel_resolution=lsb), 1e-2)
    truth = np.random.default_rng(3).uniform(-1.5 * full, 1.5 * full, (100_000, 3))
    accel, _, _ = sensor.measure(truth, np.zeros_like(truth))
    codes = accel / lsb
    assert np.abs(codes - np.rint(codes)).max() < 1e-9
    inside = np.abs(truth) < full - lsb
    error = accel[inside] - truth[inside]
    assert np.abs(error).max() <= 0.5 * lsb * (1 + 1e-9)
    assert error.var() == pytest.approx(lsb ** 2 / 12.0, rel=0.02)
    assert np.abs(np.rint(codes)).max() <= math.floor(full / lsb)                # codes within the full scale
    assert sensor.accel_variance == pytest.approx(lsb ** 2 / 12.0)


def test_dropouts_lose_the_given_share():
    p, n = 0.1, 100_000
    _, _, _, kept = noise(ImuParameters(dropout_probability=p, seed=5), n)
    lost = n - kept.sum()
    assert abs(lost - p * n) < 5 * math.sqrt(n * p * (1 - p))   # five binomial sigmas: 475 samples


def test_the_seed_fixes_the_errors_however_the_steps_are_cut(parameters):
    noisy = ImuParameters(rate=1000.0, accel_noise_density=0.05, gyro_noise_density=0.01, dropout_probability=0.2,
                          seed=11)

    def readings(cuts, imu=noisy):
        simulation, sensor = running(parameters, seconds=0.2), ImuSensor(imu, DT)
        parts = [sensor.advance(simulation, n) for n in cuts]
        return np.concatenate([np.hstack([p.specific_force, p.angular_velocity, p.kept[:, None]]) for p in parts])

    one = readings([300])
    assert np.array_equal(one, readings([1, 99, 17, 183]))
    assert not np.array_equal(one, readings([300], dataclasses.replace(noisy, seed=12)))
    sensor = ImuSensor(noisy, DT)
    first = sensor.measure(np.zeros((5, 3)), np.zeros((5, 3)))
    sensor.reset()
    assert all(np.array_equal(a, b) for a, b in zip(first, sensor.measure(np.zeros((5, 3)), np.zeros((5, 3)))))


def test_parameters_are_validated_by_name(parameters):
    data = to_dict(parameters)
    data["imu"] = {"rate": 2000.0, "accel_bias": [0.1, 0.0, 0.0]}
    assert from_dict(data).imu == ImuParameters(rate=2000.0, accel_bias=(0.1, 0.0, 0.0))
    for bad, message in (({"accel_bias": [0.1, 0.0]}, r"imu.accel_bias = \[0.1, 0.0\]: expected 3 values \(x, y, z\)"),
                         ({"accel_noise_density": -1.0}, r"imu.accel_noise_density = -1.0 is out of range"),
                         ({"rate": -1.0}, r"imu.rate = -1.0 is out of range: allowed \[0, 10000\] Hz"),
                         ({"gyro_bias": [0.0, math.nan, 0.0]}, r"imu.gyro_bias\[2\] = nan is out of range"),
                         ({"sample_rate": 10.0}, r"unknown parameter\(s\) imu.sample_rate")):
        data["imu"] = bad
        with pytest.raises(ParameterError, match=message):
            from_dict(data)
