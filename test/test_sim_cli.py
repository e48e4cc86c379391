"""`vibsync-sim` (vibsync_ros/sim_cli.py): options, outputs, summary, exit codes."""
import csv
import io
import json
import signal
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from vibsync_ros.csv_block import FLOAT, INTEGER, LABEL, format_rows
from vibsync_ros.model import analysis
from vibsync_ros.runner import RunSummary, run_scenario_per_sample
from vibsync_ros.scenario import load_scenario
from vibsync_ros.sim_cli import CSV_COLUMNS, csv_preamble, csv_row, main
from vibsync_ros.testing import wait_until

REQUIRED_COLUMNS = ("t", "omega1", "omega2", "phi1", "phi2", "alpha", "x_c", "y_c", "z_c", "psi", "theta", "phi",
                    "m_el1", "m_el2", "delta_m_load", "state")
ROOT = Path(__file__).resolve().parents[1]


def data_lines(lines):
    """The lines of a vibsync-sim CSV without its first line, the comment that names the run."""
    return (line for line in lines if not line.startswith("#"))


def short_scenario(tmp_path, **changes):
    """A 0.3 s run at speed in the desired phase, with a load step at 0.1 s."""
    data = {"preset": "table1_5b_7c", "duration": 0.3, "decimation": 20,
            "initial": {"phi2": 3.14159, "omega1": 157.0, "omega2": 157.0, "omega_s": 157.08},
            "loads": {"delta_m_load": [{"type": "step", "t": 0.1, "value": 0.2}]}}
    data.update(changes)
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_help_documents_every_option_and_the_columns(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for option in ("SCENARIO", "--preset", "--params", "--duration", "--dt", "--decimation", "--csv", "--json",
                   "--rerun", "--quiet", "fig7", "Exit codes"):
        assert option in text
    for column in CSV_COLUMNS:
        assert column in text


def test_csv_and_json_outputs(tmp_path, capsys):
    out_csv, out_json = tmp_path / "run.csv", tmp_path / "run.json"
    assert main([str(short_scenario(tmp_path)), "--csv", str(out_csv), "--json", str(out_json), "--quiet"]) == 0
    assert capsys.readouterr().out == ""
    with open(out_csv, newline="") as handle:
        rows = list(csv.DictReader(data_lines(handle)))
    assert set(REQUIRED_COLUMNS) <= set(rows[0])
    assert len(rows) == 300 // 20 + 1                           # t = 0 and every 20th step
    times = np.array([float(r["t"]) for r in rows])
    np.testing.assert_allclose(np.diff(times), 0.02, rtol=1e-9)
    loads = [float(r["delta_m_load"]) for r in rows]
    assert loads[0] == 0.0 and loads[-1] == pytest.approx(0.2)  # the step at t = 0.1 s (eq 4.5: dM)
    assert {r["state"] for r in rows} <= {"starting", "desired", "undesired", "unsynchronized"}
    first = rows[0]
    assert float(first["phi2"]) - float(first["phi1"]) == pytest.approx(3.14159)
    summary = json.loads(out_json.read_text())
    assert summary["final"]["t"] == pytest.approx(0.3)
    assert summary["final"]["omega1"] == pytest.approx(float(rows[-1]["omega1"]))
    assert summary["final"]["alpha"] == pytest.approx(float(rows[-1]["alpha"]))
    for key in ("state_changes", "synchronism_lost", "wall_time_s", "real_time_factor"):
        assert key in summary
    assert summary["real_time_factor"] == pytest.approx(0.3 / summary["wall_time_s"])


def test_options_override_the_scenario(tmp_path):
    out_json = tmp_path / "run.json"
    assert main([str(short_scenario(tmp_path)), "--duration", "0.1", "--dt", "0.0005", "--decimation", "4",
                 "--preset", "table1_4", "--json", str(out_json), "--quiet"]) == 0
    summary = json.loads(out_json.read_text())
    assert (summary["duration"], summary["dt"], summary["decimation"]) == (0.1, 0.0005, 4)
    assert summary["final"]["t"] == pytest.approx(0.1)


def test_bad_scenario_exits_2_naming_the_key(tmp_path, capsys):
    bad = short_scenario(tmp_path, setpoint=[{"type": "step", "t": 0.0, "omega_s": 10.0},
                                             {"type": "step", "t": -1.0, "omega_s": 20.0}])
    assert main([str(bad), "--quiet"]) == 2
    assert "setpoint[1].t = -1" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["fig99"], "unknown scenario 'fig99'"),
    (["fig4", "--preset", "nope"], "unknown preset 'nope'"),
    (["fig4", "--dt", "1"], "dt = 1.0 is out of range"),
    (["fig4", "--decimation", "0"], "decimation = 0 is out of range"),
    (["fig4", "--csv", "/nonexistent/dir/out.csv", "--duration", "0.01"], "No such file or directory"),
])
def test_bad_options_exit_2(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


@pytest.mark.slow
def test_console_script_module_runs(tmp_path):
    """python -m vibsync_ros.sim_cli (what the `vibsync-sim` console script calls) exits 2 with the message."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("preset: table1_4\nduration: 1.0\ninitial: {phi3: 0}\n")
    result = subprocess.run([sys.executable, "-m", "vibsync_ros.sim_cli", str(bad)], capture_output=True,
                            text=True, cwd=ROOT, timeout=120)
    assert result.returncode == 2
    assert "initial.phi3" in result.stderr


def test_summary_records_state_changes_and_the_loss_of_synchronism():
    """A turn to unsynchronized counts as a loss only if the rotors then slip a full turn before they lock."""
    summary = RunSummary(load_scenario("fig9_a"))
    trace = [(0.0, "starting", 0.0, 0), (5.0, "desired", 0.0, 0), (60.0, "unsynchronized", 0.4, 0),
             (62.0, "undesired", 0.4, 0), (80.0, "desired", 0.6, 0), (85.0, "unsynchronized", 0.6, 0),
             (88.0, "unsynchronized", 0.6, 1), (90.0, "desired", 0.7, 1), (95.0, "unsynchronized", 0.7, 2)]
    for t, state, load, slips in trace:
        sample = SimpleNamespace(t=t, omega=np.array([150.0, 152.0]), alpha=3.0, delta_m_load=load,
                                 phi=np.array([150.0 * t, 150.0 * t + 3.0]), body=np.zeros(6),
                                 body_velocity=np.zeros(6))
        summary(sample, SimpleNamespace(state=state, motion="held", phase_lag=0.1, slip_count=slips, omega=151.0,
                                        predicted_state="desired", m_sync_max=0.59, margin=0.59 - load))
    summary.wall_time = 2.0
    result = summary.as_dict()
    assert [(c["t"], c["from"], c["to"]) for c in result["state_changes"]] == [
        (5.0, "starting", "desired"), (60.0, "desired", "unsynchronized"), (62.0, "unsynchronized", "undesired"),
        (80.0, "undesired", "desired"), (85.0, "desired", "unsynchronized"), (90.0, "unsynchronized", "desired"),
        (95.0, "desired", "unsynchronized")]
    assert result["state_changes"][0]["omega"] == 151.0
    assert result["synchronism_lost"] == {"t": 85.0, "delta_m_load": 0.6, "omega": 151.0, "cause": {"kind": "load"}}
    assert result["real_time_factor"] == pytest.approx(95.0 / 2.0)


def test_rerun_recording(tmp_path):
    pytest.importorskip("rerun")
    pytest.importorskip("vibsync_ros.rerun_logger")
    out = tmp_path / "run.rrd"
    assert main([str(short_scenario(tmp_path)), "--rerun", str(out), "--quiet"]) == 0
    assert out.stat().st_size > 0


EVERY_INPUT = {"preset": "fig9_a", "duration": 16.0, "decimation": 7,   # 16000 steps: the last output after 5
               "initial": {"phi2": 3.0, "omega1": 157.0, "omega2": 157.0, "omega_s": 157.08},
               "setpoint": [{"type": "step", "t": 0.0, "frequency_hz": 50.0},
                            {"type": "ramp", "t0": 11.0, "t1": 16.0, "omega_s": 140.0}],
               "loads": {"delta_m_load": [{"type": "staircase", "t": 1.0, "value": 0.3, "increment": 0.9,
                                           "period": 2.5, "count": 3},
                                          {"type": "ramp", "t0": 8.5, "t1": 10.0, "value": 0.1}],
                         "m_load_common": [{"type": "step", "t": 0.5, "value": 0.05}]}}
"""Steps, ramps and a staircase on both load channels and the setpoint; 1.2 N m (M_sync,max 0.59) slips a turn."""


WITH_FAULTS = {**EVERY_INPUT, "faults": [
    {"t": 2.0, "motor_supply": [True, False]},                               # on the 7 ms output grid: 2.002 s
    {"t": 3.0035, "rotor": 1, "unbalance_factor": 1.1},                      # new analysis tables
    {"t": 3.004, "rotor": 2, "bearing_loss": 0.003},                         # the same sample as the one before
    {"t": 6.0, "motor_supply": [True, True], "rated_torque_factor": [1.0, 0.97], "rated_slip_factor": [1.05, 1.0]},
    {"t": 12.0, "unbalance_factor": [1.0, 1.0], "bearing_loss": [0.0, 0.0]}]}
"""EVERY_INPUT with a fault program: a supply loss (during which the slip of 1.2 N m falls), a new unbalance,
a bearing loss, motor asymmetry, steps off the output grid and two between the same samples."""


@pytest.mark.parametrize("scenario", [EVERY_INPUT, WITH_FAULTS], ids=["every input", "with faults"])
def test_the_compiled_path_writes_the_per_sample_paths_csv_and_json_bit_for_bit(tmp_path, scenario):
    """vibsync-sim's compiled blocks (runner.run_scenario) against the readable per-sample loop: identical files."""
    scenario_file = tmp_path / "every_input.yaml"
    scenario_file.write_text(yaml.safe_dump(scenario))
    out_csv, out_json = tmp_path / "compiled.csv", tmp_path / "compiled.json"
    assert main([str(scenario_file), "--csv", str(out_csv), "--json", str(out_json), "--quiet"]) == 0

    reference_csv = tmp_path / "per_sample.csv"
    with open(reference_csv, "w", newline="") as handle:
        handle.write(csv_preamble(load_scenario(scenario_file)))
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        summary = run_scenario_per_sample(load_scenario(scenario_file),
                                          [lambda sample, status: writer.writerow(csv_row(sample, status))])
    assert out_csv.read_bytes() == reference_csv.read_bytes()

    compiled, reference = json.loads(out_json.read_text()), summary.as_dict()
    for timing in ("wall_time_s", "real_time_factor"):
        del compiled[timing], reference[timing]
    assert compiled == reference
    if scenario is EVERY_INPUT:
        assert compiled["synchronism_lost"]["delta_m_load"] == pytest.approx(1.2)
        assert compiled["final"]["slip_count"] >= 1
        assert [c["to"] for c in compiled["state_changes"]] == ["desired", "unsynchronized", "desired"]
        return
    with open(out_csv, newline="") as handle:    # the faults took effect where the program says, on both paths
        m_el2 = {round(float(r["t"]), 3): float(r["m_el2"]) for r in csv.DictReader(data_lines(handle))}
    assert m_el2[2.002] != 0.0 and all(m_el2[t] == 0.0 for t in m_el2 if 2.002 < t <= 6.006) and m_el2[6.013] != 0.0
    assert [(f["t"], f["kind"], f["rotor"]) for f in compiled["faults"]] == [
        (2.002, "motor_supply", 2), (3.01, "bearing_loss", 2), (3.01, "unbalance_factor", 1),
        (6.006, "motor_supply", 2), (6.006, "rated_torque_factor", 2), (6.006, "rated_slip_factor", 1),
        (12.005, "bearing_loss", 2), (12.005, "unbalance_factor", 1)]


def test_compiled_csv_text_is_what_python_formats():
    """csv_block.format_rows writes "%.10g" character for character: all magnitudes, ties at the 10th digit,
    specials."""
    rng = np.random.default_rng(7)
    numbers = np.concatenate([
        rng.uniform(-1.0, 1.0, 200_000) * 10.0 ** rng.integers(-20, 12, 200_000),    # the CSV's range, widened
        np.exp(rng.uniform(-700.0, 700.0, 20_000)) * rng.choice([-1.0, 1.0], 20_000),  # down to subnormals
        np.arange(1_000_000_000, 1_000_010_000) + 0.5,              # exact ties: round half to even
        (np.arange(1, 10_001) + 0.5) / 2.0 ** rng.integers(0, 30, 10_000),
        [0.0, -0.0, np.nan, np.inf, -np.inf, 5e-324, 1.7976931348623157e308, 9999999999.5, 0.99999999995,
         1e-5, 1e-4, 999999999.95, 0.7000000000000001]])
    table = np.resize(numbers, (len(numbers) // 10 + 1, 10))
    expected = "".join(",".join("%.10g" % v for v in row) + "\r\n" for row in table.tolist())
    assert format_rows(table, [FLOAT] * 10) == expected
    labelled = np.array([[1.0, 3.0, 0.25], [0.0, 12.0, -1e-7]])
    assert format_rows(labelled, [LABEL, INTEGER, FLOAT], ("starting", "desired")) == \
        "desired,3,0.25\r\nstarting,12,-1e-07\r\n"


class Terminal(io.StringIO):
    def isatty(self):
        return True


@pytest.mark.parametrize("stream, options, shown", [(Terminal, [], True), (Terminal, ["--quiet"], False),
                                                    (io.StringIO, [], False)])
def test_progress_line_on_a_terminal_only(tmp_path, monkeypatch, stream, options, shown):
    """Long runs were silent: a progress line on stderr when it is a terminal, none with --quiet or into a file."""
    monkeypatch.setattr(sys, "stderr", stream())
    assert main([str(short_scenario(tmp_path))] + options) == 0
    text = sys.stderr.getvalue()
    assert ("of 0.3 s simulated (" in text) == shown
    assert not shown or text.endswith("\r")      # the line is cleared at the end


def test_ctrl_c_exits_130_and_leaves_a_complete_csv_and_a_json_marked_interrupted(tmp_path):
    """Ctrl-C gave a KeyboardInterrupt traceback, a cut CSV and no JSON (an old one stayed beside the new CSV)."""
    long_run = short_scenario(tmp_path, duration=3000.0, decimation=10)
    out_csv, out_json = tmp_path / "run.csv", tmp_path / "run.json"
    out_json.write_text('{"old": true}\n')
    process = subprocess.Popen([sys.executable, "-m", "vibsync_ros.sim_cli", str(long_run), "--csv", str(out_csv),
                                "--json", str(out_json)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    wait_until(lambda: out_csv.exists() and out_csv.stat().st_size > 100_000, 120.0, "100 kB of the CSV", poll=0.05)
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    assert "Traceback" not in err and "interrupted at t = " in err
    summary = json.loads(out_json.read_text())
    assert summary["interrupted"] is True and 0.0 < summary["final"]["t"] < 3000.0
    text = out_csv.read_text()
    assert text.endswith("\n")
    last = list(csv.DictReader(data_lines(io.StringIO(text))))[-1]
    assert float(last["t"]) == pytest.approx(summary["final"]["t"], abs=1e-9)
    assert int(last["slip_count"]) == summary["final"]["slip_count"]


@pytest.mark.parametrize("option, value, message", [
    ("--preset", "nope", "unknown preset 'nope'; available: fig9_a, "),
    ("--preset", "_common", "unknown preset '_common'; available: fig9_a, "),   # a part presets inherit
    ("--params", "{dir}/bad_params.yaml", "{dir}/bad_params.yaml:2: conveyor.k_x = -5.0 is out of range"),
    ("--params", "{dir}/missing.yaml", "{dir}/missing.yaml: cannot read"),
])
def test_preset_and_params_errors_name_their_own_source(tmp_path, capsys, option, value, message):
    """Errors of --preset and --params were blamed on the scenario file, and _common was listed and accepted."""
    (tmp_path / "bad_params.yaml").write_text("inherits: table1_4\nconveyor: {k_x: -5.0}\n")
    assert main(["fig4", option, value.format(dir=tmp_path), "--duration", "0.01", "--quiet"]) == 2
    error = capsys.readouterr().err
    assert error.startswith("vibsync-sim: error: " + message.format(dir=tmp_path))
    assert "fig4.yaml" not in error and "_common," not in error


def test_json_has_the_steady_amplitudes_of_eq_2_15(tmp_path):
    """The JSON had no vibration amplitudes: half the peak-to-peak of y_C in the CSV includes the start-up transient."""
    out_csv, out_json = tmp_path / "fig4.csv", tmp_path / "fig4.json"
    assert main(["fig4", "--csv", str(out_csv), "--json", str(out_json), "--quiet"]) == 0
    amplitudes = json.loads(out_json.read_text())["amplitudes"]
    assert (amplitudes["from_t"], amplitudes["to_t"]) == (28.0, 30.0)        # the last 2 s of the run
    with open(out_csv, newline="") as handle:
        rows = [r for r in csv.DictReader(data_lines(handle)) if float(r["t"]) >= 28.0]
    omega = np.mean([0.5 * (float(r["omega1"]) + float(r["omega2"])) for r in rows])
    alpha = float(np.angle(np.mean([np.exp(1j * float(r["alpha"])) for r in rows])))
    expected = np.abs(analysis.steady_state_amplitudes(load_scenario("fig4").parameters, omega, alpha, damping=True))
    for name, value in zip(("x_c", "y_c", "psi"), expected):
        assert amplitudes[name] == pytest.approx(value, rel=2e-3)            # 0.712 mm, 1.864 mm, 1.355 mrad
    with open(out_csv, newline="") as handle:
        y_c = [float(r["y_c"]) for r in csv.DictReader(data_lines(handle))]
    assert 0.5 * (max(y_c) - min(y_c)) > 3 * amplitudes["y_c"]              # the start-up through the resonances


def test_json_gives_loads_as_the_scenario_does(tmp_path):
    """0.1 + 6 x 0.1 N m was 0.7000000000000001 in the JSON (and dM split over the rotors with a common load)."""
    staircase = {"delta_m_load": [{"type": "staircase", "t": 0.05, "value": 0.1, "increment": 0.1, "period": 0.02,
                                   "count": 7}],
                 "m_load_common": [{"type": "step", "t": 0.0, "value": 0.05}]}
    out_json = tmp_path / "run.json"
    assert main([str(short_scenario(tmp_path, duration=1.0, loads=staircase)), "--json", str(out_json), "--quiet"]) == 0
    summary = json.loads(out_json.read_text())
    assert summary["final"]["delta_m_load"] == 0.7 and summary["state_changes"][-1]["delta_m_load"] == 0.7


def test_json_records_each_fault_the_prediction_and_what_followed(tmp_path):
    """Issue 14: every value a fault step changes (time, kind, rotor, value), the analysis' margin at it, and after it
    the state, slips and speeds to the next step. 1.2 s at speed, desired from 0.5 s: motor 2 trips at 0.7 s (kept:
    maintenance margin +1.57 N m), then also loses 0.012 N m s/rad to its bearing at 1.0 s (-0.31 N m: it falls
    behind)."""
    out_json = tmp_path / "run.json"
    faults = [{"t": 0.7, "motor_supply": [True, False]}, {"t": 1.0, "rotor": 2, "bearing_loss": 0.012}]
    run = short_scenario(tmp_path, duration=1.2, loads={}, faults=faults)
    assert main([str(run), "--json", str(out_json), "--quiet"]) == 0
    trip, loss = json.loads(out_json.read_text())["faults"]
    assert {k: trip[k] for k in ("t", "kind", "rotor", "value", "from", "active")} == {
        "t": 0.7, "kind": "motor_supply", "rotor": 2, "value": False, "from": True,
        "active": ["motor_supply[2] = false"]}
    assert trip["at"]["state"] == "desired" and trip["at"]["omega2"] == pytest.approx(157.0, abs=0.5)
    prediction = trip["prediction"]
    assert prediction["kind"] == "maintenance" and prediction["expected"] == "in step"
    assert prediction["rotor"] == 2 and prediction["out_of_step_after"] is None
    assert prediction["static_margin"] == pytest.approx(float(analysis.maintenance_margin(
        load_scenario(run).parameters.replace("faults", motor_supply=(True, False)),
        prediction["omega"], 5e-4 * prediction["omega"])))
    # the look-ahead's margin: the extra resistance a sudden trip survives, less than the static figure
    assert 0.0 < prediction["margin"] < prediction["static_margin"]
    assert prediction["margin"] == pytest.approx(prediction["margin_bearing_loss"] * trip["at"]["omega2"])
    followed = trip["followed"]
    assert followed["until"] == 1.0 and followed["state"] == "desired"
    assert followed["slips"] == 0 and followed["out_of_step_t"] is None
    assert followed["ran_down_t"] == [None, None] and min(followed["lowest_omega"]) > 150.0
    assert loss["kind"] == "bearing_loss" and loss["value"] == 0.012 and loss["from"] == 0.0
    assert loss["active"] == ["motor_supply[2] = false", "bearing_loss[2] = 0.012 N m s/rad"]
    assert loss["prediction"]["margin"] < 0.0 and loss["prediction"]["expected"] == "out of step"
    assert loss["prediction"]["static_margin"] < 0.0 and loss["prediction"]["out_of_step_after"] > 0.0
    assert loss["followed"]["until"] == 1.2 and loss["followed"]["end"]["omega2"] < loss["at"]["omega2"] - 1.0


STARTS_WITHOUT_SCIPY = """
import sys
import numba, numpy as np
from vibsync_ros import sim_cli
assert sim_cli.main(["fig4", "--duration", "0.01", "--quiet"]) == 0
print("scipy.linalg" in sys.modules)
@numba.njit
def blas_user(a, b):
    return np.dot(a, b)
print(blas_user(2.0 * np.eye(3), np.ones(3)).tolist(), "scipy.linalg" in sys.modules)
"""


def test_start_up_without_scipy_and_numba_blas_still_compiles():
    """model/jit.py keeps numba's BLAS probe from importing scipy.linalg at start-up (a third of it), and only that."""
    done = subprocess.run([sys.executable, "-c", STARTS_WITHOUT_SCIPY], capture_output=True, text=True, cwd=ROOT,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[:2] == ["False", "[2.0, 2.0, 2.0] True"]   # np.dot brought BLAS in


def test_csv_and_json_name_the_scenario_and_its_parameters(tmp_path):
    scenario_file = short_scenario(tmp_path)
    out_csv, out_json = tmp_path / "run.csv", tmp_path / "run.json"
    assert main([str(scenario_file), "--preset", "table1_4", "--csv", str(out_csv), "--json", str(out_json),
                 "--quiet"]) == 0
    first = out_csv.read_text().splitlines()[0]
    assert first.startswith("# ")
    named = json.loads(first[2:])["vibsync-sim"]
    summary = json.loads(out_json.read_text())
    for provenance in (named, summary):
        assert (provenance["scenario"], provenance["preset"], provenance["parameter_file"]) == (
            scenario_file.stem, "table1_4", None)
        assert provenance["source"] == str(scenario_file)


def test_the_summary_puts_faults_in_time_order_and_names_the_fault_as_the_cause(capsys):
    """motor_trip_overload: the trip at 20 s comes before the state change it causes (20.35 s); the loss of
    synchronism names the fault; the slips are counted until rotor 2 stands."""
    assert main(["motor_trip_overload", "--duration", "25"]) == 0
    lines = capsys.readouterr().out.splitlines()
    events = [line for line in lines if line.startswith("  t = ")]
    times = [float(line.split()[2]) for line in events]
    assert times == sorted(times) and "fault motor_supply[2] = false, bearing_loss[2] = 0.012" in events[1]
    assert "desired -> unsynchronized" in events[2]
    assert lines[-1].startswith("synchronism lost at t = 20.350 s: after the fault motor_supply[2] = false, "
                                "bearing_loss[2] = 0.012 at t = 20.000 s")
    assert "rotor 2 ran down at 20.65 s after 3 slip(s); then alpha turns with the running rotor" in events[1]
