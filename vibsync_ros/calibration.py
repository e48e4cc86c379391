"""Calibrate the twin's suspension and unbalance to a recorded inverter run-down (docs/calibration.md).

The recording's IMU channels become per-revolution harmonic amplitudes over speed (``harmonics``:
a sine fit at the rotor frequency in each window, the frequency found from the data itself). The
same feature is computed from a model: from the linear steady state of analysis.general_steady_state
(``steady_harmonics``, cheap, used to start) and from a simulation of the recorded setpoint series with
the twin's compiled model (model/rundown.py, the final fit: it has the transient passage through
resonance that a steady state lacks). ``fit`` minimises the log ratio of the two by least squares with
robust losses: from the steady-state fit, coordinate scans of the simulated run (``scan``: where the recorded
machine and the model sit in different synchronous states the cost is a staircase that a local search does not
cross), each followed by a local search, then a final local search.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Callable, NamedTuple, Sequence

import numpy as np

from .model import analysis
from .model.parameters import Parameters
from .model.rundown import IMU_CHANNELS, Rundown, simulate_imu
from .model.simulation import DEFAULT_DT, GRAVITY

WINDOW = 1.0
"""[s] length of one harmonic window."""
HOP = 0.5
"""[s] spacing of the windows."""
RELATIVE_FLOOR = 0.003
"""Share of a channel's largest amplitude added to its noise floor: what neither model reproduces (higher
harmonics, the linearization) counts as noise [1]."""
MOVING = 10.0
"""A channel takes part in the fit where its largest amplitude exceeds this many noise floors [1]."""
FREQUENCY_SPAN = (0.90, 1.04)
"""The rotor frequency is searched in this band of the window's mean setpoint (slip below, a rotor driven
ahead by a falling inverter above) [1]."""

DEFAULT_FIT = ("conveyor.k_x", "conveyor.k_y", "conveyor.k_z", "conveyor.k_psi", "conveyor.k_theta", "conveyor.k_phi",
               "conveyor.damping_ratio_x", "conveyor.damping_ratio_y", "conveyor.damping_ratio_z",
               "conveyor.damping_ratio_psi", "conveyor.damping_ratio_theta", "conveyor.damping_ratio_phi",
               "conveyor.e")
"""What ``fit`` identifies unless told otherwise: stiffness, damping and unbalance (masses, inertias,
geometry and motor data come from design and nameplate)."""
IDENTIFIABLE_SIGMA = 10.0
"""A parameter whose 10 % change moves the features by less than this many noise floors (root sum of squares
over windows and channels) is not identifiable from the recording [1]."""


class Recording(NamedTuple):
    """A run on a uniform time grid: what ``fit`` reads."""

    t: np.ndarray          # (n,) [s], uniform
    setpoint: np.ndarray   # (n,) inverter setpoint as synchronous speed [rad/s]
    imu: np.ndarray        # (n, 6) IMU_CHANNELS [m/s^2, rad/s]
    point_p: tuple         # IMU position in body axes relative to C [m]


class Harmonics(NamedTuple):
    """First-harmonic amplitudes per window."""

    t: np.ndarray          # (w,) window centres [s]
    omega: np.ndarray      # (w,) rotor frequency found in the window [rad/s]
    amplitude: np.ndarray  # (w, 6) per IMU channel [m/s^2, rad/s]
    floor: np.ndarray      # (6,) amplitude of the noise in one window [m/s^2, rad/s]


def windows(t: np.ndarray, window: float = WINDOW, hop: float = HOP) -> np.ndarray:
    """Index array (w, L) of the samples of each window of ``window`` seconds every ``hop`` seconds."""
    rate = 1.0 / float(np.median(np.diff(t)))
    length, step = int(round(window * rate)), int(round(hop * rate))
    starts = np.arange(0, t.size - length + 1, step)
    return starts[:, None] + np.arange(length)[None, :]


def harmonics(t: np.ndarray, setpoint: np.ndarray, imu: np.ndarray, index: np.ndarray,
              span: tuple = FREQUENCY_SPAN, points: int = 57) -> Harmonics:
    """Per window of ``index``: the rotor frequency (the strongest first harmonic across the channels in ``span``
    of the mean setpoint, on ``points`` trial frequencies, with the setpoint's slope as chirp) and each channel's
    amplitude at it (a least-squares sine fit with an offset)."""
    tau, slope = _window_clock(t, setpoint, index)
    signal = imu[index] - imu[index].mean(axis=1, keepdims=True)           # (w, L, 6)
    spread = signal.std(axis=(0, 1))
    weight = 1.0 / np.maximum(spread, 1e-6 * spread.max() + 1e-300)   # channels count alike in the search
    centre = setpoint[index].mean(axis=1)
    grid = np.linspace(*span, points)
    power = np.stack([_power(tau, signal * weight, centre * g, slope) for g in grid], axis=1)   # (w, K)
    best = np.clip(np.argmax(power, axis=1), 1, grid.size - 2)
    rows = np.arange(best.size)
    left, mid, right = power[rows, best - 1], power[rows, best], power[rows, best + 1]
    shift = np.clip(0.5 * (left - right) / np.where(left - 2 * mid + right == 0, -1, left - 2 * mid + right), -1, 1)
    omega = centre * (grid[best] + shift * (grid[1] - grid[0]))
    amplitude, residual = _sine_fit(tau, signal, omega, slope)
    floor = (np.median(residual, axis=0) * math.sqrt(2.0 / index.shape[1])
             + RELATIVE_FLOOR * amplitude.max(axis=0))
    return Harmonics(t[index].mean(axis=1), omega, amplitude, floor)


def _power(tau, signal, omega, slope):
    phase = omega[:, None] * tau + 0.5 * slope[:, None] * tau ** 2
    c = np.einsum("wl,wlc->wc", np.cos(phase), signal)
    s = np.einsum("wl,wlc->wc", np.sin(phase), signal)
    return (c ** 2 + s ** 2).sum(axis=1)


def _sine_fit(tau, signal, omega, slope):
    """Amplitudes (w, 6) of a + b cos + c sin at the given chirp, and the rms of what is left (w, 6)."""
    design, projector = _sine_basis(tau, omega, slope)
    coefficients = np.einsum("wil,wlc->wic", projector, signal)                              # (w, 3, 6)
    left = signal - np.einsum("wli,wic->wlc", design, coefficients)
    return np.hypot(coefficients[:, 1], coefficients[:, 2]), np.sqrt((left ** 2).mean(axis=1))


def _sine_basis(tau, omega, slope):
    """The design (w, L, 3) of a + b cos + c sin per window at the given chirp, and its least-squares projector
    (w, 3, L): a window's coefficients are its projector times its samples."""
    phase = omega[:, None] * tau + 0.5 * slope[:, None] * tau ** 2
    design = np.stack([np.ones_like(phase), np.cos(phase), np.sin(phase)], axis=2)
    return design, np.linalg.solve(np.einsum("wli,wlj->wij", design, design), design.transpose(0, 2, 1))


def imu_first_harmonic(parameters: Parameters, omega, alpha, point_p) -> np.ndarray:
    """Complex first-harmonic amplitudes (..., 6) of the IMU at P on the linear steady orbit (small angles).

    With q = Re[A exp(i phi1)] (analysis.general_steady_state) and the rotation vector eps = (phi, theta, Psi)
    in body axes (eq 2.6 at rest): specific force -omega^2 (A_C + eps x r_P) + eps x g, angular velocity
    i omega eps.
    """
    amplitudes = analysis.general_steady_state(parameters, omega, alpha, damping=True)
    w = np.asarray(omega, float)[..., None]
    eps = amplitudes[..., [5, 4, 3]]
    r = np.broadcast_to(np.asarray(point_p, float), eps.shape)
    force = -w ** 2 * (amplitudes[..., :3] + np.cross(eps, r)) + np.cross(eps, np.broadcast_to(GRAVITY, eps.shape))
    return np.concatenate([force, 1j * w * eps], axis=-1)


ALPHA_GRID = np.linspace(-math.pi, math.pi, 73)
"""Phase differences alpha [rad] tried per window by ``steady_harmonics`` (5 degree steps)."""


def steady_harmonics(parameters: Parameters, measured: Harmonics, point_p) -> np.ndarray:
    """Amplitudes (w, 6) of ``imu_first_harmonic`` at the measured window frequencies, at the phase difference of
    ALPHA_GRID that comes closest to the measured amplitudes in that window (the recording does not say alpha:
    it is a nuisance of the steady-state fit, which also absorbs an unknown load difference)."""
    grid = np.abs(imu_first_harmonic(parameters, measured.omega[:, None], ALPHA_GRID[None, :], point_p))
    error = (_log_ratio(grid, measured.amplitude[:, None, :], measured.floor) ** 2).sum(axis=2)
    return grid[np.arange(grid.shape[0]), np.argmin(error, axis=1)]


def _log_ratio(model, measured, floor):
    return np.log((model + floor) / (measured + floor))


def with_values(base: Parameters, keys: Sequence[str], values: Sequence[float]) -> Parameters:
    """``base`` with each dotted key (``section.name``) set to its value."""
    sections: dict[str, dict[str, float]] = {}
    for key, value in zip(keys, values):
        section, name = key.split(".")
        sections.setdefault(section, {})[name] = float(value)
    for section, changes in sections.items():
        base = base.replace(section, **changes)
    return base


def value_of(parameters: Parameters, key: str) -> float:
    section, name = key.split(".")
    return float(getattr(getattr(parameters, section), name))


@dataclasses.dataclass
class FitResult:
    """What ``fit`` found: the fitted parameters and how well they are known."""

    parameters: Parameters
    keys: tuple                        # the parameters fitted
    values: np.ndarray                 # their fitted values [SI]
    standard_errors: np.ndarray        # [SI]
    correlations: np.ndarray           # (k, k)
    not_identifiable: tuple            # asked for, left at the base value
    residual_rms: float                # of the log amplitude ratio over windows and moving channels [1]
    simulations: int
    delta_m_load: float                # the differential load the simulated run settled on [N m]
    measured: Harmonics                # the recording's window amplitudes
    fitted: Harmonics                  # the fitted model's, from its simulated run
    moving: np.ndarray                 # (6,) bool: the channels that took part


def identifiable(base: Parameters, keys: Sequence[str], measured: Harmonics, point_p) -> tuple[list, list]:
    """Split ``keys`` into those the recording reveals and those it cannot (``IDENTIFIABLE_SHARE``)."""
    reference = steady_harmonics(base, measured, point_p)
    kept, dropped = [], []
    for key in keys:
        moved = steady_harmonics(with_values(base, [key], [1.1 * value_of(base, key)]), measured, point_p)
        change = np.abs(moved - reference) / (measured.floor + 1e-300)
        (kept if np.sqrt((change ** 2).sum()) > IDENTIFIABLE_SIGMA else dropped).append(key)
    return kept, dropped


class SimulatedFeatures:
    """The fit's forward model: the recording's setpoint series simulated with the twin's compiled model
    (model/rundown.py), and the log ratio of its first-harmonic amplitudes to the recording's in the moving
    channels, per window at the recorded frequency and chirp (a fixed least-squares projector per window). Where the
    recording is sampled at twice MIN_RATE or more, every second sample is used (the model runs the same; the rotor
    frequency of a window is known, and its first harmonic needs no more)."""

    CHECK_EVERY = 8
    """``cost`` compares its sum so far with its bound after every CHECK_EVERY windows [1]."""
    DIVERGED = 10.0
    """The residual of each window of a run whose model diverged [1]."""

    def __init__(self, recording: Recording, index: np.ndarray, measured: Harmonics, moving: np.ndarray, dt: float,
                 f_scale: float = 0.1):
        from .rundown_recording import MIN_RATE

        rate = 1.0 / float(np.median(np.diff(recording.t)))
        self.every = 2 if rate >= 2 * MIN_RATE and not np.any(index[:, 0] % 2) else 1
        self.recording, self.moving, self.dt, self.f_scale = recording, moving, dt, f_scale
        self.index = index[:, ::self.every]
        self.measured, self.floor = measured.amplitude[:, moving], measured.floor[moving]
        tau, slope = _window_clock(recording.t, recording.setpoint, index)
        self.projector = _sine_basis(tau[:, ::self.every], measured.omega, slope)[1][:, 1:]   # (w, 2, L)
        self.runs = self.stopped = 0

    def _start(self, parameters: Parameters, delta_m_load: float) -> Rundown:
        self.runs += 1
        return Rundown(parameters, self.recording.t, self.recording.setpoint, dt=self.dt,
                       point_p=self.recording.point_p, delta_m_load=delta_m_load, every=self.every)

    def _window_ratios(self, run: Rundown, windows: slice) -> np.ndarray:
        samples = run.imu[self.index[windows]][:, :, self.moving]
        coefficients = np.einsum("wkl,wlc->wkc", self.projector[windows], samples)
        return _log_ratio(np.hypot(coefficients[:, 0], coefficients[:, 1]), self.measured[windows],
                          self.floor)

    def residual(self, parameters: Parameters, delta_m_load: float) -> np.ndarray:
        """Log amplitude ratios (w x moving channels, flattened) of the run with differential load ``delta_m_load``
        [N m]; DIVERGED everywhere where the model diverges."""
        run = self._start(parameters, delta_m_load)
        if run.advance(len(self.recording.t)) < len(self.recording.t):
            return np.full(self.measured.size, self.DIVERGED)
        return self._window_ratios(run, slice(None)).ravel()

    def cost(self, parameters: Parameters, delta_m_load: float, bound: float, rho: Callable) -> float:
        """The cost sum(rho((r / f_scale)^2)) of ``residual``, window by window; a partial sum at or above ``bound``
        once the windows simulated so far reach it (rho is not negative: the rest of the run is not simulated)."""
        run, total, count = self._start(parameters, delta_m_load), 0.0, len(self.index)
        for first in range(0, count, self.CHECK_EVERY):
            windows = slice(first, min(first + self.CHECK_EVERY, count))
            needed = int(self.index[windows.stop - 1, -1]) + 1
            if run.advance(needed) < needed:
                return self.measured.size * float(rho((self.DIVERGED / self.f_scale) ** 2))
            total += float(np.sum(rho((self._window_ratios(run, windows) / self.f_scale) ** 2)))
            if total >= bound and windows.stop < count:
                self.stopped += 1
                break
        return total


def fit(recording: Recording, base: Parameters, keys: Sequence[str] = DEFAULT_FIT, *, dt: float = DEFAULT_DT,
        delta_m_load: float = 0.01, progress: Callable[[str], None] = lambda text: None) -> FitResult:
    """Fit ``keys`` of ``base`` to ``recording``: a steady-state fit to start, then the simulated run: from that start
    SCAN_CYCLES scans, each followed by a local search (Cauchy loss), and a final local search (soft-l1).

    Values are fitted as log factors of the base values (stiffness and damping stay positive). The simulated
    run also fits the differential load dM of eq 4.5 [N m] (from ``delta_m_load``): it sets the phase lag, and
    with it how much of the other state's motion the recording shows.
    """
    from scipy.optimize import least_squares

    index = windows(recording.t)
    measured = harmonics(recording.t, recording.setpoint, recording.imu, index)
    moving = measured.amplitude.max(axis=0) > MOVING * measured.floor
    kept, dropped = identifiable(base, keys, measured, recording.point_p)
    progress(f"{len(index)} windows, channels {', '.join(np.array(IMU_CHANNELS)[moving])}; fitting {', '.join(kept)}"
             + (f"; not identifiable: {', '.join(dropped)}" if dropped else ""))
    start = np.array([value_of(base, key) for key in kept])

    def steady_residual(x):
        model = steady_harmonics(with_values(base, kept, start * np.exp(x)), measured, recording.point_p)
        return _log_ratio(model, measured.amplitude, measured.floor)[:, moving].ravel()

    first = least_squares(steady_residual, np.zeros(len(kept)), loss="soft_l1", f_scale=0.1, x_scale=0.1)
    progress(f"steady-state fit: rms {_rms(first.fun):.3g} after {first.nfev} evaluations")
    model = SimulatedFeatures(recording, index, measured, moving, dt)

    def residual(x):
        return model.residual(with_values(base, kept, start * np.exp(x[:-1])), x[-1])

    def cauchy_cost(x, bound):
        return model.cost(with_values(base, kept, start * np.exp(x[:-1])), x[-1], bound, _LOSSES["cauchy"][0])

    steps, x0 = np.append(np.full(len(kept), 0.01), 0.002), np.append(first.x, delta_m_load)
    robust = x0
    for cycle in range(SCAN_CYCLES):
        robust = broyden_least_squares(residual, scan(cauchy_cost, robust, kept, progress=progress), steps,
                                       loss="cauchy", progress=progress).x
        progress(f"scan {cycle + 1} of {SCAN_CYCLES} and its local search: {model.runs} simulations so far "
                 f"({model.stopped} stopped early)")
    second = broyden_least_squares(residual, robust, steps, progress=progress)
    values = start * np.exp(second.x[:-1])
    errors, correlations = _uncertainty(second, values)
    progress(f"simulated fit: rms {_rms(second.fun):.3g} after {model.runs} simulations, dM {second.x[-1]:.4f} N m")
    fitted = with_values(base, kept, values)
    run = simulate_imu(fitted, recording.t, recording.setpoint, dt=dt, point_p=recording.point_p,
                       delta_m_load=second.x[-1])
    return FitResult(fitted, tuple(kept), values, errors, correlations, tuple(dropped), _rms(second.fun),
                     model.runs + 1, float(second.x[-1]), measured,
                     harmonics(recording.t, recording.setpoint, run.imu, index), moving)


_LOSSES = {"soft_l1": (lambda z: 2.0 * (np.sqrt(1.0 + z) - 1.0), lambda z: 1.0 / np.sqrt(1.0 + z)),
           "cauchy": (np.log1p, lambda z: 1.0 / (1.0 + z))}
"""rho(z) and its derivative rho'(z) of z = (r / f_scale)^2: the robust losses ``broyden_least_squares`` knows."""


SCAN_FACTORS = {"damping": np.geomspace(0.4, 2.5, 9), "stiffness": np.linspace(0.7, 1.3, 25)}
"""Factors of the base value tried per parameter by ``scan`` (a conveyor's joints vary by about +-20 % in
stiffness and more in damping) [1]."""
SCAN_CYCLES = 2
"""Scans, each followed by a local search (Cauchy loss), before the final local search (soft-l1)."""


def scan(cost: Callable[[np.ndarray, float], float], x: np.ndarray, keys: Sequence[str], sweeps: int = 2,
         progress: Callable[[str], None] = lambda text: None) -> np.ndarray:
    """Coordinate scans of ``cost`` over log factors ``x`` of ``keys`` (then dM, kept): each damping ratio, then each
    stiffness tried at SCAN_FACTORS of its base value, the best point kept. ``cost(point, bound)`` is the Cauchy
    cost of the simulated run there, or any value at or above ``bound`` where it is not lower (the run may stop
    early: a scan keeps a trial only below the best so far).

    The simulated run's cost is a staircase where a parameter moves a state switch (the windows between the
    recording's switch and the model's sit in different synchronous states): a local search does not cross
    it, a scan does. The Cauchy loss counts a window in the other state as about one, whatever its ratio.
    """
    best = cost(x, math.inf)
    kinds = ["stiffness" if ".k_" in key else "damping" if "damping" in key else None for key in keys]
    for _ in range(sweeps):
        for i in sorted(range(len(keys)), key=lambda i: list(SCAN_FACTORS).index(kinds[i]) if kinds[i] else 9):
            for factor in SCAN_FACTORS.get(kinds[i], ()):
                trial = x.copy()
                trial[i] = math.log(factor)
                value = cost(trial, best)
                if value < best:
                    best, x = value, trial
            if kinds[i]:
                progress(f"  scanned {keys[i]}: x{math.exp(x[i]):.3f} of the base, Cauchy cost {best:.5g}")
    return x


def _window_clock(t, setpoint, index):
    """Per window of ``index``: sample times from its centre (w, L) [s] and the setpoint's slope (w,) [rad/s^2]."""
    tau = t[index] - t[index].mean(axis=1, keepdims=True)
    return tau, np.polyfit(np.arange(index.shape[1]), setpoint[index].T, 1)[0] / np.median(np.diff(t))


class Solution(NamedTuple):
    """Where ``broyden_least_squares`` stopped: x, the residual there and the Jacobian it holds."""

    x: np.ndarray
    fun: np.ndarray
    jac: np.ndarray
    evaluations: int


def broyden_least_squares(residual: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, steps: np.ndarray, *,
                          f_scale: float = 0.1, max_evaluations: int = 60, tolerance: float = 1e-3,
                          loss: str = "soft_l1", progress: Callable[[str], None] = lambda text: None) -> Solution:
    """Levenberg-Marquardt on a robust cost (``loss`` of _LOSSES) whose residual is expensive: the Jacobian comes from
    forward differences with ``steps`` and is then kept up to date by Broyden's rank-one update, so an
    iteration costs one evaluation (scipy.optimize.least_squares needs len(x) + 1 per iteration).

    When an accepted step lowers the cost by less than ``tolerance`` (relative), or three steps in a row fail,
    the Jacobian is differenced afresh; the search ends when that happens right after a fresh Jacobian, or
    after ``max_evaluations`` evaluations.
    """
    x = np.asarray(x0, float)
    r = residual(x)
    count = [1]

    def differenced(x, r):
        count[0] += x.size
        return np.stack([(residual(x + step * unit) - r) / step for step, unit in zip(steps, np.eye(x.size))], 1)

    def cost(values):
        return float(np.sum(_LOSSES[loss][0]((values / f_scale) ** 2)))

    jacobian, fresh, failures, damping = differenced(x, r), True, 0, 1e-3
    while count[0] < max_evaluations:
        weight = np.sqrt(_LOSSES[loss][1]((r / f_scale) ** 2))[:, None]      # the loss as reweighted squares
        a, g = (weight * jacobian).T @ (weight * jacobian), (weight * jacobian).T @ (weight[:, 0] * r)
        step = np.linalg.solve(a + damping * np.diag(np.diag(a) + 1e-12), -g)
        trial = residual(x + step)
        count[0] += 1
        jacobian = jacobian + np.outer(trial - r - jacobian @ step, step) / float(step @ step)
        before, after = cost(r), cost(trial)
        failures = 0 if after < before else failures + 1
        if after < before:
            x, r, damping = x + step, trial, max(damping / 3.0, 1e-7)
            progress(f"  evaluation {count[0]}: cost {after:.5g}")
        else:
            damping *= 4.0
        if (after < before and before - after < tolerance * before) or failures >= 3:
            if fresh:
                break
            jacobian, fresh, failures = differenced(x, r), True, 0
        elif after < before:
            fresh = False
    return Solution(x, r, jacobian, count[0])


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values ** 2)))


def _uncertainty(result, values):
    """Standard errors [SI] and correlations from the Jacobian at the solution (Gauss-Newton covariance)."""
    jacobian, residual = result.jac[:, :values.size], result.fun
    dof = max(1, residual.size - jacobian.shape[1])
    covariance = np.linalg.pinv(jacobian.T @ jacobian) * float(residual @ residual) / dof
    sigma = np.sqrt(np.maximum(np.diag(covariance), 0.0))
    correlations = covariance / np.outer(np.maximum(sigma, 1e-300), np.maximum(sigma, 1e-300))
    return values * sigma, correlations


MAX_RESIDUAL_RMS = 0.15
"""A fit whose residual rms (log amplitude ratio) stays above this does not describe the recording [1]
(fits that found the machine end near 0.07 with a real sensor's noise; one stuck in a local minimum at 0.4)."""
MAX_RAMP = 5.0
"""[rad/s^2] the fastest run-down the fit accepts (docs/calibration.md: about 1.5 rad/s^2)."""


def read(path, point_p=(0.0, 0.0, 0.0), *, topics: dict | None = None, dt: float = DEFAULT_DT) -> Recording:
    """A recording (rundown_recording.load_recording) on a uniform grid of whole model steps."""
    from .rundown_recording import load_recording, on_grid

    t, setpoint, imu = on_grid(load_recording(path, topics=topics), dt)
    return settled(Recording(t, setpoint, imu, tuple(float(v) for v in point_p)))


SETTLE = 5.0
"""[s] kept out after a start-up at the head of a recording (the fit's runs start settled)."""


def settled(recording: Recording) -> Recording:
    """The recording from SETTLE seconds after the rotors first run at the setpoint, if they start slower (a
    start-up recorded with the run: the fit's simulated runs start in steady operation)."""
    index = windows(recording.t)[:int(60.0 / HOP)]                 # a start-up is over within a minute
    found = harmonics(recording.t, recording.setpoint, recording.imu, index, span=(0.05, 1.04), points=400)
    at_speed = found.omega >= 0.95 * recording.setpoint[index].mean(axis=1)
    first = int(np.argmax(at_speed))
    if first == 0 or not at_speed.any():
        return recording
    keep = recording.t >= recording.t[index[first, -1]] + SETTLE
    return Recording(recording.t[keep] - recording.t[keep][0], recording.setpoint[keep], recording.imu[keep],
                     recording.point_p)


def check_keys(base: Parameters, keys: Sequence[str]) -> None:
    """ParameterError naming a key that is not a parameter of ``base`` (dotted ``section.name``)."""
    from .model.parameters import ParameterError, describe

    for key in keys:
        section, _, name = key.partition(".")
        if not name or not hasattr(base, section):
            raise ParameterError(f"--fit: '{key}' is not a dotted parameter name such as conveyor.k_x")
        describe(section, name)
        if not isinstance(value_of(base, key), float) or value_of(base, key) <= 0.0:
            raise ParameterError(f"--fit: {key} = {getattr(getattr(base, section), name)!r} cannot be fitted "
                                 "(a positive number is fitted as a factor of its base value)")


def check_run(recording: Recording, base: Parameters) -> None:
    """RecordingError where the run cannot reveal the suspension: too short, too fast, or past no resonance."""
    from .rundown_recording import RecordingError

    where = "the recording"
    if recording.t[-1] < 4 * WINDOW:
        raise RecordingError(f"{where} lasts {recording.t[-1]:.1f} s; a run-down takes about 100 s")
    speeds = recording.setpoint
    slope = np.abs(np.diff(speeds)) / np.diff(recording.t)
    window = max(1, int(round(1.0 / (recording.t[1] - recording.t[0]))))
    rate = np.convolve(slope, np.ones(window) / window, mode="valid").max() if slope.size >= window else 0.0
    if rate > MAX_RAMP:
        raise RecordingError(f"{where} ramps the setpoint at up to {rate:.1f} rad/s^2: too fast for the body to "
                             f"follow (at most {MAX_RAMP:g}; record at about 1.5 rad/s^2, docs/calibration.md)")
    resonances = analysis.natural_frequencies(base)
    passed = (resonances > speeds.min()) & (resonances < speeds.max())
    if not passed.any():
        raise RecordingError(
            f"{where} spans setpoints {speeds.min():.1f}-{speeds.max():.1f} rad/s and passes none of the base "
            f"preset's resonances ({', '.join(f'{w:.1f}' for w in resonances)} rad/s): run down to below the lowest")


def report(result: FitResult, base: Parameters, recording, base_name: str, seconds: float) -> dict:
    """The report (JSON-ready): parameters with standard errors and correlations, residuals, the natural
    frequencies and damping of base and fit, and the predicted state transitions of both."""
    from .model.parameters import describe

    parameters = {}
    for key, value, error in zip(result.keys, result.values, result.standard_errors):
        section, name = key.split(".")
        parameters[key] = {"base": value_of(base, key), "fitted": float(value), "standard_error": float(error),
                           "unit": describe(section, name)["unit"]}
    residual = _log_ratio(result.fitted.amplitude, result.measured.amplitude, result.measured.floor)
    return {
        "recording": str(recording), "base": base_name, "seconds": round(seconds, 2),
        "windows": int(result.measured.t.size), "simulations": result.simulations,
        "parameters": parameters,
        "not_identifiable": {key: "the recording does not move it (no motion in its coordinate, "
                                  "or no resonance of it passed)" for key in result.not_identifiable},
        "correlations": {"keys": list(result.keys), "matrix": np.round(result.correlations, 4).tolist()},
        "residual_rms": result.residual_rms,
        "residual_rms_per_channel": {name: float(np.sqrt(np.mean(residual[:, c] ** 2)))
                                     for c, name in enumerate(IMU_CHANNELS) if result.moving[c]},
        "delta_m_load_nm": result.delta_m_load,
        "natural_frequencies_rad_s": {"base": analysis.natural_frequencies(base).tolist(),
                                      "fitted": analysis.natural_frequencies(result.parameters).tolist()},
        "damping_ratios": {name: {"base": value_of(base, f"conveyor.{name}"),
                                  "fitted": value_of(result.parameters, f"conveyor.{name}")}
                           for name in ("damping_ratio_x", "damping_ratio_y", "damping_ratio_psi")},
        "transition_speeds_rad_s": {"base": analysis.general_transition_speeds(base, damping=True).tolist(),
                                    "fitted": analysis.general_transition_speeds(result.parameters,
                                                                                 damping=True).tolist()},
    }


def fitted_yaml(result: FitResult, base_name: str, recording) -> str:
    """A preset file: ``inherits`` the base preset (or holds a base file's values), the fitted values below,
    each with its standard error as a comment."""
    from pathlib import Path

    from .model.parameters import describe, read_yaml

    lines = [f"# vibsync-fit: {base_name} fitted to {recording} (residual rms {result.residual_rms:.3f};",
             "# not identifiable, left at the base value: " + (", ".join(result.not_identifiable) or "none") + ")"]
    base_path = Path(base_name)
    if base_path.suffix in (".yaml", ".yml"):
        import yaml

        data = read_yaml(base_path)
        for key in result.keys:
            data.get(key.split(".")[0], {}).pop(key.split(".")[1], None)
        lines.append(yaml.safe_dump(data, sort_keys=False).rstrip())
    else:
        lines.append(f"inherits: {base_name}")
    sections: dict[str, list] = {}
    for key, value, error in zip(result.keys, result.values, result.standard_errors):
        section, name = key.split(".")
        unit = describe(section, name)["unit"]
        sections.setdefault(section, []).append(f"  {name}: {value:.6g}   # [{unit}] +- {error:.2g} (1 sigma)")
    for section, entries in sections.items():
        lines += [f"{section}:", *entries]
    return "\n".join(lines) + "\n"


def plot(recording: Recording, result: FitResult, base: Parameters, path) -> None:
    """Measured against fitted window amplitudes over the rotor frequency, one panel per moving channel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    channels = np.flatnonzero(result.moving)
    figure, axes = plt.subplots(len(channels), 1, figsize=(8, 2.2 * len(channels)), sharex=True, squeeze=False)
    units = ("m/s^2",) * 3 + ("rad/s",) * 3
    for axis, c in zip(axes[:, 0], channels):
        axis.semilogy(result.measured.omega, result.measured.amplitude[:, c], ".", ms=3, label="recorded")
        axis.semilogy(result.fitted.omega, result.fitted.amplitude[:, c], "-", lw=1, label="fitted twin")
        axis.set_ylabel(f"{IMU_CHANNELS[c]} [{units[c]}]")
        axis.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(loc="upper left")
    axes[-1, 0].set_xlabel("rotor speed [rad/s]")
    axes[0, 0].set_title(f"first-harmonic amplitude per window (residual rms {result.residual_rms:.3f})")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
