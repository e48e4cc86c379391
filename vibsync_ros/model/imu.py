"""The trough IMU as a real sensor: its own sample rate, white noise, bias, saturation, quantization, dropouts.

The model gives the true specific force a_P - g and angular velocity at point P in body axes (REP-145,
kinematics.body_point); ``ImuSensor`` samples them every ``steps_per_sample`` model steps (its rate,
independent of any output rate) and turns them into readings, per sample and axis (parameters.ImuParameters):

    reading = quantize(saturate(true + bias + noise))

* noise: white, Gaussian, of standard deviation sigma = density sqrt(rate / 2): the density [unit/sqrt(Hz)] is
  one-sided, as data sheets give it, and the sampled noise fills the band up to the Nyquist frequency rate / 2
  (Kalibr's continuous-time sigma_c = density / sqrt(2), since sigma = sigma_c sqrt(rate));
* saturate: clipped to [-range, +range] (the full scale);
* quantize: rounded to the nearest multiple of the resolution (one LSB), the codes clipped to the full scale;
* a sample is lost with probability dropout_probability, independently of the others.

The orientation is the model's, without error (the quaternion a fusion filter would estimate). Noise and
dropouts come from two streams of numpy's PCG64 seeded with ``seed``: the same seed gives the same readings
however the steps are cut into calls. The defaults are an ideal sensor (no noise, bias, clipping or rounding)
at the rate of the state samples.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .parameters import ImuParameters, ParameterError
from .simulation import ConveyorSimulation


@dataclass(frozen=True)
class ImuSamples:
    """The readings of the IMU during one ``ImuSensor.advance`` call (SI units, body axes at P)."""

    steps: np.ndarray              # model steps from the call's start to each sample (1 ... n), int
    specific_force: np.ndarray     # accelerometer readings (N x 3) [m/s^2]
    angular_velocity: np.ndarray   # gyroscope readings (N x 3) [rad/s]
    orientation: np.ndarray        # body axes in the world frame (N x 4), quaternion (x, y, z, w), true
    kept: np.ndarray               # False where the sample was lost (N bools)

    def __len__(self) -> int:
        return len(self.steps)


class ImuSensor:
    """Samples a ConveyorSimulation's IMU at point P at its own rate and adds the sensor's errors (module docstring)."""

    def __init__(self, parameters: ImuParameters, dt: float, output_steps: int = 1):
        """``output_steps``: model steps between two state samples, the sensor's period when ``parameters.rate``
        is 0."""
        self.parameters = parameters
        self.steps_per_sample = sample_period_steps(parameters.rate, dt) if parameters.rate > 0.0 else output_steps
        self.rate = 1.0 / (self.steps_per_sample * dt)
        """The rate the sensor runs at: ``parameters.rate`` rounded to whole model steps [Hz]."""
        self.accel_sigma = parameters.accel_noise_density * math.sqrt(0.5 * self.rate)
        """Standard deviation of the accelerometer noise per sample [m/s^2]."""
        self.gyro_sigma = parameters.gyro_noise_density * math.sqrt(0.5 * self.rate)
        """Standard deviation of the gyroscope noise per sample [rad/s]."""
        self._bias = np.array([*parameters.accel_bias, *parameters.gyro_bias])
        self._sigma = np.repeat([self.accel_sigma, self.gyro_sigma], 3)
        self._range = np.repeat([parameters.accel_range, parameters.gyro_range], 3)
        self._low = -self._range
        self._resolution = np.repeat([parameters.accel_resolution, parameters.gyro_resolution], 3)
        self._quantized = self._resolution > 0.0 if (self._resolution > 0.0).any() else None   # the axes rounded
        # Noise-free (and no -0.0 bias, which a zero noise term could flip to +0.0), lossless: the draws add exactly
        # nothing, so they are skipped (readings bit for bit the same, half the cost of the default's 100 calls a s).
        self._noisy = bool(self._sigma.any() or (np.signbit(self._bias) & (self._bias == 0.0)).any())
        self._lossy = parameters.dropout_probability > 0.0
        self.reset()

    @property
    def accel_variance(self) -> float:
        """Variance of an accelerometer reading about truth + bias: noise and rounding (resolution^2 / 12) [m^2/s^4]."""
        return self.accel_sigma ** 2 + self.parameters.accel_resolution ** 2 / 12.0

    @property
    def gyro_variance(self) -> float:
        """Variance of a gyroscope reading about the truth + bias [rad^2/s^2]."""
        return self.gyro_sigma ** 2 + self.parameters.gyro_resolution ** 2 / 12.0

    def reset(self) -> None:
        """The first sample one period from now; the noise and dropouts start again from the seed."""
        noise, dropouts = np.random.SeedSequence(self.parameters.seed).spawn(2)
        self._noise, self._dropouts = np.random.Generator(np.random.PCG64(noise)), np.random.Generator(
            np.random.PCG64(dropouts))
        self._steps_to_next = self.steps_per_sample

    def advance(self, simulation: ConveyorSimulation, n: int) -> ImuSamples:
        """Advance ``simulation`` n steps (as its ``step``) and return the readings the sensor took meanwhile."""
        first, every = self._steps_to_next, self.steps_per_sample
        truth = simulation.step_sampled(n, first, every)
        count = len(truth)
        self._steps_to_next = first + count * every - n
        specific_force, angular_velocity, kept = self._readings(truth[:, :6])
        return ImuSamples(steps=first + every * np.arange(count), specific_force=specific_force,
                          angular_velocity=angular_velocity, orientation=truth[:, 6:10], kept=kept)

    def read(self, simulation: ConveyorSimulation) -> ImuSamples:
        """One reading at the simulation's current instant (a run's first, at its start), steps = [0]; the sensor's
        period goes on from its last sample, as before."""
        sample = simulation.sample()
        specific_force, angular_velocity, kept = self.measure(sample.imu_specific_force[None, :],
                                                              sample.imu_angular_velocity[None, :])
        return ImuSamples(steps=np.zeros(1, np.int64), specific_force=specific_force,
                          angular_velocity=angular_velocity, orientation=sample.imu_orientation[None, :].copy(),
                          kept=kept)

    def measure(self, specific_force: np.ndarray, angular_velocity: np.ndarray) -> tuple:
        """(accelerometer readings, gyroscope readings, kept) of true values (N x 3 each), consecutive samples."""
        return self._readings(np.concatenate([np.asarray(specific_force, float), np.asarray(angular_velocity, float)],
                                             axis=1))

    def _readings(self, true: np.ndarray) -> tuple:
        """``measure`` of the true values side by side (N x 6: specific force, angular velocity)."""
        reading = true + self._bias
        if self._noisy:
            reading = reading + self._noise.standard_normal(true.shape) * self._sigma
        np.minimum(np.maximum(reading, self._low, out=reading), self._range, out=reading)   # as np.clip, cheaper
        quantized = self._quantized
        if quantized is not None:
            step = self._resolution[quantized]
            top = np.floor(self._range[quantized] / step)   # the largest code within the full scale
            reading[:, quantized] = np.clip(np.rint(reading[:, quantized] / step), -top, top) * step
        kept = self._dropouts.random(len(true)) >= self.parameters.dropout_probability if self._lossy else \
            np.ones(len(true), bool)
        return reading[:, :3], reading[:, 3:], kept


def sample_period_steps(rate: float, dt: float) -> int:
    """Model steps per IMU sample: 1 / (rate dt) rounded, at least one; ParameterError naming imu.rate above 1 / dt."""
    if rate * dt > 1.0 + 1e-9:
        raise ParameterError(f"imu.rate = {rate:g} Hz is out of range: allowed (0, {1.0 / dt:g}] Hz (at most one "
                             f"sample per model step dt = {dt:g} s; a faster IMU needs a smaller dt)")
    return max(1, round(1.0 / (rate * dt)))


IDEAL_VARIANCE = 1e-12
"""The covariance diagonal of an ideal sensor's readings: known and negligible (all-zero would mean unknown)."""


def imu_variances(sensor: ImuSensor) -> tuple[float, float]:
    """(accelerometer, gyroscope) variance of the readings, IDEAL_VARIANCE for an error-free one [SI^2]."""
    return (sensor.accel_variance or IDEAL_VARIANCE, sensor.gyro_variance or IDEAL_VARIANCE)
