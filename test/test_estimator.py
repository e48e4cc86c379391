"""SynchronizationEstimator on synthetic sample sequences and on the full model."""
import dataclasses
import json
import math
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from vibsync_ros.model import analysis as an
from vibsync_ros.model import drivability, jit, stability
from vibsync_ros.model import estimator as estimator_module
from vibsync_ros.model.estimator import MOTIONS, STATES, SynchronizationEstimator, SyncStatus
from vibsync_ros.model.parameters import load_preset
from vibsync_ros.model.simulation import ConveyorSimulation, Sample

DT = 1e-3
NOMINAL = 157.08


def _sample(t, phi1, phi2, omega1, omega2, delta_m=0.0):
    zeros = np.zeros(6)
    return Sample(t=t, phi=np.array([phi1, phi2]), omega=np.array([omega1, omega2]), m_el=np.zeros(2),
                  rotor_loads=np.array([0.5 * delta_m, -0.5 * delta_m]), alpha=math.remainder(phi2 - phi1, 2 * math.pi),
                  omega_s=NOMINAL, setpoint=NOMINAL, body=zeros, body_velocity=zeros, body_acceleration=zeros,
                  point_position=np.zeros(3), point_velocity=np.zeros(3), point_acceleration=np.zeros(3))


def _run(estimator, duration, alpha_of_t, omega_of_t=lambda t: NOMINAL, dt=DT, noise=0.0, delta_m=0.0, seed=1):
    """Feed samples of rotors at omega(t) with phase difference alpha(t) (+ noise); statuses returned."""
    rng = np.random.default_rng(seed)
    statuses, phi1 = [], 0.0
    for k in range(round(duration / dt) + 1):
        t = k * dt
        omega = omega_of_t(t)
        phi1 += omega * dt
        # within-revolution ripple at 2 omega, as in the full model, plus white noise
        ripple = 0.01 * math.sin(2 * phi1)
        alpha = alpha_of_t(t) + ripple + noise * rng.standard_normal()
        w1 = omega + 2.0 * math.cos(2 * phi1) + 20 * noise * rng.standard_normal()
        statuses.append(estimator.update(_sample(t, phi1, phi1 + alpha, w1, omega - 2.0 * math.cos(2 * phi1),
                                                 delta_m)))
    return statuses


@pytest.fixture
def case_a():
    return load_preset("fig9_a")


def test_interface(case_a):
    assert STATES == ("starting", "desired", "undesired", "unsynchronized")
    names = [f.name for f in dataclasses.fields(SyncStatus)]
    assert names == ["t", "state", "alpha", "alpha_rate", "phase_lag", "slip_count", "omega", "delta_m_load",
                     "m_sync_max", "margin", "c_factor", "machine_class", "predicted_state", "nearest_transition",
                     "held_stable", "dynamic_margin", "motion", "alpha_swing"]
    with pytest.raises(ValueError, match="dt"):
        SynchronizationEstimator(case_a, 0.0)


def test_constant_alpha_near_pi_is_desired(case_a):
    estimator = SynchronizationEstimator(case_a, DT)
    statuses = _run(estimator, 3.0, lambda t: math.pi - 0.3, noise=0.05, delta_m=0.3)
    assert statuses[0].state == "starting"
    late = statuses[1000:]
    assert all(s.state == "desired" for s in late)
    last = late[-1]
    assert last.slip_count == 0 and abs(last.alpha_rate) < 0.05
    assert np.mean([s.phase_lag for s in late]) == pytest.approx(-0.3, abs=0.005)
    assert last.omega == pytest.approx(NOMINAL, abs=0.2)
    m = abs(float(an.general_sync_moment_amplitude(case_a, last.omega, damping=True)))   # desired_max here
    plane = float(an.sync_moment_max(case_a, last.omega, damping=True))
    assert last.m_sync_max == pytest.approx(m, rel=1e-4)
    assert m == pytest.approx(plane, rel=0.02)  # 0.595 N m; J_w shifts it a little
    assert last.margin == pytest.approx(m - 0.3, rel=1e-4)
    assert last.c_factor == pytest.approx(m / 1.0, rel=1e-4) and last.machine_class == "conveyor"
    assert last.predicted_state == "desired"
    assert last.held_stable and last.dynamic_margin == pytest.approx(
        float(stability.state_stability(case_a, last.omega).margin), rel=0.05)   # 0.15 1/s: the y mode's damping
    assert last.nearest_transition == pytest.approx(max(estimator.tables.transitions), abs=1e-9)
    # the highest static sign change of case A (eq 3.3) is 31.8 rad/s; above it, up to 35.6 rad/s, the desired
    # state is statically stable but oscillatory-unstable on the Fig. 9 drive
    assert an.general_transition_speeds(case_a, damping=True).max() == pytest.approx(31.872, abs=0.1)
    below, above = (float(stability.state_stability(case_a, w).growth_rate) for w in (33.0, 40.0))
    assert below > 0.0 > above and 33.0 < last.nearest_transition < 40.0


def test_constant_alpha_near_zero_is_undesired(case_a):
    estimator = SynchronizationEstimator(case_a, DT)
    statuses = _run(estimator, 3.0, lambda t: 0.2, noise=0.05)
    assert all(s.state == "undesired" for s in statuses[1000:])
    assert np.mean([s.phase_lag for s in statuses[1000:]]) == pytest.approx(0.2 - math.pi, abs=0.005)


def test_linearly_growing_alpha_slips(case_a):
    """alpha grows by pi rad/s: unsynchronized, one slip per 2 s after the start-up (~0.5 s) is over."""
    estimator = SynchronizationEstimator(case_a, DT)
    statuses = _run(estimator, 9.5, lambda t: math.pi * t, noise=0.02)
    assert all(s.state == "unsynchronized" for s in statuses[2000:])
    assert statuses[-1].slip_count == 4                       # 4.5 turns after ~0.5 s
    assert statuses[-1].alpha_rate == pytest.approx(math.pi, rel=0.02)
    counts = [s.slip_count for s in statuses]
    assert all(b - a in (0, 1) for a, b in zip(counts, counts[1:]))


def test_negative_slips_count_too(case_a):
    estimator = SynchronizationEstimator(case_a, DT)
    statuses = _run(estimator, 9.5, lambda t: -math.pi * t)
    assert statuses[-1].slip_count == 4 and statuses[-1].state == "unsynchronized"


def test_slip_from_a_locked_state_and_relock(case_a):
    """Locked at pi, one slow 2 pi slip in 2 s, locked again: one slip, back to desired."""
    def alpha(t):
        return math.pi + (0.0 if t < 2.0 else 2 * math.pi * min(1.0, (t - 2.0) / 2.0))
    estimator = SynchronizationEstimator(case_a, DT)
    statuses = _run(estimator, 8.0, alpha)
    by_time = {round(s.t, 3): s for s in statuses}
    assert by_time[1.9].state == "desired"
    assert by_time[3.0].state == "unsynchronized"
    assert statuses[-1].state == "desired" and statuses[-1].slip_count == 1


@pytest.mark.parametrize("delta_m, relocked", [(0.8, False), (0.3, True)])
def test_no_relock_while_the_load_exceeds_m_sync_max(case_a, delta_m, relocked):
    """A fast 2 pi slip, then alpha crawls at 0.15 rad/s through the desired band (the slow part of
    each slip of Fig. 9 A at 0.8 N m): above M_sync,max (0.595 N m) that is no lock; within it, it is."""
    def alpha(t):
        if t < 2.0:
            return math.pi
        fast_end = 2.0 + math.pi
        return math.pi + 2.0 * (min(t, fast_end) - 2.0) + 0.15 * max(t - fast_end, 0.0)
    estimator = SynchronizationEstimator(case_a, DT)
    statuses = _run(estimator, 12.0, alpha, delta_m=delta_m)
    assert statuses[1900].state == "desired"
    assert statuses[-1].slip_count == 1 and statuses[-1].margin == pytest.approx(0.595 - delta_m, abs=0.01)
    assert abs(statuses[-1].alpha_rate) == pytest.approx(0.15, rel=0.05)
    late = {s.state for s in statuses[9000:]}
    assert late == ({"desired"} if relocked else {"unsynchronized"})


def test_hysteresis_around_the_band_edge(case_a):
    """Locked desired, then alpha wanders +-0.15 rad around |alpha - pi| = pi/2: it stays desired;
    moved clearly past the edge it drifts through the band the analysis does not predict at this
    speed (unsynchronized) and, once it rests there, is a lock in the undesired state."""
    edge = 0.5 * math.pi

    def alpha(t):  # moves at <= 0.6 rad/s, below RATE_ENTER
        if t < 4.0:
            return edge + max(0.8 * (1.5 - t) / 1.5, 0.0) + 0.15 * math.sin(3 * max(t - 1.5, 0.0))
        return edge - 0.6 * min(1.0, t - 4.0)
    estimator = SynchronizationEstimator(case_a, DT)
    statuses = _run(estimator, 8.0, alpha, noise=0.03)
    assert all(s.state == "desired" for s in statuses[1000:4400])
    assert any(s.state == "unsynchronized" for s in statuses[4400:5200])
    assert all(s.state == "undesired" for s in statuses[7000:])


def test_starting_while_accelerating(case_a):
    estimator = SynchronizationEstimator(case_a, DT)
    ramp = lambda t: min(NOMINAL, 10.0 + 31.4 * t)
    statuses = _run(estimator, 6.5, lambda t: math.pi, omega_of_t=ramp)
    by_time = {round(s.t, 3): s for s in statuses}
    assert all(by_time[round(t, 3)].state == "starting" for t in np.arange(0.0, 4.7, 0.1))
    assert by_time[6.5].state == "desired"


def test_standstill_is_starting(case_a):
    estimator = SynchronizationEstimator(case_a, DT)
    statuses = _run(estimator, 2.0, lambda t: math.pi, omega_of_t=lambda t: 0.0)
    assert statuses[-1].state == "starting" and statuses[-1].slip_count == 0


def test_bad_samples_are_ignored(case_a):
    estimator = SynchronizationEstimator(case_a, DT)
    first = estimator.update(_sample(math.nan, 0.0, math.pi, NOMINAL, NOMINAL))
    assert first.state == "starting" and math.isnan(first.alpha) and estimator.rejected_samples == 1
    statuses = _run(estimator, 1.5, lambda t: math.pi)
    good = statuses[-1]
    for bad in (_sample(1.6, math.nan, 0.0, NOMINAL, NOMINAL), _sample(1.6, 0.0, 3.0, math.inf, NOMINAL),
                _sample(1.6, 0.0, 3.0, NOMINAL, NOMINAL, delta_m=math.nan), object()):
        assert estimator.update(bad) is good
    assert estimator.rejected_samples == 5


def test_time_going_back_restarts(case_a):
    estimator = SynchronizationEstimator(case_a, DT)
    _run(estimator, 9.5, lambda t: math.pi * t)
    assert estimator.update(_sample(0.0, 0.0, math.pi, NOMINAL, NOMINAL)).state == "starting"
    statuses = _run(estimator, 2.0, lambda t: math.pi)
    assert statuses[-1].slip_count == 0 and statuses[-1].state == "desired"


def test_reset_and_set_parameters():
    parameters = load_preset("table1_5b_7c")
    estimator = SynchronizationEstimator(parameters, DT)
    status = _run(estimator, 2.0, lambda t: 0.1, omega_of_t=lambda t: 131.0)[-1]
    assert status.state == "undesired" and status.predicted_state == "undesired"
    # the zero of G (eq 3.3) below, above it the undesired orbit needs more than the breakdown torque (issue 18)
    speeds = an.general_transition_speeds(parameters, parameters.omega_max, damping=True)
    zero_of_g = speeds[np.argmin(np.abs(speeds - status.omega))]
    assert zero_of_g == pytest.approx(128.102, abs=1.0)
    assert status.nearest_transition == pytest.approx(132.8, abs=0.1)
    assert drivability.drivable(parameters, 132.6, "undesired") and not drivability.drivable(parameters, 133.0,
                                                                                              "undesired")
    assert estimator.tables.transitions[estimator.tables.transitions.index(status.nearest_transition) - 1] == \
        pytest.approx(zero_of_g, abs=0.05)
    assert status.held_stable and status.dynamic_margin > 0.0
    assert status.m_sync_max == pytest.approx(
        abs(float(an.general_sync_moment_amplitude(parameters, status.omega, True))), rel=1e-3)
    estimator.set_parameters(load_preset("table1_7a_7e"))
    status = _run(estimator, 0.01, lambda t: 0.1, omega_of_t=lambda t: 131.0)[-1]
    assert status.predicted_state == "desired" and status.nearest_transition == pytest.approx(31.78, abs=0.1)
    estimator.reset()
    assert estimator.update(_sample(5.0, 0.0, 0.1, 131.0, 131.0)).state == "starting"


def test_update_at_100_hz(case_a):
    """The node's rate: 10 ms between samples; alpha's 2 omega ripple is aliased, the state still holds."""
    estimator = SynchronizationEstimator(case_a, 0.01)
    statuses = _run(estimator, 4.0, lambda t: math.pi + 0.2, dt=0.01, noise=0.05)
    assert all(s.state == "desired" for s in statuses[150:])


def test_on_the_full_model_fig4():
    """Fig. 4 run settled at dM = 0.5 N m: desired, delta ~ 0.70 rad, margin = M_sync,max - 0.5."""
    parameters = load_preset("table1_4").replace("loads", delta_m_load=0.5)
    sim = ConveyorSimulation(parameters)
    sim.set_speed_setpoint(NOMINAL)
    sim.y[7], sim.y[14], sim.y[15], sim.omega_s = -2.44, NOMINAL, NOMINAL, NOMINAL
    estimator = SynchronizationEstimator(parameters, sim.dt)
    for _ in range(3000):
        sim.step()
        status = estimator.update(sim.sample())
    assert status.state == "desired" and status.slip_count == 0
    assert status.phase_lag == pytest.approx(an.phase_lag(status.m_sync_max, 0.5), abs=0.03)
    assert status.margin == pytest.approx(status.m_sync_max - 0.5)
    assert status.m_sync_max == pytest.approx(0.78, abs=0.01)


def test_synchronization_plane_below_c_cases_d_e():
    """Fig. 9: D and E carry more than B and A (general motion; the plane model cannot tell them apart)."""
    for lowered, plain in (("fig9_d", "fig9_b"), ("fig9_e", "fig9_a")):
        low = _run(SynchronizationEstimator(load_preset(lowered), DT), 1.0, lambda t: math.pi)[-1]
        flat = _run(SynchronizationEstimator(load_preset(plain), DT), 1.0, lambda t: math.pi)[-1]
        assert low.m_sync_max > 1.5 * flat.m_sync_max


def _slips_and_relocks(**options):
    """Locked, a slow slip through the other band, locked again, then a run of fast slips: every state but one."""
    def alpha(t):
        return math.pi + 2 * math.pi * min(1.0, max(t - 1.5, 0.0) / 2.0) + (math.pi * (t - 5.0) if t > 5.0 else 0.0)
    estimator = SynchronizationEstimator(load_preset("fig9_a"), 2e-3, **options)
    return [dataclasses.astuple(s) for s in _run(estimator, 8.0, alpha, dt=2e-3, noise=0.02, delta_m=0.3)[::7]]


def test_the_compiled_state_machine_computes_what_its_python_source_says():
    """The same estimator source run as plain Python (NUMBA_DISABLE_JIT=1) gives the compiled statuses bit for bit."""
    code = (f"import json, sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); "
            "from test_estimator import _slips_and_relocks; print(json.dumps(_slips_and_relocks()))")
    done = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, NUMBA_DISABLE_JIT="1"),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    compiled = json.loads(json.dumps(_slips_and_relocks()))
    assert {s[1] for s in compiled} == {"starting", "desired", "unsynchronized"} and compiled[-1][5] >= 2
    assert json.loads(done.stdout) == compiled


def test_while_the_state_machine_compiles_in_the_background_its_interpreted_source_gives_the_same_statuses():
    """A compiler (the twin's precompile.background()): until its thread is done, update runs the interpreted
    source (jit.interpreted), with the compiled statuses bit for bit; then the compiled state machine."""
    release = threading.Event()
    compiler = jit.Background(release.wait, "held compiler")
    interpreted = _slips_and_relocks(compiler=compiler)
    assert not compiler.done.is_set()          # it ran interpreted throughout
    release.set()
    assert compiler.done.wait(10.0) and compiler.pick(estimator_module.digest) is estimator_module.digest
    assert interpreted == _slips_and_relocks()


def test_a_failed_background_compile_is_raised_at_the_next_call():
    compiler = jit.Background(lambda: 1 / 0, "failing compiler")
    assert compiler.done.wait(10.0)
    with pytest.raises(RuntimeError, match="compiling the model failed: ZeroDivisionError"):
        compiler.pick(estimator_module.digest)


def test_the_compiled_lookups_read_the_tables_as_the_status_does():
    """The state machine's predicted state (compiled) is the status' predicted_state at every speed and preset."""
    from vibsync_ros.model.estimator import predicted_at
    from vibsync_ros.model.parameters import preset_names

    for name in preset_names():
        estimator = SynchronizationEstimator(load_preset(name), DT)
        speeds = np.concatenate([np.linspace(0.0, 1.05 * estimator.parameters.omega_max, 2001),
                                 np.asarray(estimator.tables.transitions)])
        compiled = [STATES[predicted_at(estimator.packed_tables, w)] for w in speeds]
        assert compiled == [estimator._predicted(w) for w in speeds], name


def test_motion_where_the_state_is_no_clean_lock():
    """Issue 18 §3: after a minute at a held speed no run is still starting, and the status says what the rotors
    do: row 5b undesired at 96 rad/s (its orbit's load holds the speed ~2 rad/s below the free speed) is captured;
    desired at 120 rad/s held; alpha swinging 0.4 rad about 0 without slipping oscillating; alpha turning slipping."""
    parameters = load_preset("table1_5b_7c")
    estimator = SynchronizationEstimator(parameters, DT)
    swinging_speed = _run(estimator, 60.0, lambda t: 0.0, omega_of_t=lambda t: 96.0 + 3.0 * math.sin(6.0 * t))[-1]
    assert swinging_speed.state == "undesired" and swinging_speed.motion == "captured"
    estimator.reset()
    assert _run(estimator, 20.0, lambda t: math.pi, omega_of_t=lambda t: 120.0)[-1].motion == "held"
    estimator.reset()
    oscillating = _run(estimator, 30.0, lambda t: 0.4 * math.sin(3.0 * t), omega_of_t=lambda t: 90.0)[-1]
    assert oscillating.slip_count == 0 and oscillating.motion == "oscillating"
    assert oscillating.alpha_swing == pytest.approx(0.4, abs=0.05)
    estimator.reset()
    slipping = _run(estimator, 30.0, lambda t: 2.0 * t, omega_of_t=lambda t: 120.0)[-1]
    assert slipping.state == "unsynchronized" and slipping.motion == "slipping"
    assert set(MOTIONS) == {"starting", "held", "captured", "oscillating", "slipping"}


def test_digest_gives_the_status_update_gives_when_asked_later_even_across_new_tables(case_a):
    """The twin digests every sample and asks for the status only now and then (estimator.digest, last_status):
    the same statuses as update at every sample, also when new tables arrive between a digest and the question
    (the status is that of the tables the sample was digested with), and before any sample."""
    parameters = case_a
    tables = [estimator_module.analysis_tables(parameters), estimator_module.analysis_tables(load_preset("fig9_d"))]
    updated = SynchronizationEstimator(parameters, DT, tables=tables[0])
    digested = SynchronizationEstimator(parameters, DT, tables=tables[0])
    assert digested.current_status(_sample(0.0, 0.0, math.pi, 0.0, 0.0)) == updated.update(
        _sample(0.0, 0.0, math.nan, 0.0, 0.0))                          # rejected before any: the empty status
    updated.reset()
    phi1, asked, switched = 0.0, 0, False
    for k in range(6000):
        t, phi1 = k * DT, phi1 + NOMINAL * DT
        sample = _sample(t, phi1, phi1 + math.pi + 0.3 * math.sin(t), NOMINAL, NOMINAL)
        expected = updated.update(sample)
        digested.digest(sample)
        assert digested.state == expected.state
        if k == 3000:                                                  # new tables before the status is asked
            updated.set_tables(tables[1])
            digested.set_tables(tables[1])
            switched = True
        if k % 97 == 0 or k == 3000:
            assert digested.last_status == expected, k
            asked += 1
    assert switched and asked > 60 and digested.last_status == updated.last_status
