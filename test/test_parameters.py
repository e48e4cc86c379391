"""Parameter files: every preset loads, and bad files fail with a message naming key, value and range."""
import math
import re

import pytest

from vibsync_ros.model import parameters as P

TABLE_1 = {  # row preset: (k_x [N/m], k_y [N/m], k_psi [N m/rad]) as printed in Table 1
    "table1_4": (1.65e5, 1.35e4, 2.25e4),
    "table1_5a_7b_7d": (1.68e5, 6.2e4, 2.93e4),
    "table1_5b_7c": (8.4e5, 6.2e4, 1.37e5),
    "table1_7a_7e": (4.2e4, 1.85e4, 7.34e3),
}


@pytest.mark.parametrize("name", sorted(TABLE_1))
def test_table_1_rows(name):
    c = P.load_preset(name).conveyor
    assert (c.k_x, c.k_y, c.k_psi) == TABLE_1[name]
    assert (c.m_k, c.m_w, c.J_eta, c.e, c.L, c.beta) == (77.34, 4.0, 7.04, 0.021, 0.16, 0.682)


def test_fig9_cases_are_the_named_rows():
    """docs/model.md: A = row 7a,7e; B = 5a,7b,7d; C = 5b,7c; D, E = B, A with the plane below C."""
    rows = {"a": "table1_7a_7e", "b": "table1_5a_7b_7d", "c": "table1_5b_7c", "d": "table1_5a_7b_7d",
            "e": "table1_7a_7e"}
    for case, row in rows.items():
        case_params, row_params = P.load_preset("fig9_" + case), P.load_preset(row)
        assert case_params.conveyor.stiffness() == row_params.conveyor.stiffness()
        assert (case_params.conveyor.eta10 < 0) == (case in "de")


def test_reconstructed_eq_2_16():
    c = P.load_preset("table1_4").conveyor
    assert c.m_k_star == pytest.approx(85.34)
    assert c.J_eta_star == pytest.approx(7.04 + 8.0 * (0.16 ** 2 + 0.021 ** 2))
    assert c.xi10 == pytest.approx(0.16 * math.cos(0.682)) and c.zeta10 == pytest.approx(0.16 * math.sin(0.682))


def test_default_drive_is_50_hz_four_pole():
    p = P.load_preset(P.DEFAULT_PRESET)
    assert p.omega_base == pytest.approx(157.0796, rel=1e-6)
    assert p.motor.breakdown_torque == pytest.approx(p.motor.breakdown_torque_ratio * p.motor.rated_torque)


def _write(tmp_path, text):
    path = tmp_path / "p.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("text, fragments", [
    ("inherits: table1_4\nconveyor: {k_x: -5.0}\n", ["conveyor.k_x", "-5.0", "[0, 1e+10] N/m"]),
    ("inherits: table1_4\nconveyor: {k_x: .nan}\n", ["conveyor.k_x", "nan", "N/m"]),
    ("inherits: table1_4\nconveyor: {k_x: '1e5'}\n", ["conveyor.k_x", "'1e5'", "expected a number"]),
    ("inherits: table1_4\nconveyor: {k_q: 1.0}\n", ["unknown parameter", "conveyor.k_q"]),
    ("inherits: table1_4\nmotr: {pole_pairs: 2}\n", ["unknown section", "motr"]),
    ("inherits: table1_4\nmotor: {pole_pairs: 2.5}\n", ["motor.pole_pairs", "integer"]),
    ("inherits: table1_4\ninverter: {max_frequency: 40.0}\n", ["max_frequency", "base_frequency"]),
    ("inherits: nonexistent\n", ["unknown preset 'nonexistent'", "table1_4"]),
    ("conveyor: [1, 2\n", ["malformed YAML"]),
    ("conveyor: {m_k: 1.0}\n", ["missing parameter", "conveyor.m_w"]),
])
def test_bad_parameter_files_name_the_field(tmp_path, text, fragments):
    with pytest.raises(P.ParameterError) as error:
        P.load_file(_write(tmp_path, text))
    for fragment in fragments:
        assert fragment in str(error.value)


def test_a_user_file_inherits_a_preset_and_overrides(tmp_path):
    p = P.load_file(_write(tmp_path, "inherits: table1_5b_7c\nconveyor: {damping_ratio_x: 6e-2}\n"))
    assert p.conveyor.damping_ratio_x == 0.06 and p.conveyor.k_x == 8.4e5


def test_replace_validates():
    p = P.load_preset("table1_4")
    assert p.replace("loads", delta_m_load=0.5).loads.delta_m_load == 0.5
    with pytest.raises(P.ParameterError, match=r"motor.rated_slip = 0.7 is out of range: allowed \(0, 0.5\]"):
        p.replace("motor", rated_slip=0.7)


def test_round_trip_through_a_mapping():
    p = P.load_preset("fig9_d")
    assert P.from_dict(P.to_dict(p)) == p


def test_faults_are_healthy_unless_given(tmp_path):
    """The faults section is optional, and so is each of its keys."""
    p = P.load_preset("table1_5b_7c")
    assert p.faults == P.FaultParameters() and p.faults.active() == ()
    partial = P.load_file(_write(tmp_path, "inherits: table1_5b_7c\nfaults: {motor_supply: [true, false]}\n"))
    assert partial.faults.motor_supply == (True, False) and partial.faults.bearing_loss == (0.0, 0.0)
    assert partial.faults.active() == ("motor_supply[2] = false",)


@pytest.mark.parametrize("text, fragments", [
    ("faults: {motor_suply: [true, true]}\n", ["unknown parameter", "faults.motor_suply", "motor_supply"]),
    ("faults: {motor_supply: [true, 1]}\n", ["faults.motor_supply[2] = 1", "true or false"]),
    ("faults: {motor_supply: true}\n", ["faults.motor_supply = True", "expected 2 values"]),
    ("faults: {bearing_loss: [0.0, -0.1]}\n", ["faults.bearing_loss[2] = -0.1", "[0, 10] N m s/rad"]),
    ("faults: {bearing_loss: [0.0, 0.1, 0.2]}\n", ["faults.bearing_loss", "expected 2 values", "[0, 10] N m s/rad"]),
    ("faults: {unbalance_factor: [0.0, 1.0]}\n", ["faults.unbalance_factor[1] = 0.0", "(0, 5] 1"]),
    ("faults: {rated_slip_factor: [1.0, .nan]}\n", ["faults.rated_slip_factor[2]", "nan", "[0.1, 10] 1"]),
    ("faults: [1, 2]\n", ["section 'faults'", "not a mapping"]),
])
def test_bad_faults_name_the_field_and_range(tmp_path, text, fragments):
    with pytest.raises(P.ParameterError) as error:
        P.load_file(_write(tmp_path, "inherits: table1_4\n" + text))
    for fragment in fragments:
        assert fragment in str(error.value)


def test_per_rotor_fields_say_so_in_their_metadata():
    assert P.describe("faults", "motor_supply")["per_rotor"] and P.describe("faults", "motor_supply")["element"] is bool
    assert P.describe("faults", "bearing_loss")["element"] is float and P.describe("faults", "bearing_loss")["runtime"]
    assert not P.describe("conveyor", "k_x")["per_rotor"] and P.describe("motor", "pole_pairs")["element"] is int


def test_faults_round_trip_and_replace():
    p = P.load_preset("fig9_d").replace("faults", motor_supply=[False, True], unbalance_factor=(1.1, 0.9))
    assert p.faults.motor_supply == (False, True) and p.faults.unbalance_factor == (1.1, 0.9)
    assert P.to_dict(p)["faults"]["motor_supply"] == [False, True]   # lists, as YAML and ROS write them
    assert P.from_dict(P.to_dict(p)) == p
    assert P.check_value("faults", "bearing_loss", (0, 0.5)) == (0.0, 0.5)
    with pytest.raises(P.ParameterError, match=r"faults.rated_torque_factor\[1\] = 20.0 is out of range"):
        p.replace("faults", rated_torque_factor=(20.0, 1.0))


def test_yaml_errors_name_the_file_and_line(tmp_path):
    """A key error points at its line: a parameter file, a scenario's overrides and setpoint, malformed YAML."""
    from vibsync_ros.scenario import load_scenario

    params = tmp_path / "p.yaml"
    params.write_text("inherits: table1_5b_7c\nconveyor:\n  m_k: 100.0\n  kx: 1.0\n")
    with pytest.raises(P.ParameterError, match=rf"^{re.escape(str(params))}:4: unknown parameter\(s\) conveyor.kx "
                                               r"\(did you mean conveyor.k_x\?\)"):
        P.load_file(params)
    scenario = tmp_path / "s.yaml"
    scenario.write_text("preset: table1_5b_7c\nduration: 1.0\noverrides:\n  conveyor:\n    kx: 1.0\n")
    with pytest.raises(P.ParameterError, match=rf"^{re.escape(str(scenario))}:5: .*conveyor.kx"):
        load_scenario(scenario)
    scenario.write_text("preset: table1_5b_7c\nduration: 1.0\nsetpoint:\n  - {type: step, t: 0.0, omega_s: 10.0}\n"
                        "  - {type: step, t: -1.0, omega_s: 20.0}\n")
    with pytest.raises(P.ParameterError, match=rf"^{re.escape(str(scenario))}:5: setpoint\[1\].t = -1"):
        load_scenario(scenario)
    params.write_text("conveyor:\n  m_k: [1.0\n")
    malformed = (r"malformed YAML: expected ',' or '\]', but got '<stream end>' "
                 r"\(while parsing a flow sequence at line 2\)")
    with pytest.raises(P.ParameterError, match=rf"^{re.escape(str(params))}:3:1: {malformed}$"):
        P.load_file(params)
