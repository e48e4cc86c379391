"""`vibsync-sweep` (vibsync_ros/sweep.py): study files, validation, and the same rows on every executor."""
import copy
import csv
import io

import pytest
import yaml

from vibsync_ros.sweep import RESULT_COLUMNS, StudyError, csv_text, load_study, main, parse_study, run_study, sweeps_dir

FIG5B = yaml.safe_load((sweeps_dir() / "fig5b_speeds.yaml").read_text())


def shortened_fig5b(duration=3.0, speeds=(100.0, 150.0, 2)):
    """The shipped Fig. 5b study at fewer speeds and for a shorter time (the suite stays fast)."""
    data = copy.deepcopy(FIG5B)
    data["scenario"]["duration"] = duration
    data["axes"][1]["linspace"] = list(speeds)
    return parse_study(data, name="fig5b_short")


def test_the_shipped_fig5b_study_covers_40_speeds_from_two_phases():
    study = load_study("fig5b_speeds")
    assert study.columns == ("alpha0", "speed")
    speeds = sorted({dict(run.values)["speed"] for run in study.runs})
    assert len(speeds) >= 40 and len({dict(run.values)["alpha0"] for run in study.runs}) == 2
    assert len(study.runs) == 2 * len(speeds)
    run = study.runs[-1].scenario                      # one value sets the rotors, the inverter and its setpoint
    assert run["initial"]["omega1"] == run["initial"]["omega2"] == run["setpoint"][0]["omega_s"] == speeds[-1]


def test_dask_local_cluster_and_local_processes_give_identical_rows():
    distributed = pytest.importorskip("distributed")
    study = shortened_fig5b()
    on_processes = run_study(study, workers=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        on_dask = run_study(study, scheduler=cluster.scheduler_address)
    assert on_dask == on_processes
    assert csv_text(study, on_dask) == csv_text(study, on_processes)
    assert [row["run"] for row in on_dask] == list(range(4))
    states = {(row["alpha0"], row["speed"]): row["state"] for row in on_dask}
    assert states[(2.5, 150.0)] == "desired" and states[(0.7, 100.0)] == "undesired"   # eq 3.4, row 5b


def test_samples_vary_parameters_and_the_initial_state(tmp_path):
    """A list of samples instead of axes; a parameter section.name goes to the scenario's overrides."""
    study = parse_study({"scenario": "fig4", "samples": [{"conveyor.k_x": 1.65e5, "duration": 0.2},
                                                         {"conveyor.k_x": 8.4e5, "duration": 0.3}]})
    assert study.runs[1].scenario["overrides"]["conveyor"]["k_x"] == 8.4e5
    out = tmp_path / "samples.csv"
    study_file = tmp_path / "samples.yaml"
    study_file.write_text(yaml.safe_dump({"scenario": "fig4", "samples": [{"conveyor.k_x": 1.65e5, "duration": 0.2},
                                                                          {"conveyor.k_x": 8.4e5, "duration": 0.3}]}))
    assert main([str(study_file), "--csv", str(out), "--workers", "1", "--quiet"]) == 0
    rows = list(csv.DictReader(io.StringIO(out.read_text())))
    assert list(rows[0]) == ["run", "conveyor.k_x", "duration", *RESULT_COLUMNS]
    assert [r["conveyor.k_x"] for r in rows] == ["165000", "840000"]
    assert rows[0]["state"] == "starting" and rows[0]["lost_t"] == "" and rows[0]["dynamic_stability"] == ""


@pytest.mark.parametrize("change, message", [
    ({"sweep": 1}, r"unknown key\(s\) sweep; allowed: description, scenario, axes, samples"),
    ({"samples": [{"duration": 1.0}]}, r"give 'axes' .* or 'samples'"),
    ({"axes": [{"key": "initial.phi2", "values": [0.7], "step": 1}]}, r"unknown key\(s\) axes\[0\].step"),
    ({"axes": [{"key": "initial.phi2"}]}, r"axes\[0\]: give 'values' \(a list\) or 'linspace'"),
    ({"axes": [{"key": "initial.phi2", "linspace": [0, 1]}]}, r"axes\[0\].linspace = \[0, 1\]: expected \[start"),
    ({"axes": [{"key": "conveyor.kx", "values": [1.0]}]},
     r"run 0 \(conveyor.kx = 1.0\): .*unknown parameter\(s\) conveyor.kx"),
    ({"axes": [{"key": "motor.rated_slip", "values": [0.1, 0.9]}]},
     r"run 1 \(motor.rated_slip = 0.9\): .*motor.rated_slip = 0.9 is out of range: allowed \(0, 0.5\] 1"),
    ({"axes": [{"key": "initial.phi3", "values": [1.0]}]}, r"run 0 .*unknown key\(s\) initial.phi3"),
    ({"axes": [{"key": "setpoint[3].omega_s", "values": [1.0]}]},
     r"run 0 \(setpoint\[3\].omega_s = 1.0\): setpoint\[3\].omega_s: the scenario has no setpoint\[3\]"),
    ({"axes": [{"key": "initial.phi2", "values": [True]}]}, r"axes\[0\].values: True is not a number"),
])
def test_bad_studies_name_the_key_and_the_run(change, message):
    data = {**copy.deepcopy(FIG5B), **change}
    with pytest.raises(StudyError, match=message):
        parse_study(data)


def test_unknown_study_lists_the_shipped_ones(capsys):
    assert main(["no_such_study"]) == 2
    assert "fig5b_speeds" in capsys.readouterr().err


def test_fault_fields_and_fault_step_times_are_sweep_keys(tmp_path):
    """Issue 14: motor_trip_overload with the seizing bearing's loss swept (pairs, as the scenario's step gives them)
    and the trip's time; and a fault parameter (an override) as a key. Below the maintenance margin vibrator 2 stays
    in step through the trip, beyond it the pair ends unsynchronized."""
    study = parse_study({"scenario": "motor_trip_overload", "axes": [
        {"name": "trip_t", "key": ["faults[0].t"], "values": [12.0]},
        {"name": "loss", "key": "faults[0].bearing_loss", "values": [[0.0, 0.004], [0.0, 0.012]]},
        {"key": "duration", "values": [20.0]}]})
    assert study.runs[1].scenario["faults"][0] == {"t": 12.0, "motor_supply": [True, False],
                                                   "bearing_loss": [0.0, 0.012]}
    rows = run_study(study, workers=1)
    assert [row["state"] for row in rows] == ["desired", "unsynchronized"]
    assert csv_text(study, rows).splitlines()[2].startswith('1,12,"[0, 0.012]",20,unsynchronized,')
    overridden = parse_study({"scenario": "fig4",
                              "samples": [{"faults.unbalance_factor": [1.0, 1.2], "duration": 0.1}]})
    assert overridden.runs[0].scenario["overrides"]["faults"] == {"unbalance_factor": [1.0, 1.2]}
    with pytest.raises(StudyError,
                       match=r"run 0 \(faults.bearing_loss = 0.1\): .*faults.bearing_loss = 0.1: expected 2"):
        parse_study({"scenario": "fig4", "samples": [{"faults.bearing_loss": 0.1}]})


def test_ctrl_c_keeps_the_rows_of_the_finished_runs(tmp_path):
    """Each row is written as its run finishes: after Ctrl-C the CSV holds those runs, and the exit code is 130."""
    import os
    import signal
    import subprocess
    import sys
    import time

    study_file, out = tmp_path / "long.yaml", tmp_path / "long.csv"
    study_file.write_text(yaml.safe_dump({"scenario": "fig4", "axes": [
        {"key": "duration", "values": [20.0]}, {"key": "conveyor.k_x", "linspace": [1.6e5, 8.4e5, 2000]}]}))
    sweep = subprocess.Popen([sys.executable, "-m", "vibsync_ros.sweep", str(study_file), "--csv", str(out),
                              "--workers", "2"], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120.0
    while not (out.exists() and out.read_text().count("\n") >= 3):      # the header and two finished runs
        assert sweep.poll() is None and time.monotonic() < deadline, "no rows were written"
        time.sleep(0.05)
    os.kill(sweep.pid, signal.SIGINT)
    _, stderr = sweep.communicate(timeout=120.0)
    assert sweep.returncode == 130, stderr
    rows = list(csv.DictReader(io.StringIO(out.read_text())))
    assert 2 <= len(rows) < 2000 and all(row["state"] for row in rows)
    assert [int(row["run"]) for row in rows] == list(range(len(rows)))
    assert f"the {len(rows)} finished run(s) are in {out}" in stderr and "Traceback" not in stderr
