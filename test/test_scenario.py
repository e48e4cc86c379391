"""Scenario format (vibsync_ros/scenario.py): shipped scenarios, programs, initial state, validation."""
import math

import numpy as np
import pytest
import yaml

from vibsync_ros.model.equations import N_DOF, PHI1, PHI2
from vibsync_ros.model.parameters import FaultParameters, ParameterError, load_preset
from vibsync_ros.scenario import InitialState, ScenarioError, load_scenario, parse_scenario, scenario_names

MINIMAL = {"preset": "table1_5b_7c", "duration": 10.0}


def scenario(**changes):
    return parse_scenario({**MINIMAL, **changes}, name="test")


def test_the_paper_scenarios_are_shipped_and_load():
    expected = {"fig4", "fig7", "fig8", "fig9_a", "fig9_b", "fig9_c", "fig9_d", "fig9_e"}
    assert expected <= set(scenario_names())
    for name in expected:
        loaded = load_scenario(name)
        assert loaded.name == name
        assert loaded.duration > 0


def test_fig9_load_staircase_follows_eq_4_5():
    """Fig. 9: 0.1 N m at t = 30 s, +0.1 N m every 10 s; case A loses synchronism at 0.6 N m (80-90 s)."""
    fig9 = load_scenario("fig9_a")
    assert fig9.loads_at(29.99) == (0.0, 0.0)
    assert fig9.loads_at(30.0)[0] == pytest.approx(0.1)
    assert fig9.loads_at(85.0)[0] == pytest.approx(0.6)
    assert fig9.loads_at(145.0)[0] == pytest.approx(1.2)
    assert fig9.setpoint_at(100.0) == pytest.approx(2 * math.pi * 50 / 2)  # 50 Hz, p = 2
    assert fig9.duration >= 140


def test_fig9_cases_use_their_presets():
    for case in "abcde":
        assert load_scenario(f"fig9_{case}").parameters == load_preset(f"fig9_{case}")


def test_fig8_is_fig7_with_damping_006_on_every_coordinate():
    fig7, fig8 = load_scenario("fig7"), load_scenario("fig8")
    ratios = [name for name in vars(fig8.parameters.conveyor) if name.startswith("damping_ratio_")]
    assert len(ratios) == 6
    for name in ratios:
        assert getattr(fig7.parameters.conveyor, name) == pytest.approx(0.01)
        assert getattr(fig8.parameters.conveyor, name) == pytest.approx(0.06)
    for t in (0.0, 20.0, 50.0, 80.0):
        assert fig7.setpoint_at(t) == fig8.setpoint_at(t)


def test_fig7_ramps_down_slowly_from_50_hz_to_80_rad_s():
    fig7 = load_scenario("fig7")
    assert fig7.setpoint_at(1.0) == pytest.approx(157.08, abs=0.01)
    assert fig7.setpoint_at(fig7.duration) == pytest.approx(80.0)
    rates = np.diff([fig7.setpoint_at(t) for t in np.arange(0.0, fig7.duration, 1.0)])
    assert -1.0 <= rates.min() < -0.3    # quasi-static: about 0.5 rad/s^2
    assert 0.0 < fig7.loads_at(50.0)[0] <= 0.05   # the small motor asymmetry, eq 4.5


def test_step_and_ramp_programs():
    s = scenario(setpoint=[{"type": "step", "t": 1.0, "omega_s": 100.0},
                           {"type": "ramp", "t0": 2.0, "t1": 4.0, "omega_s": 50.0},
                           {"type": "step", "t": 6.0, "frequency_hz": 10.0}])
    assert s.setpoint_at(0.5) == pytest.approx(157.08)        # the preset's inverter.omega_setpoint
    assert s.setpoint_at(1.5) == 100.0
    assert s.setpoint_at(3.0) == pytest.approx(75.0)          # halfway down the ramp
    assert s.setpoint_at(5.0) == 50.0
    assert s.setpoint_at(7.0) == pytest.approx(2 * math.pi * 10 / 2)


def test_frequency_uses_the_pole_pairs_of_the_parameters():
    s = scenario(overrides={"motor": {"pole_pairs": 1}}, setpoint=[{"type": "step", "t": 0.0, "frequency_hz": 50}])
    assert s.setpoint_at(1.0) == pytest.approx(2 * math.pi * 50)


def test_staircase_with_count_holds_its_last_level_and_loads_ramp():
    s = scenario(loads={"delta_m_load": [{"type": "staircase", "t": 1.0, "value": 0.2, "increment": 0.1,
                                          "period": 2.0, "count": 3},
                                         {"type": "ramp", "t0": 8.0, "t1": 10.0, "value": 0.0}],
                        "m_load_common": [{"type": "step", "t": 0.0, "value": 0.05}]})
    assert [s.loads_at(t)[0] for t in (0.5, 1.0, 3.0, 5.0, 7.9)] == pytest.approx([0.0, 0.2, 0.3, 0.4, 0.4])
    assert s.loads_at(9.0) == pytest.approx((0.2, 0.05))


def test_fault_program_steps_both_rotors_or_one_and_keeps_what_a_step_does_not_set():
    """Issue 14: a faults program of steps at times (parameters.FaultParameters), from the parameter set's faults."""
    s = scenario(overrides={"faults": {"unbalance_factor": [1.0, 1.1]}},
                 faults=[{"t": 20.0, "motor_supply": [True, False]},
                         {"t": 30.0, "rotor": 2, "bearing_loss": 0.01},
                         {"t": 30.0, "rotor": 1, "rated_slip_factor": 1.05},
                         {"t": 40.0, "motor_supply": [True, True], "bearing_loss": [0.0, 0.0]}])
    assert s.faults.at(19.999).active() == ("unbalance_factor[2] = 1.1 1",)
    assert s.parameters_at(10.0) is s.parameters
    assert s.faults.at(20.0).motor_supply == (True, False) == s.parameters_at(25.0).faults.motor_supply
    during = s.faults.at(35.0)
    assert during.bearing_loss == (0.0, 0.01) and during.rated_slip_factor == (1.05, 1.0)
    assert during.motor_supply == (True, False) and during.unbalance_factor == (1.0, 1.1)
    after = s.parameters_at(50.0)
    assert after.faults.active() == ("unbalance_factor[2] = 1.1 1", "rated_slip_factor[1] = 1.05 1")
    assert after.conveyor == s.parameters.conveyor and after.motor == s.parameters.motor
    assert scenario().faults.at(5.0) == FaultParameters()                     # healthy without a program


def test_the_motor_trip_scenarios_trip_motor_2_from_20_to_40_s_at_50_hz():
    for name in ("motor_trip", "motor_trip_overload"):
        trip = load_scenario(name)
        assert trip.parameters == load_preset("table1_5b_7c")
        assert trip.setpoint_at(1.0) == pytest.approx(157.08, abs=0.01) and trip.duration >= 55.0
        assert trip.faults.at(19.99).active() == ()
        assert trip.faults.at(20.0).motor_supply == (True, False) == trip.faults.at(39.99).motor_supply
        assert trip.faults.at(40.0).active() == ()
    assert load_scenario("motor_trip").faults.at(30.0).active() == ("motor_supply[2] = false",)
    assert load_scenario("motor_trip_overload").faults.at(30.0).bearing_loss[1] > 0.01


def test_defaults_dt_decimation_and_rest():
    s = scenario()
    assert s.dt == 1e-3 and s.decimation >= 1
    assert s.initial == InitialState()
    assert s.loads_at(5.0) == (0.0, 0.0)


def test_create_simulation_applies_the_initial_state_and_inputs():
    s = scenario(initial={"phi1": 0.5, "phi2": 2.0, "omega1": 150.0, "omega2": 151.0, "omega_s": 157.0},
                 loads={"delta_m_load": [{"type": "step", "t": 0.0, "value": 0.4}]},
                 setpoint=[{"type": "step", "t": 0.0, "omega_s": 120.0}])
    simulation = s.create_simulation()
    assert simulation.y[PHI1] == 0.5 and simulation.y[PHI2] == 2.0
    assert simulation.y[N_DOF + PHI1] == 150.0 and simulation.y[N_DOF + PHI2] == 151.0
    assert simulation.omega_s == 157.0 and simulation.setpoint == 120.0
    assert simulation.sample().delta_m_load == pytest.approx(0.4)
    assert np.all(simulation.y[:6] == 0) and np.all(simulation.y[N_DOF:N_DOF + 6] == 0)


def test_preset_argument_replaces_the_scenario_preset_and_keeps_overrides():
    s = load_scenario("fig8", preset="table1_4")
    assert s.parameters.conveyor.k_x == load_preset("table1_4").conveyor.k_x
    assert s.parameters.conveyor.damping_ratio_y == pytest.approx(0.06)


def test_scenario_file_with_a_relative_parameter_file(tmp_path):
    (tmp_path / "my_params.yaml").write_text("inherits: table1_4\nconveyor: {eta10: -0.05}\n")
    (tmp_path / "run.yaml").write_text("parameter_file: my_params.yaml\nduration: 2.5\n")
    s = load_scenario(tmp_path / "run.yaml")
    assert s.name == "run" and s.duration == 2.5
    assert s.parameters.conveyor.eta10 == -0.05


def test_replace_validates():
    s = scenario()
    assert s.replace(duration=3.0, dt=None).duration == 3.0
    with pytest.raises(ScenarioError, match=r"dt = 0.5 is out of range: allowed \[1e-06, 0.01\] s"):
        s.replace(dt=0.5)


@pytest.mark.parametrize("changes, message", [
    ({"durration": 5}, r"unknown key\(s\) durration"),
    ({"duration": "long"}, r"duration = 'long': expected a number in \(0, 1e\+06\] s"),
    ({"duration": math.nan}, r"duration = nan is out of range"),
    ({"duration": -1.0}, r"duration = -1.0 is out of range: allowed \(0, 1e\+06\] s"),
    ({"dt": math.inf}, r"dt = inf is out of range: allowed \[1e-06, 0.01\] s"),
    ({"decimation": 2.5}, r"decimation = 2.5: expected an integer"),
    ({"decimation": True}, r"decimation = True: expected an integer"),
    ({"setpoint": [{"type": "step", "t": 0, "omega_s": 1000}]},
     r"setpoint\[0\].omega_s = 1000 is out of range: allowed \[0, 188.496\] rad/s"),
    ({"setpoint": [{"type": "step", "t": 0, "frequency_hz": 70}]},
     r"setpoint\[0\].frequency_hz = 70 is out of range: allowed \[0, 60\] Hz"),
    ({"setpoint": [{"type": "step", "t": 0, "omega_s": 10, "frequency_hz": 10}]},
     r"setpoint\[0\]: give exactly one of"),
    ({"setpoint": [{"type": "step", "t": 0}]}, r"setpoint\[0\]: give exactly one of"),
    ({"setpoint": [{"type": "step", "t": 0, "omega_s": 10}, {"type": "ramp", "t0": 5, "t1": 9, "omega_s": 20},
                   {"type": "step", "t": 7, "omega_s": 30}]},
     r"setpoint\[2\].t = 7 s is out of range: segments must be in time order, allowed \[9, 1e\+06\] s"),
    ({"setpoint": [{"type": "ramp", "t0": 5, "t1": 5, "omega_s": 20}]},
     r"setpoint\[0\].t1 = 5 is out of range: allowed \(5, 1e\+06\] s"),
    ({"setpoint": [{"type": "staircase", "t": 0, "omega_s": 1, "increment": 1, "period": 1}]},
     r"setpoint\[0\].type = 'staircase': expected one of step, ramp"),
    ({"setpoint": [{"type": "step", "time": 0, "omega_s": 1}]}, r"unknown key\(s\) setpoint\[0\].time"),
    ({"setpoint": {"type": "step"}}, r"setpoint: expected a list of segments"),
    ({"loads": {"delta_m_load": [{"type": "step", "t": 0}]}}, r"missing key loads.delta_m_load\[0\].value"),
    ({"loads": {"delta_m_load": [{"type": "step", "t": 0, "value": 2000}]}},
     r"loads.delta_m_load\[0\].value = 2000 is out of range: allowed \[-1000, 1000\] N m"),
    ({"loads": {"delta_m_load": [{"type": "staircase", "t": 0, "value": 0.1, "increment": 0.1}]}},
     r"missing key\(s\) loads.delta_m_load\[0\].period"),
    ({"loads": {"delta_m_load": [{"type": "staircase", "t": 0, "value": 0.1, "increment": 0.1, "period": 0}]}},
     r"loads.delta_m_load\[0\].period = 0 is out of range: allowed \(0, 1e\+06\] s"),
    ({"loads": {"delta_m_load": [{"type": "staircase", "t": 0, "value": 0.1, "increment": 0.1, "period": 1},
                                 {"type": "step", "t": 20, "value": 0}]}},
     r"loads.delta_m_load\[1\]: a staircase without 'count' must be the last segment"),
    ({"loads": {"delta_m_load": [{"type": "staircase", "t": 0, "value": 0, "increment": 200, "period": 1}]}},
     r"loads.delta_m_load\[0\]: the staircase reaches 2000 N m at t = 10 s, out of range"),
    ({"loads": {"dM": []}}, r"unknown key\(s\) loads.dM; allowed: delta_m_load, m_load_common"),
    ({"initial": {"alpha": 1.0}}, r"unknown key\(s\) initial.alpha"),
    ({"initial": {"omega_s": 500.0}}, r"initial.omega_s = 500.0 is out of range: allowed \[0, 188.496\] rad/s"),
    ({"initial": {"omega1": -1.0}}, r"initial.omega1 = -1.0 is out of range: allowed \[0, 10000\] rad/s"),
    ({"point_p": [0, 0]}, r"point_p = \[0, 0\]: expected a list of 3 numbers"),
    ({"overrides": {"conveyor": {"damping_ratio_x": 3.0}}},
     r"conveyor.damping_ratio_x = 3.0 is out of range: allowed \[0, 2\] 1"),
    ({"overrides": {"conveyor": {"damping": 0.1}}}, r"unknown parameter\(s\) conveyor.damping"),
    ({"overrides": {"drive": {"x": 1}}}, r"overrides.drive: expected one of the sections"),
    ({"faults": {"t": 1.0}}, r"faults: expected a list of steps \{t, \[rotor\], motor_supply, bearing_loss"),
    ({"faults": [{"t": 1.0}]}, r"faults\[0\]: give at least one of motor_supply, bearing_loss, unbalance_factor"),
    ({"faults": [{"t": 1.0, "friction": [0.0, 0.1]}]},
     r"unknown key\(s\) faults\[0\].friction; allowed: t, rotor, motor_supply, bearing_loss"),
    ({"faults": [{"t": 0.0, "motor_supply": [True, False]}]},
     r"faults\[0\].t = 0: a fault step comes after the start, allowed \(0, 1e\+06\] s; give faults present from "
     r"the start as overrides.faults"),
    ({"faults": [{"t": 5.0, "motor_supply": [True, False]}, {"t": 4.0, "motor_supply": [True, True]}]},
     r"faults\[1\].t = 4 s is out of range: steps must be in time order, allowed \[5, 1e\+06\] s"),
    ({"faults": [{"t": 1.0, "bearing_loss": [0.0, 20.0]}]},
     r"faults\[0\]: faults.bearing_loss\[2\] = 20.0 is out of range: allowed \[0, 10\] N m s/rad"),
    ({"faults": [{"t": 1.0, "rotor": 1, "unbalance_factor": 0.0}]},
     r"faults\[0\]: faults.unbalance_factor\[1\] = 0.0 is out of range: allowed \(0, 5\] 1"),
    ({"faults": [{"t": 1.0, "rotor": 2, "rated_torque_factor": math.nan}]},
     r"faults\[0\]: faults.rated_torque_factor\[2\] = nan is out of range: allowed \[0.1, 10\] 1"),
    ({"faults": [{"t": 1.0, "motor_supply": [1, 0]}]},
     r"faults\[0\]: faults.motor_supply\[1\] = 1: expected true or false"),
    ({"faults": [{"t": 1.0, "motor_supply": [True]}]},
     r"faults\[0\]: faults.motor_supply = \[True\]: expected 2 values \(rotor 1, rotor 2\), each true or false"),
    ({"faults": [{"t": 1.0, "rotor": 3, "bearing_loss": 0.1}]}, r"faults\[0\].rotor = 3: expected 1 or 2"),
    ({"faults": [{"t": -1.0, "rotor": 1, "bearing_loss": 0.1}]},
     r"faults\[0\].t = -1.0 is out of range: allowed \(0, 1e\+06\] s"),
    ({"preset": "no_such_preset"}, r"parameters: unknown preset 'no_such_preset'; available: .*table1_4"),
    ({"preset": "table1_4", "parameter_file": "x.yaml"}, r"give one of them, not both"),
])
def test_bad_scenarios_name_the_key_and_the_allowed_range(changes, message):
    with pytest.raises(ScenarioError, match=message):
        scenario(**changes)


def test_missing_keys_are_named():
    with pytest.raises(ScenarioError, match=r"missing key\(s\) duration"):
        parse_scenario({"preset": "table1_4"})
    with pytest.raises(ScenarioError, match="missing key 'preset' or 'parameter_file'"):
        parse_scenario({"duration": 1.0})


def test_file_errors_name_the_file(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({**MINIMAL, "setpoint": [{"type": "step", "t": -1, "omega_s": 1}]}))
    with pytest.raises(ScenarioError, match=r"bad.yaml:\d+: setpoint\[0\].t = -1 is out of range: allowed "
                                            r"\[0, 1e\+06\] s"):
        load_scenario(path)
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(tmp_path / "missing.yaml")
    with pytest.raises(ScenarioError, match="unknown scenario 'fig99'; shipped: .*fig4"):
        load_scenario("fig99")
    (tmp_path / "broken.yaml").write_text("duration: [1\n")
    with pytest.raises(ParameterError, match="malformed YAML"):
        load_scenario(tmp_path / "broken.yaml")


def test_hz_typed_as_rad_s_is_warned_naming_both(tmp_path, capsys):
    """omega_s: 50 meant as 50 Hz runs at 8 Hz: the scenario says so, and frequency_hz is taken everywhere."""
    from vibsync_ros import sim_cli

    typed = parse_scenario({**MINIMAL, "setpoint": [{"type": "step", "t": 0.0, "omega_s": 50.0}],
                            "initial": {"omega_s": 60.0}})
    assert typed.warnings == (
        "initial.omega_s = 60 rad/s is 19.1 Hz; if 60 Hz was meant, that is 188.5 rad/s (omega_s = 2 pi f / p, "
        "p = 2): give frequency_hz 60 instead",
        "setpoint[0].omega_s = 50 rad/s is 15.9 Hz; if 50 Hz was meant, that is 157.08 rad/s (omega_s = 2 pi f / p, "
        "p = 2): give frequency_hz 50 instead")
    meant = parse_scenario({**MINIMAL, "initial": {"frequency_hz": 50.0}, "setpoint": [
        {"type": "step", "t": 0.0, "frequency_hz": 50.0}, {"type": "ramp", "t0": 1.0, "t1": 2.0, "omega_s": 80.0}]})
    assert meant.warnings == () and meant.initial.omega_s == pytest.approx(math.pi * 50.0)
    path = tmp_path / "hz.yaml"
    path.write_text(yaml.safe_dump({**MINIMAL, "duration": 0.01, "setpoint": [{"type": "step", "t": 0.0,
                                                                                "omega_s": 50.0}]}))
    assert sim_cli.main([str(path)]) == 0
    assert "vibsync-sim: warning: setpoint[0].omega_s = 50 rad/s is 15.9 Hz; if 50 Hz was meant" in \
        capsys.readouterr().err
