"""The compiled fast path (fast.py, closed_form.py) against the readable reference path.

Same equations: the derivative agrees to rounding at random states, one RK4 step agrees,
and a Fig. 4 run (Table 1 row "4", dM = 0.5 N m) gives the same phase difference alpha.
closed_form.py must be what tools/derive_eom.py generates from tools/lagrangian.py.
"""
import os
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from vibsync_ros.model import closed_form, fast, jit
from vibsync_ros.model import equations as eq
from vibsync_ros.model.integrator import derivative, rk4_step
from vibsync_ros.model.parameters import load_preset
from vibsync_ros.model.simulation import ConveyorSimulation, InputError, SimulationState, wrap_angle

ROOT = Path(__file__).resolve().parents[1]


def _presets():
    """Rows with and without the offset plane, distinct rotor inertias, a load and bearing loss, faults."""
    offset = load_preset("fig9_d").replace("conveyor", J_w=0.013, J_xy=0.007, damping_ratio_theta=0.05)
    faults = dict(motor_supply=(True, False), bearing_loss=(0.01, 0.0), unbalance_factor=(1.2, 0.85),
                  rated_torque_factor=(0.95, 1.0), rated_slip_factor=(1.0, 1.1))
    return [load_preset("table1_4"), offset.replace("motor", friction=0.02), offset.replace("faults", **faults)]


def _random_state(rng):
    y = np.empty(16)
    y[:6] = rng.normal(scale=0.01, size=6)
    y[3:6] *= rng.choice([1.0, 30.0])  # body rotations of mrad and of tenths of a radian
    y[6:8] = rng.uniform(-300.0, 300.0, 2)
    y[8:14] = rng.normal(scale=0.5, size=6)
    y[14:] = rng.uniform(-20.0, 190.0, 2)
    return y


@pytest.mark.parametrize("parameters", _presets(), ids=["table1_4", "fig9_d_modified", "fig9_d_faults"])
def test_derivative_matches_the_reference_at_random_states(parameters):
    p = eq.pack(parameters)
    rng = np.random.default_rng(11)
    out = np.empty(16)
    for omega_s in (0.0, 90.0, p[eq.P_OMEGA_BASE], 185.0):  # below, at and above base speed (field weakening)
        for _ in range(20):
            y, loads = _random_state(rng), rng.normal(scale=0.5, size=2)
            fast.derivative_into(y, omega_s, loads, p, out)
            reference = derivative(y, omega_s, loads, p)
            np.testing.assert_allclose(out, reference, rtol=1e-10, atol=1e-10 * np.abs(reference).max())


def test_one_step_matches_the_reference_step_with_a_ramp():
    """Setpoint above and below omega_s: the inverter ramp inside the step is the reference's."""
    p = eq.pack(_presets()[1])
    rng = np.random.default_rng(5)
    work = fast.new_work()
    for omega_s, setpoint in ((100.0, 157.08), (150.0, 20.0), (157.0, 157.01)):
        y, loads = _random_state(rng), np.array([0.25, -0.25])
        expected, expected_omega = rk4_step(y, omega_s, setpoint, loads, p, 1e-3)
        y_fast = y.copy()
        omega_fast, finite = fast.rk4_steps(y_fast, omega_s, setpoint, loads, p, 1e-3, 1, work)
        assert finite and omega_fast == expected_omega
        np.testing.assert_allclose(y_fast, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())


def _fig4_alpha(path, duration, interval=0.01):
    """alpha every ``interval`` of a Fig. 4 run from rest (setpoint 157.08 rad/s, dM = 0.5 N m)."""
    sim = ConveyorSimulation(load_preset("table1_4"), path=path)
    sim.set_loads(0.5)
    steps = round(interval / sim.dt)
    alphas = []
    for _ in range(round(duration / interval)):
        sim.step(steps)
        alphas.append(sim.sample().alpha)
    return np.array(alphas), sim


def test_fig4_run_gives_the_reference_alpha():
    fast_alpha, fast_sim = _fig4_alpha("fast", 2.0)
    reference_alpha, reference_sim = _fig4_alpha("reference", 2.0)
    difference = np.array([wrap_angle(a) for a in fast_alpha - reference_alpha])
    assert np.abs(difference).max() < 1e-4
    assert fast_sim.omega_s == reference_sim.omega_s > 60.0  # ramping up at 31.4 rad/s^2
    np.testing.assert_allclose(fast_sim.y, reference_sim.y, rtol=1e-8, atol=1e-10)


def test_inputs_and_parameters_changed_between_steps_reach_the_fast_path():
    sims = [ConveyorSimulation(load_preset("table1_5b_7c"), path=path) for path in ("fast", "reference")]
    stiffer = load_preset("table1_5b_7c").replace("conveyor", k_y=9.0e4, damping_ratio_y=0.04)
    faulty = stiffer.replace("faults", motor_supply=(False, True), unbalance_factor=(0.9, 1.1),
                             bearing_loss=(0.0, 0.003))
    commands = [lambda s: s.set_speed_setpoint(120.0), lambda s: s.set_loads(0.4, 0.1),
                lambda s: s.set_rotor_loads(0.3, -0.05), lambda s: s.set_parameters(stiffer),
                lambda s: s.set_parameters(faulty)]
    for command in commands:
        for sim in sims:
            command(sim)
            sim.step(150)
    fast_sim, reference_sim = sims
    assert fast_sim.t == reference_sim.t and fast_sim.omega_s == reference_sim.omega_s
    np.testing.assert_allclose(fast_sim.y, reference_sim.y, rtol=1e-9, atol=1e-12)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning",
                            "ignore:invalid value encountered:RuntimeWarning")
@pytest.mark.parametrize("path", ["fast", "reference"])
def test_divergence_raises_and_keeps_the_state(path):
    """dt far beyond RK4's stability limit for a 1e10 N/m suspension: both paths refuse the steps."""
    sim = ConveyorSimulation(load_preset("table1_4").replace("conveyor", k_x=1e10), dt=1e-2, path=path)
    sim.y[0] = 1e-3
    before, t_before = sim.y.copy(), sim.t
    with pytest.raises(FloatingPointError, match="diverged"):
        sim.step(400)
    np.testing.assert_array_equal(sim.y, before)
    assert sim.t == t_before


def _run_on(sim):
    """Steps after a snapshot: a setpoint and a load that stops rotor 2 (the held-rotor step), then samples."""
    sim.set_speed_setpoint(40.0)
    sim.set_rotor_loads(0.05, 3.0)
    sim.step(700)
    sample = sim.sample()
    return sim.t, sim.omega_s, sim.y.copy(), sample.point_acceleration, sample.m_el


@pytest.mark.parametrize("path", ["fast", "reference"])
def test_a_restored_state_repeats_the_run_after_it_bit_for_bit(path):
    """run, snapshot, run on, restore, run on again: the same numbers, to the last bit (the reset a twin does)."""
    sim = ConveyorSimulation(load_preset("table1_5b_7c"), path=path)
    sim.set_speed_setpoint(120.0)
    sim.set_loads(0.3, 0.1)
    sim.step(400)
    snapshot = sim.state()
    first = _run_on(sim)
    assert np.all(first[2][eq.N_DOF + 6:] != snapshot.y[eq.N_DOF + 6:])  # the snapshot is a copy, not a view
    sim.set_state(snapshot)
    assert (sim.t, sim.omega_s, sim.setpoint) == (snapshot.t, snapshot.omega_s, snapshot.setpoint)
    np.testing.assert_array_equal(sim.rotor_loads, snapshot.rotor_loads)
    again = _run_on(sim)
    assert first[:2] == again[:2]
    for before, after in zip(first[2:], again[2:]):
        np.testing.assert_array_equal(before, after)
    assert first[2][eq.N_DOF + 7] == 0.0  # rotor 2 held by its load: the general step ran


@pytest.mark.parametrize(("change", "message"), [
    (dict(y=np.zeros(15)), r"state y: expected 16 finite numbers .*, got shape \(15,\)"),
    (dict(y=np.full(16, np.nan)), r"state y: expected 16 finite numbers .*, got y\[0\] = nan"),
    (dict(t=float("inf")), r"state t = inf s is out of range"),
    (dict(omega_s=-1.0), r"state omega_s = -1.0 rad/s is out of range: allowed \[0, 188.496\] rad/s"),
    (dict(setpoint=1e3), r"speed_setpoint = 1000.0 rad/s is out of range"),
    (dict(rotor_loads=(0.0, 2e3)), r"m_load2 = 2000.0 N m is out of range"),
    (dict(rotor_loads=(0.0,)), r"state rotor_loads = .*expected 2 values"),
])
def test_a_bad_state_is_refused_naming_the_field_and_the_state_is_kept(change, message):
    sim = ConveyorSimulation(load_preset("table1_5b_7c"))
    sim.set_speed_setpoint(100.0)
    sim.step(50)
    kept = sim.state()
    fields = dict(t=kept.t, y=kept.y, omega_s=kept.omega_s, setpoint=kept.setpoint, rotor_loads=kept.rotor_loads)
    with pytest.raises(InputError, match=message):
        sim.set_state(SimulationState(**(fields | change)))
    assert (sim.t, sim.omega_s, sim.setpoint) == (kept.t, kept.omega_s, kept.setpoint)
    np.testing.assert_array_equal(sim.y, kept.y)
    np.testing.assert_array_equal(sim.rotor_loads, kept.rotor_loads)


@pytest.mark.parametrize("loads", [(0.05, 3.0), (0.3, -0.2)], ids=["rotor 2 held", "sliding"])
def test_the_interpreted_fast_path_is_the_compiled_one_to_rounding(loads):
    """jit.interpreted (what the twin steps while numba compiles) runs fast.py's statements around the compiled
    closed form: the same state and outputs to rounding (the closed form's fastmath code, linked into the compiled
    step, may round differently there: 1e-16 m was seen), a held rotor included."""
    p, loads = eq.pack(load_preset("table1_5b_7c")), np.array(loads)
    interpreted = [jit.interpreted(f, compiled=(fast._state_derivative,)) for f in (fast.rk4_steps, fast.outputs_into)]
    assert interpreted[0] is not fast.rk4_steps
    runs = []
    for steps, outputs in ((fast.rk4_steps, fast.outputs_into), interpreted):
        y, out = np.zeros(16), np.empty(fast.OUTPUT_SIZE)
        y[14:] = 30.0
        omega_s, finite = steps(y, 30.0, 40.0, loads, p, 1e-3, 700, fast.new_work())
        finite_out = outputs(y, omega_s, loads, p, np.array([0.1, 0.2, 0.3]), np.array([0.0, 0.0, -9.8]), out)
        runs.append((y, out, omega_s, finite, finite_out))
    (y, out, *flags), (y_interpreted, out_interpreted, *flags_interpreted) = runs
    assert flags == flags_interpreted and all(flags[1:])
    np.testing.assert_allclose(y_interpreted, y, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(out_interpreted, out, rtol=1e-12, atol=1e-12)
    assert (y[15] == 0.0) == (loads[1] == 3.0)                            # held, or running on


def test_a_simulation_given_a_compiler_steps_interpreted_until_it_is_done_then_compiled():
    """compiler (the twin's precompile.background()): the same run to rounding while the compiler thread works,
    and the compiled functions once it is done."""
    release = threading.Event()
    compiler = jit.Background(release.wait, "held compiler", compiled=(fast._state_derivative,))
    sims = [ConveyorSimulation(load_preset("table1_5b_7c"), compiler=given) for given in (compiler, None)]
    imu = []
    for sim in sims:
        sim.set_speed_setpoint(120.0)
        sim.set_loads(0.3, 0.1)
        sim.step(300)
        imu.append(sim.step_sampled(50, 3, 10))     # the twin steps through its IMU (imu.py)
    assert sims[0]._fast(fast.rk4_steps) is not fast.rk4_steps and not sims[0].compiled
    np.testing.assert_allclose(imu[0], imu[1], rtol=1e-9, atol=1e-12)
    release.set()
    assert compiler.done.wait(10.0) and sims[0]._fast(fast.rk4_steps) is fast.rk4_steps and sims[0].compiled
    for sim in sims:
        sim.step(300)
    samples = [sim.sample() for sim in sims]
    np.testing.assert_allclose(sims[0].y, sims[1].y, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(samples[0].point_acceleration, samples[1].point_acceleration, rtol=1e-9, atol=1e-12)


def test_unknown_path_names_the_choices():
    with pytest.raises(InputError, match="path = 'turbo'.*fast, reference"):
        ConveyorSimulation(load_preset("table1_4"), path="turbo")


@pytest.mark.parametrize("replaced", ["derivative", "rk4_step"])
def test_stale_compiled_code_is_detected(monkeypatch, replaced):
    """check_against_reference fails when the compiled derivative or step is not the reference's."""
    p = eq.pack(load_preset("table1_4"))
    fast.check_against_reference(p)
    other = eq.pack(load_preset("table1_4").replace("conveyor", k_x=2.0e5))
    fakes = {"derivative": lambda y, omega_s, loads, _: derivative(y, omega_s, loads, other),
             "rk4_step": lambda y, omega_s, setpoint, loads, _, dt: rk4_step(y, omega_s, setpoint, loads, other, dt)}
    monkeypatch.setattr(fast, replaced, fakes[replaced])
    with pytest.raises(RuntimeError, match="disagrees"):
        fast.check_against_reference(p)


def test_closed_form_runs_as_plain_python():
    """The generated module is the compiled code's source: uncompiled it gives the same derivative."""
    p = eq.pack(_presets()[1])
    p[eq.P_BREAKDOWN_TORQUE] = 0.0  # no motor torque: the rotor torques are the loads alone
    y, out = _random_state(np.random.default_rng(3)), np.empty(16)
    closed_form.state_derivative(y, 0.4, -0.3, p, out)
    expected = derivative(y, 100.0, np.array([-0.4, 0.3]), p)
    np.testing.assert_allclose(out, expected, rtol=1e-10, atol=1e-10 * np.abs(expected).max())


@pytest.mark.slow
def test_generated_closed_form_is_up_to_date():
    pytest.importorskip("sympy")
    sys.path.insert(0, str(ROOT / "tools"))
    import derive_eom

    assert derive_eom.TARGET.read_text() == derive_eom.generate(), "run tools/derive_eom.py"


def test_sample_is_the_same_on_both_paths():
    """sample() takes its accelerations from the simulation's own path: the outputs agree to rounding."""
    sims = [ConveyorSimulation(load_preset("fig9_d"), point_p=(0.1, 0.4, -0.05), path=path)
            for path in ("fast", "reference")]
    for sim in sims:
        sim.set_loads(0.3)
        sim.step(2500)
    fast_sample, reference_sample = (sim.sample() for sim in sims)
    for name in ("body_acceleration", "point_position", "point_acceleration", "point_velocity", "m_el",
                 "imu_specific_force", "imu_angular_velocity", "imu_orientation"):
        expected = getattr(reference_sample, name)
        np.testing.assert_allclose(getattr(fast_sample, name), expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())


_CALLER = """
import sys
from pathlib import Path
if sys.argv[1] == "stamped":
    from vibsync_ros.model.jit import drop_stale_cache
    drop_stale_cache(Path(__file__).parent)
import numba
from callee import g

@numba.njit(cache=True)
def f():
    return g()

print(f())
"""


def test_a_cached_function_follows_a_change_in_a_function_it_calls(tmp_path):
    """numba's cache checks a function's own source file only: after the function it calls changed in another
    file, the cached caller still returns the old value. jit.drop_stale_cache (called by jit at import for the
    model's folder) removes the cache where any source of the folder changed."""
    import subprocess

    (tmp_path / "caller.py").write_text(_CALLER)

    def run(callee_value: int, mode: str) -> str:
        (tmp_path / "callee.py").write_text(f"import numba\n\n@numba.njit(cache=True)\ndef g():\n"
                                            f"    return {callee_value}\n")
        result = subprocess.run([sys.executable, str(tmp_path / "caller.py"), mode], capture_output=True, text=True,
                                cwd=tmp_path, timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT)})
        assert result.returncode == 0, result.stderr
        return result.stdout.strip()

    assert run(1, "plain") == "1"
    assert run(2, "plain") == "1"          # numba alone (0.68): f's cache does not see that g changed
    assert run(3, "stamped") == "3"        # first stamp: the cache of unknown sources is dropped
    assert run(4, "stamped") == "4"
    (tmp_path / "__pycache__" / jit.SOURCES_STAMP).write_bytes(b"\xff\xfe")   # a stamp that is not text
    assert run(5, "stamped") == "5"
    assert len((tmp_path / "__pycache__" / jit.SOURCES_STAMP).read_text()) == 64
