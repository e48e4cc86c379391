"""Held speeds (issue 18 §1-3): drivability.held_outcome against what the simulation does, on a quarter of the
held-speed studies (config/sweeps/held_speeds_5b.yaml, held_speeds_fig9_d.yaml; vibsync-sweep runs them whole)."""
from pathlib import Path

import pytest

from vibsync_ros import sweep
from vibsync_ros.model import drivability, held
from vibsync_ros.model.parameters import load_preset
from vibsync_ros.runner import run_scenario_per_sample
from vibsync_ros.scenario import parse_scenario


@pytest.mark.slow
@pytest.mark.parametrize("name", ["held_speeds_5b", "held_speeds_fig9_d"])
def test_the_held_outcome_is_predicted(name):
    """Every 4th run (10 speeds x 2 phases x 2 body starts, 60 s each): the prediction (state, and the speed where
    it is captured, within 1 rad/s) agrees with the simulated outcome in all but one of the runs that agree at HEAD
    (36 of 40 for row 5b, 40 of 40 for fig9_d; one spare for a run on a boundary, where the last bit of the
    arithmetic can flip it; whole studies: 137 and 157 of 160, docs/model.md "Held speeds" lists the rest), and no
    run is still starting."""
    study = sweep.load_study(name)
    rows = [sweep.run_point(run) for run in study.runs if run.index % 4 == 0]
    assert len(rows) == 40
    assert not [row for row in rows if row["state"] == "starting"]
    agreeing = sum(row["agrees"] for row in rows)
    required = {"held_speeds_5b": 35, "held_speeds_fig9_d": 39}[name]
    assert agreeing >= required, [(row["outcome"], row["outcome_predicted"], row["omega_settled"],
                                   row["omega_predicted"]) for row in rows if not row["agrees"]]
    captured = [row for row in rows
                if row["agrees"] and row["captured_predicted"] and row["outcome"] != "unsynchronized"]
    assert captured and all(abs(row["omega_predicted"] - row["omega_settled"]) <= 1.0 for row in captured)


def test_held_outcome_names_the_capture_and_the_resonance():
    """held.held_outcome against outcomes of the held-speed studies' simulations (60 s, vibsync-sweep): row 5b held
    at 135 rad/s from alpha ~ 0 is captured in the undesired state below the Psi resonance at 131.98 rad/s (its
    free speed 134.9); fig9_d at 46.28 below its x resonance at 42.88 rad/s; row 5b at 121.5 holds the desired
    state at its free speed; fig9_d at 60.38, where the undesired state's orbit has a growing Floquet multiplier,
    swings (1.7 rad peak to peak) at 59.7 rad/s: not a held state."""
    row_5b, fig9_d = load_preset("table1_5b_7c"), load_preset("fig9_d")
    captured = held.held_outcome(row_5b, 135.0, 0.05)
    assert captured.state == "undesired" and captured.captured and captured.omega == pytest.approx(131.98, abs=0.5)
    assert drivability.free_speed(row_5b, 135.0) == pytest.approx(134.94, abs=0.02)
    low = held.held_outcome(fig9_d, 46.28, 3.09)
    assert (low.state, low.captured) == ("undesired", True) and low.omega == pytest.approx(42.88, abs=0.5)
    free = held.held_outcome(row_5b, 121.54, 0.05)
    assert (free.state, free.captured) == ("desired", False)
    assert free.omega == pytest.approx(float(drivability.free_speed(row_5b, 121.54)), abs=0.05)
    resonance = held.held_outcome(fig9_d, 60.38, 0.05)
    assert resonance.state == "unsynchronized" and resonance.omega == pytest.approx(59.7, abs=0.5)
    assert [state for state, _ in resonance.route] == ["undesired", "unsynchronized"]   # the lock is lost there


@pytest.mark.slow
@pytest.mark.parametrize("name, speed, state, motion", [("held_speeds_5b", 104.23, "undesired", "captured"),
                                                       ("held_speeds_5b", 121.54, "desired", "held"),
                                                       ("held_speeds_fig9_d", 61.67, "unsynchronized", "oscillating")])
def test_the_estimator_says_what_the_rotors_do(name, speed, state, motion):
    """Issue 18 §3 on the simulation (per-sample path, 60 s held from alpha ~ 0 on the orbit): row 5b at 104.2 rad/s
    is captured in the undesired state at ~97 (mean of a speed that swings through the x resonance), at 121.5
    held desired; fig9_d at 61.7 swings in its combination resonance without slipping."""
    study = sweep.load_study(name)
    run = next(r for r in study.runs if abs(dict(r.values)["speed"] - speed) < 0.05
               and dict(r.values)["alpha0"] < 1.0 and dict(r.values)["body"] == "orbit")
    statuses = []
    run_scenario_per_sample(parse_scenario(run.scenario, name="held", base_dir=Path(run.base_dir)),
                            [lambda sample, status: statuses.append(status)])
    assert (statuses[-1].state, statuses[-1].motion) == (state, motion)
