"""Held speeds (issue 18 §1-3): drivability.held_outcome against what the simulation does, on a quarter of the
held-speed studies (config/sweeps/held_speeds_5b.yaml, held_speeds_fig9_d.yaml; vibsync-sweep runs them whole)."""
import pytest

from vibsync_ros import sweep


@pytest.mark.slow
@pytest.mark.parametrize("name", ["held_speeds_5b", "held_speeds_fig9_d"])
def test_the_held_outcome_is_predicted(name):
    """Every 4th run (10 speeds x 2 phases x 2 body starts, 60 s each): the prediction (state, and the speed where
    it is captured, within 1 rad/s) agrees with the simulated outcome in at least 80 % of the runs (whole studies:
    137 of 160 and 149 of 160, docs/model.md "Held speeds" lists the rest), and no run is still starting."""
    study = sweep.load_study(name)
    rows = [sweep.run_point(run) for run in study.runs if run.index % 4 == 0]
    assert len(rows) == 40
    assert not [row for row in rows if row["state"] == "starting"]
    agreeing = sum(row["agrees"] for row in rows)
    assert agreeing >= 32, [(row["outcome"], row["outcome_predicted"], row["omega_settled"], row["omega_predicted"])
                            for row in rows if not row["agrees"]]
    captured = [row for row in rows
                if row["agrees"] and row["captured_predicted"] and row["outcome"] != "unsynchronized"]
    assert captured and all(abs(row["omega_predicted"] - row["omega_settled"]) <= 1.0 for row in captured)
