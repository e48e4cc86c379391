"""Synchronization state of the vibrators from a trough IMU alone (issue 14 §2): no rotor angles, no model.

What the state looks like on the trough (eq 2.15 and the text after it): in the *desired* state
(alpha = pi) the trough moves on a straight line along the trough (y) at the rotor speed; in the
*undesired* state (alpha = 0) it moves across it (x) and rocks about z (Psi). Two counter-rotating
forces of one speed always add to a force on a straight line, at -alpha/2 from x, so a locked pair
of either kind gives a straight-line motion that keeps its direction. *Unsynchronized* rotors turn
at different speeds: the line turns as alpha drifts (slowly: the direction and the along-trough
amplitude beat), and once the speeds differ by more than a window can resolve the motion at the
dominant frequency is one rotor's rotating force, i.e. an ellipse. *Starting*: no vibration to
speak of, or a rotor speed still changing fast, as the twin's estimator says (model/estimator.py).

``VibrationMonitor.add(t, specific_force, angular_velocity)`` takes one sample (sensor time [s],
REP-145 specific force [m/s^2] and angular velocity [rad/s], both in body axes at the sensor);
every ``update_period`` of sensor time it analyses the last ``window``:

1. dominant frequency: the largest least-squares sinusoid (constant + cos + sin per axis, so the
   static specific force, a tilt and irregular or missing samples do no harm) of the three
   acceleration axes: the periodogram peak on a grid of 4 points per 1/window Hz, refined by
   parabolas through exact fits; the rotor speed is 2 pi f (the unbalance turns once per period);
2. the phasors of all six axes at that frequency; the translation at the centre C follows from
   a_C = a_P - d(omega)/dt x r (``sensor_position`` r, body axes; centripetal terms are of second
   order), which takes the rocking about z out of a sensor that is not at C;
3. the ellipse of the horizontal (x, y) translation: major semi-axis (the amplitude), ellipticity
   (minor / major: 0 is a straight line), direction of the major axis from the trough axis y;
   rocking amplitude |Omega_z| / omega;
4. drift: the angle between this window's normalized (x, y) phasor pair and that of one window
   earlier (invariant to their common phase: the direction change of a straight line), per
   second; the rotor acceleration the same way.

States (same names as the twin's; ``MonitorSettings`` holds the thresholds):
  starting        no tone (amplitude < min_amplitude, or the tone's power < min_snr x the rest
                  of the signal's power), or |rotor acceleration| above restart_rate (a run-up,
                  a stop), and then until the vibration has stayed steady for start_hold (|rotor
                  acceleration| < start_rate, |d ln amplitude / dt| < steady_amplitude_rate: a
                  resonance passed on the way up rings on at its own frequency while it decays);
  unsynchronized  ellipticity > max_ellipticity, or drift > drift_enter (left below drift_exit);
  desired         |direction| < pi/4 - direction_hysteresis (along the trough);
  undesired       |direction| > pi/4 + direction_hysteresis (across it); in between the last
                  locked state is kept.
A new state is adopted after it has been indicated for state_hold (debounce), except that the end
of a start-up (which start_hold already waited for) is reported at once.

Samples with a non-finite value or a time not after the previous one are rejected and counted; a
time more than ``window`` before the previous one restarts the monitor (the source was restarted).
A window with less than MIN_RECEIVED of the samples the sensor's rate gives (lost samples, a pause)
is not judged: the state is held and the status says so (``held``).
Sample rate: the fundamental needs more than 2 samples per period (Nyquist); with at least
MIN_SAMPLES_PER_PERIOD = 3 the alias of the second harmonic (fs - 2 f) cannot fall below the
fundamental either, so the monitor needs fs >= 3 max_rotor_speed / 2 pi and flags a lower rate.
"""
from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from .jit import numba
from .parameters import ParameterError

_compile = numba.njit(cache=True, nogil=True)

MIN_SAMPLES_PER_PERIOD = 3.0
"""Samples per vibration period the monitor needs (see the module docstring)."""
GRID_OVERSAMPLING = 4
"""Frequency grid points per 1/window [Hz] of the dominant-frequency search."""
REFINEMENTS = 3
"""Parabolic refinements of the dominant frequency, each on a grid 4 times finer."""
LOWEST_FREQUENCY = 0.5
"""[Hz] Lowest vibration frequency searched (rotor speed 3.1 rad/s; the twin counts < 5 rad/s as starting)."""
RATE_MEMORY = 10.0
"""[s] of sensor time over which the highest window rate (1 / median sample interval) stands for the sensor's
rate: lost samples (a busy reader, a best-effort link) lengthen intervals, the sensor's rate stays."""
MIN_SAMPLES = 8
"""Fewest samples in a window that are analysed."""
MIN_RECEIVED = 0.5
"""Fraction of the samples that the sensor's rate gives in a window that must be there to judge it (bursts of
lost samples leave clusters from which the frequency is ambiguous)."""
MIN_COVERAGE = 0.5
"""Fraction of ``window`` the samples of a window must span to be analysed."""

TWO_PI = 2.0 * math.pi


def _setting(default, unit: str, low: float, high: float, doc: str):
    """Field of MonitorSettings: default, SI unit, allowed range [low, high], description (for ROS descriptors)."""
    return field(default=default, metadata=dict(unit=unit, low=low, high=high, doc=doc))


@dataclass(frozen=True)
class MonitorSettings:
    """Window, sensor position and thresholds of the vibration monitor (SI units; ranges in the metadata)."""

    window: float = _setting(1.0, "s", 0.2, 60.0, "length of the analysed signal window")
    update_period: float = _setting(0.1, "s", 0.01, 10.0, "sensor time between two analyses")
    max_rotor_speed: float = _setting(
        188.5, "rad/s", 5.0, 1e4, "highest rotor speed expected (60 Hz on a 4-pole motor: 188.5); the sample rate "
        f"must be at least {MIN_SAMPLES_PER_PERIOD:g} x max_rotor_speed / 2 pi")
    min_amplitude: float = _setting(0.5, "m/s^2", 0.0, 1e4, "horizontal acceleration amplitude below which the "
                                    "machine counts as stopped (starting)")
    min_snr: float = _setting(0.3, "1", 0.0, 1e6, "power of the dominant sinusoid over the power of the rest of "
                              "the signal below which no vibration is seen (starting)")
    max_ellipticity: float = _setting(0.5, "1", 0.0, 1.0, "minor / major semi-axis of the horizontal motion above "
                                      "which the rotors are unsynchronized (one rotating unbalance draws an ellipse)")
    drift_enter: float = _setting(0.3, "rad/s", 0.0, 100.0, "turning rate of the vibration pattern above which the "
                                  "rotors are unsynchronized")
    drift_exit: float = _setting(0.1, "rad/s", 0.0, 100.0, "turning rate below which unsynchronized rotors may "
                                 "lock again")
    direction_hysteresis: float = _setting(0.2, "rad", 0.0, math.pi / 4, "band around 45 deg from the trough axis "
                                           "in which the last locked state is kept")
    start_rate: float = _setting(2.0, "rad/s^2", 0.0, 1e5, "rotor acceleration below which a start-up has ended")
    restart_rate: float = _setting(10.0, "rad/s^2", 0.0, 1e5, "rotor acceleration above which the machine is "
                                   "starting again (a run-up, a stop; Fig. 7 slows down at 0.51 rad/s^2)")
    steady_amplitude_rate: float = _setting(
        0.2, "1/s", 0.0, 1e3, "relative change of the amplitude per second below which a start-up has ended (a "
        "resonance passed on the way up rings down at its damping ratio x its frequency: 1/s at 99 rad/s in Fig. 7)")
    start_hold: float = _setting(0.5, "s", 0.0, 60.0, "how long the rotor acceleration and the amplitude must stay "
                                 "steady before a start-up has ended")
    state_hold: float = _setting(0.2, "s", 0.0, 60.0, "how long a new state must be indicated before it is reported")
    sensor_position: tuple = _setting(
        (0.0, 0.0, 0.0), "m", -100.0, 100.0, "position (x, y, z) of the sensor relative to the centre of mass C in "
        "body axes (x across, y along the trough, z up); separates the rocking about z from the translation when "
        "the sensor is not at C")

    def __post_init__(self):
        for f in dataclasses.fields(self):
            meta, value = f.metadata, getattr(self, f.name)
            vector = isinstance(f.default, tuple)
            values = tuple(value) if vector and isinstance(value, (tuple, list)) else (value,)
            if vector and len(values) != len(f.default):
                raise ParameterError(f"{f.name} = {value!r}: expected {len(f.default)} numbers [{meta['unit']}]")
            if not all(_number_in(v, meta["low"], meta["high"]) for v in values):
                raise ParameterError(f"{f.name} = {value!r} is out of range: allowed "
                                     f"[{meta['low']:g}, {meta['high']:g}] {meta['unit']}")
        if self.drift_exit > self.drift_enter:
            raise ParameterError(f"drift_exit = {self.drift_exit:g} rad/s must not exceed drift_enter = "
                                 f"{self.drift_enter:g} rad/s")
        if self.start_rate > self.restart_rate:
            raise ParameterError(f"start_rate = {self.start_rate:g} rad/s^2 must not exceed restart_rate = "
                                 f"{self.restart_rate:g} rad/s^2")
        if self.update_period > self.window:
            raise ParameterError(f"update_period = {self.update_period:g} s must not exceed window = {self.window:g} s")

    @property
    def required_sample_rate(self) -> float:
        """Lowest sample rate for rotor speeds up to max_rotor_speed [Hz]."""
        return MIN_SAMPLES_PER_PERIOD * self.max_rotor_speed / TWO_PI


def _number_in(value, low: float, high: float) -> bool:
    return (not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
            and low <= value <= high)


@dataclass(frozen=True)
class Tone:
    """The dominant sinusoid of a window: frequency and phasors (y ~ mean + Re(phasor exp(i 2 pi f (t - t_end))))."""

    frequency: float           # [Hz]
    phasors: np.ndarray        # complex, one per channel
    snr: float                 # power of the sinusoids of the search channels / power of the rest [1]


@dataclass(frozen=True)
class Ellipse:
    """Ellipse drawn by the horizontal (x, y) phasors."""

    major: float               # major semi-axis (the amplitude)
    minor: float               # minor semi-axis
    direction: float           # major axis from the trough axis y towards x, in (-pi/2, pi/2] [rad]

    @property
    def ellipticity(self) -> float:
        """minor / major [1]: 0 straight line, 1 circle (nan without motion)."""
        return self.minor / self.major if self.major > 0.0 else math.nan


@dataclass(frozen=True)
class VibrationStatus:
    """What the monitor reports (SI units; nan where the window holds no vibration to measure)."""

    t: float                     # sensor time of the newest sample [s]
    state: str                   # one of STATES
    reason: str                  # why, in words
    frequency: float             # dominant vibration frequency [Hz]
    rotor_speed: float           # 2 pi frequency [rad/s]
    rotor_acceleration: float    # change of rotor_speed over the last window [rad/s^2]
    direction: float             # major axis of the horizontal motion from the trough axis y towards x [rad]
    ellipticity: float           # minor / major semi-axis of the horizontal motion [1]
    amplitude: float             # major semi-axis of the horizontal acceleration at C [m/s^2]
    amplitude_rate: float        # relative change of the amplitude over the last window, d ln(amplitude)/dt [1/s]
    along_amplitude: float       # amplitude of the acceleration along the trough (y) [m/s^2]
    across_amplitude: float      # amplitude of the acceleration across the trough (x) [m/s^2]
    displacement: float          # amplitude / rotor_speed^2: major semi-axis of the displacement [m]
    rocking: float               # amplitude of the rocking angle about z, |Omega_z| / rotor_speed [rad]
    drift_rate: float            # turning rate of the horizontal vibration pattern [rad/s]
    snr: float                   # power of the dominant sinusoid / power of the rest [1]
    sample_rate: float           # the sensor's rate: 1 / median sample interval [Hz] (the highest of the windows
                                 # of the last RATE_MEMORY)
    received_rate: float         # samples received per second over the window [Hz] (lower: samples lost)
    sample_rate_low: bool        # sample_rate below MonitorSettings.required_sample_rate
    held: bool                   # too few samples in the window to judge: the state is the last one judged
    samples_rejected: int        # non-finite or out-of-order samples since start


def dominant_tone(t: np.ndarray, channels: np.ndarray, search: int, low: float, high: float,
                  resolution: float) -> Tone:
    """Least-squares dominant sinusoid of ``channels`` (N x K; the first ``search`` columns choose it).

    Frequencies in [low, high] Hz on a grid of ``resolution`` Hz, then refined. Each channel is fitted
    with its own constant, so a static offset and irregular time steps do not bias the phasors.
    """
    if not high > low:
        raise ValueError(f"empty frequency range [{low:g}, {high:g}] Hz")
    tau = t - t[-1]
    grid = np.arange(low, high + 0.5 * resolution, resolution)
    # Coarse search on the periodogram of the centred samples (compiled), refined by exact fits.
    centred = channels[:, :search] - channels[:, :search].mean(axis=0)
    power = periodogram(tau, np.ascontiguousarray(centred), low, resolution, len(grid))
    best = int(np.argmax(power))
    frequency, step = float(grid[best]), resolution
    for _ in range(REFINEMENTS):
        trial = np.clip(frequency + step * np.array([-1.0, 0.0, 1.0]), low, high)
        p_lo, p_mid, p_hi = _fitted_power(tau, channels[:, :search], trial)
        curvature = p_lo - 2.0 * p_mid + p_hi
        if curvature < 0.0:
            frequency = float(np.clip(trial[1] + 0.5 * step * (p_lo - p_hi) / curvature, trial[1] - step,
                                      trial[1] + step))
        step /= 4.0
    coefficients, basis = _fit(tau, channels, np.array([frequency]))
    _, cosine, sine = coefficients[0]
    phasors = cosine - 1j * sine
    fitted = basis[0].T @ coefficients[0]                             # N x K
    residual = float(np.mean((channels[:, :search] - fitted[:, :search]) ** 2))
    tone_power = 0.5 * float(np.sum(np.abs(phasors[:search]) ** 2)) / search
    snr = tone_power / residual if residual > 0.0 else math.inf
    return Tone(frequency=frequency, phasors=phasors, snr=snr)


@_compile
def periodogram(tau, channels, low, step, count):
    """sum over channels of |sum_n channels[n] exp(-2 pi i f tau_n)|^2 at f = low + k step, k < count (N x K in).

    Per sample two complex exponentials, then the grid by recurrence (exp(-2 pi i f tau) times exp(-2 pi i
    step tau) per step; after K steps the error is about K machine epsilons): O(N K) multiplications instead
    of O(N K) exponentials.
    """
    sums = np.zeros((count, channels.shape[1]), np.complex128)
    for n in range(tau.shape[0]):
        z = np.exp(-2j * np.pi * low * tau[n])
        rotation = np.exp(-2j * np.pi * step * tau[n])
        for k in range(count):
            for c in range(channels.shape[1]):
                sums[k, c] += z * channels[n, c]
            z *= rotation
    power = np.zeros(count)
    for k in range(count):
        for c in range(channels.shape[1]):
            power[k] += sums[k, c].real ** 2 + sums[k, c].imag ** 2
    return power


def _fit(tau: np.ndarray, channels: np.ndarray, frequencies: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares (constant, cos, sin) coefficients per frequency and channel: (F x 3 x K), and the basis."""
    phase = TWO_PI * np.outer(frequencies, tau)                       # F x N
    basis = np.stack([np.ones_like(phase), np.cos(phase), np.sin(phase)], axis=1)  # F x 3 x N
    normal = basis @ basis.transpose(0, 2, 1)                         # F x 3 x 3
    normal += np.eye(3) * (1e-12 * len(tau))                          # keeps f near 0 or Nyquist solvable
    right = basis @ channels                                          # F x 3 x K
    return np.linalg.solve(normal, right), basis


def _fitted_power(tau: np.ndarray, channels: np.ndarray, frequencies: np.ndarray) -> np.ndarray:
    """Mean square of the fitted sinusoids (without the constants), summed over channels, per frequency."""
    coefficients, _ = _fit(tau, channels, frequencies)
    return 0.5 * np.sum(coefficients[:, 1, :] ** 2 + coefficients[:, 2, :] ** 2, axis=1)


def horizontal_ellipse(x: complex, y: complex) -> Ellipse:
    """Ellipse of the motion Re(x e^{i w t}), Re(y e^{i w t}) in the x-y plane."""
    sxx, syy, sxy = 0.5 * abs(x) ** 2, 0.5 * abs(y) ** 2, 0.5 * (x * np.conj(y)).real
    mean, half = 0.5 * (sxx + syy), math.hypot(0.5 * (sxx - syy), sxy)
    from_x = 0.5 * math.atan2(2.0 * sxy, sxx - syy)                   # major axis from x, in (-pi/2, pi/2]
    direction = 0.5 * math.pi - from_x                                 # from y towards x, in [0, pi)
    if direction > 0.5 * math.pi:
        direction -= math.pi
    return Ellipse(major=math.sqrt(2.0 * (mean + half)), minor=math.sqrt(max(2.0 * (mean - half), 0.0)),
                   direction=direction)


@dataclass(frozen=True)
class _Measurement:
    """What one window shows of a vibration."""

    tone: Tone
    omega: float               # rotor speed 2 pi f [rad/s]
    translation: np.ndarray    # acceleration phasors at C, body axes [m/s^2]
    ellipse: Ellipse           # of the horizontal translation
    rocking: float             # amplitude of Psi [rad]

    @property
    def pattern(self) -> np.ndarray:
        """The horizontal (x, y) phasors normalized: its change is the drift."""
        horizontal = self.translation[:2]
        return horizontal / np.linalg.norm(horizontal)


@dataclass(frozen=True)
class _Trend:
    """How the vibration changed from one window to the next (nan unless both show a vibration)."""

    drift: float = math.nan            # angle between the normalized horizontal phasors per second [rad/s]
    acceleration: float = math.nan     # change of the rotor speed per second [rad/s^2]
    amplitude_rate: float = math.nan   # change of ln(amplitude) per second [1/s]

    @classmethod
    def between(cls, earlier: "_Analysis | None", t: float, measured: _Measurement | None) -> "_Trend":
        if measured is None or earlier is None or earlier.measured is None:
            return cls()
        before, elapsed = earlier.measured, t - earlier.t
        return cls(drift=math.acos(min(1.0, abs(np.vdot(before.pattern, measured.pattern)))) / elapsed,
                   acceleration=(measured.omega - before.omega) / elapsed,
                   amplitude_rate=math.log(measured.ellipse.major / before.ellipse.major) / elapsed)


@dataclass(frozen=True)
class _Analysis:
    """One window's result, kept for the drift and the rotor acceleration of later windows."""

    t: float
    measured: _Measurement | None  # None: no vibration in that window


class _SampleWindow:
    """The samples of the window in one array, rows (t, specific force x y z, angular velocity x y z), in time
    order: appended at the end, dropped from the start; the array grows (doubles) only when more than half of it
    holds the window, else the window moves back to its start."""

    INITIAL_ROWS = 1024

    def __init__(self):
        self._rows = np.empty((self.INITIAL_ROWS, 7))
        self._start = self._end = 0
        self.last_t = math.nan

    def __len__(self) -> int:
        return self._end - self._start

    def append(self, values: tuple) -> None:
        if self._end == len(self._rows):
            kept = self._rows[self._start:self._end]
            rows = np.empty((2 * len(self._rows), 7)) if 2 * len(kept) > len(self._rows) else self._rows
            rows[:len(kept)] = kept.copy()
            self._rows, self._start, self._end = rows, 0, len(kept)
        self._rows[self._end] = values
        self._end += 1
        self.last_t = values[0]

    def drop_through(self, t: float) -> None:
        """Drop the samples at times <= t [s]."""
        self._start += int(np.searchsorted(self._rows[self._start:self._end, 0], t, side="right"))

    def rows(self) -> np.ndarray:
        """The window's samples (a view: valid until the next append)."""
        return self._rows[self._start:self._end]


class VibrationMonitor:
    """Sample-by-sample classifier of the vibration seen by a trough IMU (see the module docstring)."""

    def __init__(self, settings: MonitorSettings | None = None):
        """Also compiles (or loads from numba's cache) the periodogram, so that the first analysis does not wait."""
        periodogram(np.zeros(1), np.zeros((1, 1)), 0.0, 1.0, 1)
        self.set_settings(settings or MonitorSettings())
        self.samples_rejected = 0
        self.reset()

    def set_settings(self, settings: MonitorSettings) -> None:
        """Use new settings from the next sample on (the signal and the state are kept)."""
        self.settings = settings
        self._position = np.array(settings.sensor_position, dtype=float)

    def reset(self) -> None:
        """Forget the signal and the state (the rejected count is kept)."""
        self._samples = _SampleWindow()
        self._history: deque[_Analysis] = deque()
        self._sensor_rates: deque[tuple[float, float]] = deque()    # (t, rate [Hz]) of the recent windows
        self._next_analysis = math.nan
        self._state = "starting"
        self._candidate, self._candidate_since = "starting", math.nan
        self._unsteady_since = math.nan     # last time the start-up was seen accelerating
        self.status = self._empty_status(math.nan, "no samples yet")

    # --- samples --------------------------------------------------------------------------------------
    def add(self, t: float, specific_force, angular_velocity) -> bool:
        """Take one sample; returns whether it was used. Analyses (``self.status``) every update_period."""
        try:
            (fx, fy, fz), (wx, wy, wz) = specific_force, angular_velocity
            values = (float(t), float(fx), float(fy), float(fz), float(wx), float(wy), float(wz))
        except (TypeError, ValueError):
            values = ()
        if len(values) != 7 or not all(map(math.isfinite, values)):
            self.samples_rejected += 1
            return False
        t = values[0]
        if len(self._samples):
            last = self._samples.last_t
            if t < last - self.settings.window:
                self.reset()
            elif t <= last:
                self.samples_rejected += 1
                return False
        self._samples.append(values)
        self._samples.drop_through(t - self.settings.window)
        if not t < self._next_analysis:
            self._next_analysis = t + self.settings.update_period
            self.status = self._analyse(t)
        return True

    # --- analysis -------------------------------------------------------------------------------------
    def _analyse(self, t: float) -> VibrationStatus:
        data = self._samples.rows()
        times = data[:, 0]
        rates = self._rates(t, times)
        gap = self._gap(times, rates[0])
        if gap:
            return self._report(t, None, f"{gap}: state held", _Trend(), rates, held=True)
        measured, reason = self._measure(times, data[:, 1:], rates[0])
        earlier = self._lagged(t)
        self._remember(_Analysis(t, measured))
        trend = _Trend.between(earlier, t, measured)
        if measured is None:
            indicated, self._unsteady_since = "starting", t
        else:
            indicated, reason = self._indicated(t, measured.ellipse, trend)
        self._debounce(t, indicated)
        if self._state != self._candidate:
            reason = f"{reason} (for less than {self.settings.state_hold:g} s)"
        return self._report(t, measured, reason, trend, rates)

    def _rates(self, t: float, times: np.ndarray) -> tuple[float, float]:
        """(the sensor's sample rate, the received rate) [Hz]; nan before two samples.

        The sensor's rate is the highest of the last RATE_MEMORY: a window thinned throughout by lost
        samples does not lower it (nor what the search may expect the samples to carry).
        """
        if len(times) < 2:
            return math.nan, math.nan
        self._sensor_rates.append((t, 1.0 / float(np.median(np.diff(times)))))
        while self._sensor_rates[0][0] < t - RATE_MEMORY:
            self._sensor_rates.popleft()
        return max(rate for _, rate in self._sensor_rates), (len(times) - 1) / (times[-1] - times[0])

    def _gap(self, times: np.ndarray, sample_rate: float) -> str:
        """Why the window holds too little of the signal to judge (lost samples, a pause), or ""."""
        expected = MIN_RECEIVED * self.settings.window * sample_rate
        if len(times) < max(MIN_SAMPLES, expected) or times[-1] - times[0] < MIN_COVERAGE * self.settings.window:
            span = times[-1] - times[0]
            return f"too few samples: {len(times)} in {span:.3g} s of the {self.settings.window:g} s window"
        return ""

    def _measure(self, times: np.ndarray, channels: np.ndarray, sample_rate: float) -> tuple:
        """(_Measurement, "") of the window's vibration, or (None, why there is none)."""
        s = self.settings
        # Up to the expected rotor speed, clear of the sensor's Nyquist frequency (there the fit is ill-conditioned).
        high = min(1.1 * s.max_rotor_speed / TWO_PI, 0.45 * sample_rate)
        if not high > LOWEST_FREQUENCY:
            return None, f"sample rate {sample_rate:.3g} Hz too low to search above {LOWEST_FREQUENCY:g} Hz"
        tone = dominant_tone(times, channels, 3, LOWEST_FREQUENCY, high,
                             1.0 / (GRID_OVERSAMPLING * (times[-1] - times[0])))
        omega = TWO_PI * tone.frequency
        rate_phasors = tone.phasors[3:]
        translation = tone.phasors[:3] - np.cross(1j * omega * rate_phasors, self._position)
        ellipse = horizontal_ellipse(translation[0], translation[1])
        if not (ellipse.major >= s.min_amplitude and tone.snr >= s.min_snr):
            return None, (f"no vibration: amplitude {ellipse.major:.3g} m/s^2 (min {s.min_amplitude:g}), "
                          f"signal/rest {tone.snr:.3g} (min {s.min_snr:g})")
        return _Measurement(tone, omega, translation, ellipse, abs(rate_phasors[2]) / omega), ""

    def _lagged(self, t: float) -> _Analysis | None:
        """The analysis about one window before ``t``; None if there is none (the start, or after a gap)."""
        lag = self.settings.window - 0.5 * self.settings.update_period
        candidates = [a for a in self._history if t - 1.5 * self.settings.window <= a.t <= t - lag]
        return candidates[-1] if candidates else None

    def _remember(self, analysis: _Analysis) -> None:
        self._history.append(analysis)
        while self._history[0].t < analysis.t - 2.0 * self.settings.window:
            self._history.popleft()

    # --- classification --------------------------------------------------------------------------------
    def _indicated(self, t: float, ellipse: Ellipse, trend: _Trend) -> tuple[str, str]:
        """The state the measurement indicates before the debounce, and why."""
        s = self.settings
        if self._state == "starting" or abs(trend.acceleration) > s.restart_rate:
            if not (abs(trend.acceleration) < s.start_rate and abs(trend.amplitude_rate) < s.steady_amplitude_rate):
                self._unsteady_since = t
            if not t - self._unsteady_since >= s.start_hold:
                return "starting", (f"vibration not steady yet: rotor speed changing {trend.acceleration:.3g} rad/s^2, "
                                    f"amplitude {trend.amplitude_rate:.3g} /s" if math.isfinite(trend.acceleration)
                                    else "vibration just seen")
        if ellipse.ellipticity > s.max_ellipticity:
            return "unsynchronized", (f"elliptic motion (ellipticity {ellipse.ellipticity:.2f}): the rotors turn at "
                                      f"different speeds")
        threshold = s.drift_exit if self._state == "unsynchronized" else s.drift_enter
        if trend.drift > threshold:
            return "unsynchronized", f"vibration direction turning at {trend.drift:.3g} rad/s"
        across = abs(ellipse.direction)
        if across < 0.25 * math.pi - s.direction_hysteresis:
            locked = "desired"
        elif across > 0.25 * math.pi + s.direction_hysteresis:
            locked = "undesired"
        elif self._state in ("desired", "undesired"):
            locked = self._state
        else:
            locked = "desired" if across < 0.25 * math.pi else "undesired"
        where = "along the trough" if locked == "desired" else "across the trough"
        return locked, f"straight-line motion {where} ({math.degrees(ellipse.direction):.0f} deg from its axis)"

    def _debounce(self, t: float, indicated: str) -> None:
        if indicated != self._candidate:
            self._candidate, self._candidate_since = indicated, t
        held = t - self._candidate_since >= self.settings.state_hold - 1e-9
        if indicated != self._state and (held or self._state == "starting"):   # start_hold did the waiting
            self._state = indicated

    def _report(self, t, measured, reason, trend, rates, held=False) -> VibrationStatus:
        sample_rate, received_rate = rates
        low_rate = not sample_rate >= self.settings.required_sample_rate
        if measured is None:
            return dataclasses.replace(self._empty_status(t, reason), sample_rate=sample_rate,
                                       received_rate=received_rate, sample_rate_low=low_rate, held=held)
        ellipse, omega = measured.ellipse, measured.omega
        return VibrationStatus(
            t=t, state=self._state, reason=reason, frequency=measured.tone.frequency, rotor_speed=omega,
            rotor_acceleration=trend.acceleration, direction=ellipse.direction, ellipticity=ellipse.ellipticity,
            amplitude=ellipse.major, amplitude_rate=trend.amplitude_rate, along_amplitude=abs(measured.translation[1]),
            across_amplitude=abs(measured.translation[0]), displacement=ellipse.major / omega ** 2,
            rocking=measured.rocking, drift_rate=trend.drift, snr=measured.tone.snr, sample_rate=sample_rate,
            received_rate=received_rate, sample_rate_low=low_rate, held=False, samples_rejected=self.samples_rejected)

    def _empty_status(self, t: float, reason: str) -> VibrationStatus:
        nan = math.nan
        return VibrationStatus(t=t, state=self._state, reason=reason, frequency=nan, rotor_speed=nan,
                               rotor_acceleration=nan, direction=nan, ellipticity=nan, amplitude=nan,
                               amplitude_rate=nan, along_amplitude=nan, across_amplitude=nan, displacement=nan,
                               rocking=nan,
                               drift_rate=nan, snr=nan, sample_rate=nan, received_rate=nan, sample_rate_low=False,
                               held=False,
                               samples_rejected=self.samples_rejected)
