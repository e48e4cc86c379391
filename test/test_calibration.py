"""vibsync-fit (calibration.py): the features against known signals, the errors a plant recording can have,
and the fit against recordings the twin makes itself with hidden parameters and a real sensor's noise."""
import csv
import math
import subprocess
import sys

import numpy as np
import pytest

from vibsync_ros import calibration as cal
from vibsync_ros.model import analysis
from vibsync_ros.model.parameters import load_file, load_preset
from vibsync_ros.model.rundown import simulate_imu
from vibsync_ros.rundown_recording import CSV_COLUMNS
from vibsync_ros.scenario import load_scenario

BASE = "table1_5b_7c"
RATE = 500.0                                      # [Hz] the IMU of the sensor
NOISE = np.array([0.05] * 3 + [0.002] * 3)        # accelerometer [m/s^2] and gyro [rad/s] sigma per sample


def rundown_setpoint(t):
    """The run of config/scenarios/rundown.yaml from its 50 Hz plateau on (the recording starts in operation)."""
    scenario = load_scenario("rundown")
    return np.array([scenario.setpoint_at(10.0 + ti) for ti in t])


def hidden_machine(seed: int):
    """row 5b with stiffness +-25 %, damping x0.5-2 and e +-10 %, drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    base = load_preset(BASE)
    factors = [rng.uniform(0.75, 1.25) if ".k_" in k else rng.uniform(0.5, 2.0) if "damping" in k
               else rng.uniform(0.9, 1.1) for k in cal.DEFAULT_FIT]
    return cal.with_values(base, cal.DEFAULT_FIT, [cal.value_of(base, k) * f for k, f in zip(cal.DEFAULT_FIT, factors)])


def write_recording(path, machine, seed: int, dt: float = 1e-3, duration: float = 105.0):
    t = np.arange(0.0, duration, 1.0 / RATE)
    setpoint = rundown_setpoint(t)
    run = simulate_imu(machine, t, setpoint, dt=dt, delta_m_load=0.02)
    assert run.finite
    imu = run.imu + np.random.default_rng(seed + 1000).normal(size=run.imu.shape) * NOISE
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        writer.writerows(np.column_stack([t, setpoint, imu]).tolist())
    return path


def fig7_switches(parameters):
    """The Fig. 7 ramp's changes into a locked state of a machine, from the ramp's start on: (state, speed [rad/s]).

    The start-up is left out: a hidden machine may be captured at a resonance on the way up, and whether the
    estimator calls that capture locked is a detail beyond any fit (seed 4: the truth 'undesired' at 94.2 rad/s,
    the fitted twin 'unsynchronized' at 94.6; on the ramp both lock into 'undesired' at 103.5 rad/s). Their speeds
    are not held to the fit: a locked state is often reached long after a static transition, and that moment is
    sensitive beyond any fit (seed 0: 0.1 % of k_x moves it by 0.9 rad/s, 10 % of the unidentifiable
    damping_ratio_y by 3.7 rad/s). The sequence of states is held, and the static transition speeds of
    analysis.general_transition_speeds to 0.5 rad/s."""
    from vibsync_ros import runner

    scenario = load_scenario("fig7")
    ramp = next(segment.start for segment in scenario.setpoint.segments if segment.kind == "ramp")
    scenario = scenario.__class__(**{**scenario.__dict__, "parameters": parameters})
    summary = runner.run_scenario(scenario).as_dict()
    return [(change["to"], change["omega"]) for change in summary["state_changes"]
            if change["to"] in ("desired", "undesired") and change["t"] >= ramp]


def test_harmonics_recover_a_chirped_sine_under_noise():
    t = np.arange(0.0, 20.0, 1.0 / RATE)
    setpoint = 120.0 - 1.5 * t
    omega = 0.99 * setpoint                                  # 1 % slip
    phase = np.cumsum(omega) / RATE
    imu = np.zeros((t.size, 6))
    imu[:, 0] = 7.0 * np.cos(phase + 0.3) + 9.81 * 0.0
    imu[:, 5] = 0.04 * np.sin(phase)
    imu += np.random.default_rng(1).normal(size=imu.shape) * NOISE
    found = cal.harmonics(t, setpoint, imu, cal.windows(t))
    assert np.allclose(found.amplitude[:, 0], 7.0, rtol=0.01)
    assert np.allclose(found.amplitude[:, 5], 0.04, rtol=0.03)
    assert np.allclose(found.omega, np.interp(found.t, t, omega), atol=0.1)


def test_the_steady_first_harmonic_is_what_the_simulated_imu_reads_at_a_held_speed():
    parameters = load_preset(BASE)
    t = np.arange(0.0, 20.0, 1.0 / RATE)
    run = simulate_imu(parameters, t, np.full(t.size, 150.0), delta_m_load=0.0, lead_in=20.0)
    found = cal.harmonics(t, np.full(t.size, 150.0), run.imu, cal.windows(t))
    expected = np.abs(cal.imu_first_harmonic(parameters, found.omega, math.pi, (0.0, 0.0, 0.0)))
    moving = expected.max(axis=0) > 1e-3
    assert np.allclose(found.amplitude[:, moving], expected[:, moving], rtol=0.01)


def test_a_rundown_sampled_in_pieces_is_the_run_in_one_piece():
    from vibsync_ros.model.rundown import Rundown

    parameters = load_preset(BASE)
    t = np.arange(0.0, 12.0, 1.0 / RATE)
    setpoint = rundown_setpoint(t)
    whole = simulate_imu(parameters, t, setpoint, delta_m_load=0.02)
    pieces, every_second = (Rundown(parameters, t, setpoint, delta_m_load=0.02, every=n) for n in (1, 2))
    for end in (1, 997, 3001, t.size, t.size + 5):
        pieces.advance(end)
        every_second.advance(end)
    assert pieces.result().finite and np.array_equal(pieces.result().imu, whole.imu)
    assert np.array_equal(every_second.result().imu[::2], whole.imu[::2])
    assert np.array_equal(every_second.result().alpha[::2], whole.alpha[::2])


def test_the_scans_cost_stops_a_run_only_where_it_cannot_be_the_best():
    """SimulatedFeatures.cost: without a bound the Cauchy cost of the residual; with a bound below it, a partial sum
    at or above the bound (and not above the whole), the run stopped early; with a bound above it, the whole."""
    parameters, t = load_preset(BASE), np.arange(0.0, 30.0, 1.0 / RATE)
    setpoint = rundown_setpoint(t)
    imu = simulate_imu(hidden_machine(3), t, setpoint, delta_m_load=0.02).imu
    recording = cal.Recording(t, setpoint, imu + np.random.default_rng(3).normal(size=imu.shape) * NOISE, (0, 0, 0))
    index = cal.windows(t)
    measured = cal.harmonics(t, setpoint, recording.imu, index)
    moving = measured.amplitude.max(axis=0) > cal.MOVING * measured.floor
    model = cal.SimulatedFeatures(recording, index, measured, moving, 1e-3)
    assert model.every == 2
    rho = cal._LOSSES["cauchy"][0]
    whole = float(np.sum(rho((model.residual(parameters, 0.02) / 0.1) ** 2)))
    assert model.cost(parameters, 0.02, math.inf, rho) == pytest.approx(whole, rel=1e-12)
    assert model.cost(parameters, 0.02, 2 * whole, rho) == pytest.approx(whole, rel=1e-12) and model.stopped == 0
    partial = model.cost(parameters, 0.02, 0.3 * whole, rho)
    assert 0.3 * whole <= partial < whole and model.stopped == 1


def _fit_cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "vibsync_ros.fit_cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout)


def _csv(path, rows, header=CSV_COLUMNS):
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows(rows)
    return path


@pytest.mark.parametrize("case, expected", [
    ("missing_column", "missing column(s) imu_wz"),
    ("nan", "imu_ay is nan at line 5"),
    ("backwards", "IMU time does not increase at sample 4"),
    ("slow_imu", "the IMU runs at 100 Hz; the fit needs at least 200 Hz"),
    ("too_fast", "too fast for the body to follow"),
    ("short", "lasts 2.0 s"),
    ("no_resonance", "passes none of the base preset's resonances"),
    ("no_file", "no such file"),
])
def test_a_recording_the_fit_cannot_use_is_refused_naming_what_and_where(tmp_path, case, expected):
    t = np.arange(0.0, 30.0, 1.0 / RATE)
    setpoint = np.full(t.size, 157.0)
    imu = np.sin(157.0 * t)[:, None] * np.ones(6)
    rows = np.column_stack([t, setpoint, imu])
    if case == "missing_column":
        path = _csv(tmp_path / "r.csv", rows[:, :-1], CSV_COLUMNS[:-1])
    elif case == "nan":
        rows[3, 3] = math.nan
        path = _csv(tmp_path / "r.csv", rows)
    elif case == "backwards":
        rows[3, 0] = rows[1, 0]
        path = _csv(tmp_path / "r.csv", rows)
    elif case == "slow_imu":
        path = _csv(tmp_path / "r.csv", rows[::5])
    elif case == "too_fast":
        rows[:, 1] = 157.0 - 10.0 * t
        path = _csv(tmp_path / "r.csv", rows)
    elif case == "short":
        path = _csv(tmp_path / "r.csv", rows[:int(2 * RATE) + 1])
    elif case == "no_resonance":
        path = _csv(tmp_path / "r.csv", rows)
    else:
        path = tmp_path / "absent.csv"
    result = _fit_cli(path, "--preset", BASE, "-o", tmp_path / "fitted.yaml")
    assert result.returncode == 2, result.stderr
    assert expected in result.stderr, result.stderr
    assert "Traceback" not in result.stderr and not (tmp_path / "fitted.yaml").exists()


def test_an_unknown_fit_key_is_refused(tmp_path):
    result = _fit_cli(tmp_path / "r.csv", "--preset", BASE, "--fit", "conveyor.kx", "-o", tmp_path / "f.yaml")
    assert result.returncode == 2 and "conveyor.kx" in result.stderr, result.stderr


SEEDS = range(5)
"""The hidden machines of the seed study (docs/calibration.md, 'How well it works')."""


@pytest.mark.slow
@pytest.mark.parametrize("seed, dt", [(seed, 1e-3) for seed in SEEDS] + [(0, 5e-4)])
def test_the_fit_recovers_a_hidden_machine_from_a_noisy_rundown(tmp_path, seed, dt):
    """A hidden machine (``hidden_machine(seed)``) from its noisy run-down, recorded by the model at step ``dt``
    (the fit's steps 1 ms: at 0.5 ms the recording is another model's): the identifiable stiffnesses within 1 %,
    damping ratios within 15 %, e within 2 %, the rest reported and left at the base; the static transitions to
    0.5 rad/s and the Fig. 7 ramp's sequence of states."""
    truth, base = hidden_machine(seed), load_preset(BASE)
    recording = write_recording(tmp_path / "rundown.csv", truth, seed, dt=dt)
    result = _fit_cli(recording, "--preset", BASE, "-o", tmp_path / "fitted.yaml", "--report", tmp_path / "r.json",
                      "--plot", tmp_path / "fit.png", timeout=1200)
    assert result.returncode == 0, result.stderr
    fitted = load_file(tmp_path / "fitted.yaml")
    import json

    report = json.loads((tmp_path / "r.json").read_text())
    for key in cal.DEFAULT_FIT:
        found, true, start = (cal.value_of(p, key) for p in (fitted, truth, base))
        if key in report["not_identifiable"]:
            assert found == start, key
        elif ".k_" in key:
            assert found == pytest.approx(true, rel=0.01), key
        elif "damping" in key:
            assert found == pytest.approx(true, rel=0.15), key
        else:
            assert found == pytest.approx(true, rel=0.02), key
    assert {"conveyor.k_x", "conveyor.k_y", "conveyor.k_psi", "conveyor.e"} <= set(report["parameters"])
    assert {"conveyor.k_z", "conveyor.k_theta", "conveyor.k_phi"} <= set(report["not_identifiable"])
    found = analysis.general_transition_speeds(fitted, damping=True)
    for speed in analysis.general_transition_speeds(truth, damping=True):
        assert np.min(np.abs(found - speed)) < 0.5, (speed, found)
    assert [to for to, _ in fig7_switches(fitted)] == [to for to, _ in fig7_switches(truth)]
    assert (tmp_path / "fit.png").stat().st_size > 10_000


@pytest.mark.slow
def test_a_fit_that_does_not_find_the_machine_says_so(tmp_path):
    """Seed 1's hidden machine (k_y and k_psi +22 %) with only e fitted: no unbalance explains the recording
    (residual rms above MAX_RESIDUAL_RMS); vibsync-fit must not pass that off as fitted (exit 1, the reason named)."""
    recording = write_recording(tmp_path / "rundown.csv", hidden_machine(1), 1)
    result = _fit_cli(recording, "--preset", BASE, "--fit", "conveyor.e", "-o", tmp_path / "fitted.yaml")
    assert result.returncode == 1, result.stderr
    assert "does not match the recording" in result.stderr and "local minimum" in result.stderr
    assert not (tmp_path / "fitted.yaml").exists()


def test_ctrl_c_stops_the_fit_with_130_and_writes_nothing(tmp_path):
    import signal

    recording = write_recording(tmp_path / "rundown.csv", load_preset(BASE), 3, duration=60.0)
    process = subprocess.Popen([sys.executable, "-m", "vibsync_ros.fit_cli", str(recording), "--preset", BASE,
                                "-o", str(tmp_path / "fitted.yaml")], stderr=subprocess.PIPE, text=True)
    for line in process.stderr:                     # the fit has started: its first progress line
        if "windows" in line:
            break
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert not (tmp_path / "fitted.yaml").exists()


MCAP_SCENARIO = """\
description: "calibration MCAP route: in operation at 50 Hz, 6 s there, a ramp down at 1.5 rad/s^2"
preset: table1_5b_7c
duration: 14.0
dt: 0.001
decimation: 2
overrides:
  imu: {rate: 500.0}
initial: {phi1: 0.0, phi2: 3.14159, omega1: 157.08, omega2: 157.08, frequency_hz: 50.0, body: orbit}
setpoint:
  - {type: step, t: 0.0, frequency_hz: 50.0}
  - {type: ramp, t0: 6.0, t1: 36.0, omega_s: 112.08}
loads:
  delta_m_load:
    - {type: step, t: 0.0, value: 0.02}
"""


@pytest.mark.slow   # 14 s recorded per sample at a 500 Hz IMU: 1-3 min on the loaded 2-core machine
def test_a_twin_recorded_mcap_reads_as_the_run_it_recorded(tmp_path):
    """vibsync-sim --mcap (the twin's /trough/imu and /speed_setpoint) through calibration.read: nothing is cut
    from a run that starts in operation, the setpoint is the scenario's, and the IMU's window amplitudes are those
    of the base machine simulated under the setpoint read (model/rundown.py) to 2 % in the channels that move."""
    pytest.importorskip("mcap_ros2.reader")
    from vibsync_ros.sim_cli import main as vibsync_sim

    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(MCAP_SCENARIO)
    assert vibsync_sim([str(scenario), "--mcap", str(tmp_path / "run.mcap"), "--quiet"]) == 0
    recording = cal.read(tmp_path / "run.mcap")
    assert recording.t[-1] == pytest.approx(14.0, abs=0.01)
    assert np.median(np.diff(recording.t)) == pytest.approx(1.0 / RATE)
    expected = [load_scenario(scenario).setpoint_at(ti) for ti in recording.t]
    assert np.allclose(recording.setpoint[1:-1], expected[1:-1], atol=0.05)
    index = cal.windows(recording.t)
    read = cal.harmonics(recording.t, recording.setpoint, recording.imu, index)
    run = simulate_imu(load_preset(BASE), recording.t, recording.setpoint, delta_m_load=0.02)
    model = cal.harmonics(recording.t, recording.setpoint, run.imu, index)
    moving = read.amplitude.max(axis=0) > 0.1 * read.amplitude.max()
    assert moving.sum() >= 1 and np.max(read.amplitude[:, moving]) > 1.0
    assert np.allclose(read.amplitude[:, moving], model.amplitude[:, moving], rtol=0.02)
