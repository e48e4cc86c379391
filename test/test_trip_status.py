"""Issue 18 §4-6 over real DDS: the live twin (its real entry point) never gives a tripped rotor a positive
maintenance margin in its text while that rotor slips, and while it is held the margin it gives is the look-ahead's;
its forecast names the end of the start-up before it comes.

Motor 2 loses its supply at 50 Hz (row 5b): rotor 2 is kept in step through the trough, the status gives the
look-ahead's maintenance margin (+1.2 N m) beside the static one (+1.57 N m). Then rotor 2 also loses 0.012 N m s/rad
to its bearing: it falls out of step and runs down; from that change on no status text has a positive maintenance
margin, and every status not held says the rotor is out of step.
"""
from __future__ import annotations

import re

import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue

HELD = ("desired", "undesired")
POSITIVE_MARGIN = re.compile(r"maintenance margin \+")


def _parameter(name: str, kind: int, field: str, values) -> Parameter:
    return Parameter(name=name, value=ParameterValue(type=kind, **{field: list(values)}))


def _statuses_from(twin, condition, timeout: float = 60.0) -> tuple[int, dict]:
    """(index, status) of the first synchronization status that meets ``condition``, waiting for it."""
    def found():
        statuses = twin.statuses("synchronization")
        return next(((i, s) for i, s in enumerate(statuses) if condition(s)), None)
    return twin.probe.spin_until(found, timeout, "the status")


def test_a_tripped_rotor_that_slips_has_no_positive_margin_in_the_text(dds, tmp_path):
    twin = dds.twin(tmp_path, ["-p", "real_time_factor:=5.0", "-p", "forecast_period:=1.0"])
    try:
        twin.wait_for_state("desired", 60.0)
        supply = _parameter("faults.motor_supply", ParameterType.PARAMETER_BOOL_ARRAY, "bool_array_value",
                            [True, False])
        assert twin.probe.set_parameters(supply)[0].successful
        _, kept = _statuses_from(twin, lambda s: s["maintenance_margin_nm"] != "none")
        assert kept["state"] == "desired" and kept["tripped_rotor"] == "in step"
        assert float(kept["maintenance_margin_nm"]) == pytest.approx(1.2, abs=0.1)   # at the speed of that moment
        assert float(kept["static_maintenance_margin_nm"]) == pytest.approx(1.57, abs=0.05)
        assert re.search(r"\(rotor 2 kept in step through the trough: maintenance margin \+1\.\d+ N m by "
                         r"look-ahead, static \+1\.5\d N m\)$", kept["message"]), kept["message"]
        loss = _parameter("faults.bearing_loss", ParameterType.PARAMETER_DOUBLE_ARRAY, "double_array_value",
                          [0.0, 0.012])
        assert twin.probe.set_parameters(loss)[0].successful
        start, _ = _statuses_from(twin, lambda s: "bearing_loss[2]" in s["active_faults"])
        _, slipped = _statuses_from(twin, lambda s: "bearing_loss[2]" in s["active_faults"]
                                    and int(s["slip_count"]) >= int(kept["slip_count"]) + 3)
        after = twin.statuses("synchronization")[start:]
        print("\n".join(f"{s['sim_time_s']} {s['state']} {s['slip_count']}: {s['message']}" for s in after))
        assert not any(POSITIVE_MARGIN.search(s["message"]) for s in after)
        unheld = [s for s in after if s["state"] not in HELD]
        assert unheld and slipped in unheld
        for status in unheld:
            assert status["message"].endswith("(rotor 2 out of step: the trough does not keep it)"), status["message"]
            assert status["tripped_rotor"] == "out of step" and status["maintenance_margin_nm"] == "none"
    finally:
        twin.stop()


def test_the_forecast_names_the_end_of_the_start_up_before_it_comes(dds, tmp_path):
    """From rest to 50 Hz: while starting, the status WARNs with the forecast change to desired and its time; once
    desired, the forecast sees no change and the healthy twin gives both motors' sudden-trip margins (~1.2 N m)."""
    twin = dds.twin(tmp_path, ["-p", "real_time_factor:=2.0", "-p", "forecast_period:=1.0"])
    try:
        _, ahead = _statuses_from(twin, lambda s: s["state"] == "starting" and s["next_state"] == "desired")
        assert re.search(r"^starting; forecast: desired in \d", ahead["message"]), ahead["message"]
        forecast_at = float(ahead["sim_time_s"]) + float(ahead["next_change_in_s"])
        _, desired = _statuses_from(twin, lambda s: s["state"] == "desired")
        assert float(desired["sim_time_s"]) == pytest.approx(forecast_at, abs=1.5)
        _, held = _statuses_from(twin, lambda s: s["state"] == "desired" and s["trip_margin_2_nm"] != "none"
                                 and s["forecast_state"] == "desired")
        assert held["next_state"] == "none" and "forecast" not in held["message"]
        assert float(held["trip_margin_1_nm"]) == pytest.approx(1.2, abs=0.1)
        assert float(held["trip_margin_2_nm"]) == pytest.approx(1.2, abs=0.1)
    finally:
        twin.stop()
