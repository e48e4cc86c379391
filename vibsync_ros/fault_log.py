"""The faults of a run for its JSON summary: every change a fault step makes, what the analysis predicts
at it, and what followed (runner.RunSummary feeds it on both paths, with the same numbers).

One record per changed value (a step that sets both rotors' supply but changes only rotor 2's gives
one record)::

    {"t": 20.0, "kind": "motor_supply", "rotor": 2, "value": false, "from": true,
     "active": ["motor_supply[2] = false"],                        # FaultParameters.active() after it
     "at": {"state": "desired", "omega1": ..., "omega2": ..., "alpha": ..., "slip_count": 0},
     "prediction": {"kind": "maintenance", "rotor": 2, "expected": "in step", "out_of_step_after": null,
                    "margin": 1.20, "margin_bearing_loss": 0.0076, "horizon": 8.0,
                    "static_margin": 1.57, "omega": 156.98},
     "followed": {"until": 40.0, "state": "desired", "in_step": true, "slips": 0, "out_of_step_t": null,
                  "ran_down_t": [null, null], "lowest_omega": [...], "end": {...}, "state_changes": [...]}}

``t`` is the time of the output sample at which the step took effect (its first at or after the
step's time). The prediction is for a pair held in step. "expected", "out_of_step_after" [s] and
"margin" come from the look-ahead (lookahead.outlook: the model run ``horizon`` seconds ahead from
the state at the step with the new faults and the inputs then): "in step" when alpha does not move
a full turn within the horizon; "margin" [N m] is the extra resistance the change still survives,
an extra bearing loss "margin_bearing_loss" [N m s/rad] on the rotor: the one whose motor is
without supply (kind "maintenance"), else the one that needs more (kind "synchronization"). The
analysis' averaged figure stays as "static_margin" (analysis.fault_margin at the estimator's mean
rotor speed "omega"), labelled static: it assumes the rotor reaches the held orbit, which a sudden
trip need not (docs/predictions.md). Kind "none" (with the reason) when the pair is not held in a
state at the step, or both motors are off. ``followed`` covers the time to the next step or the
end: the state then, the slips (full turns of alpha) and the first one's time, when each rotor
fell below half its speed at the step (ran down), the slips until the first did (after that alpha
turns with the running rotor: those are no slips of a pair), its lowest speed, and the state changes.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .messages import HELD_STATES
from .model import analysis, lookahead
from .model import equations as eq
from .model.parameters import FaultParameters, Parameters

RAN_DOWN_FRACTION = 0.5
"""A rotor has run down when its speed falls below this fraction of its speed at the fault step."""
TURNING_SPEED = 5.0
"""[rad/s] only a rotor faster than this at the step can run down (estimator.STOPPED_SPEED)."""


def changes(before: FaultParameters, after: FaultParameters) -> list[tuple[str, int, object, object]]:
    """(field, rotor 1 or 2, value, previous value) of every value that differs."""
    found = []
    for f in dataclasses.fields(FaultParameters):
        for rotor, (old, new) in enumerate(zip(getattr(before, f.name), getattr(after, f.name)), start=1):
            if old != new:
                found.append((f.name, rotor, new, old))
    return found


def _value(value):
    return value if isinstance(value, bool) else float(f"{value:.12g}")


class FaultLog:
    """The records of a run's fault steps (module docstring); fed the rows that follow each step."""

    def __init__(self):
        self.records: list[dict] = []
        self._following: _Following | None = None

    def add(self, t: float, before: Parameters, after: Parameters, at: dict, rotor_loads,
            snapshot: lookahead.Snapshot) -> None:
        """A fault step applied at t [s], the pair as ``at`` (t, omega1, omega2, alpha, state, slip_count, omega)
        and the model as ``snapshot`` (with the inputs from then on)."""
        if self._following is not None:
            self._following.close(t, at)
        prediction = _prediction(after, at, rotor_loads, snapshot)
        state = {key: at[key] for key in ("state", "omega1", "omega2", "alpha")}
        state = {key: value if key == "state" else float(value) for key, value in state.items()}
        state["slip_count"] = int(at["slip_count"])
        records = [{"t": round(float(t), 9), "kind": kind, "rotor": rotor, "value": _value(value),
                    "from": _value(previous), "active": list(after.faults.active()), "at": state,
                    "prediction": prediction}
                   for kind, rotor, value, previous in changes(before.faults, after.faults)]
        self.records.extend(records)
        self._following = _Following(records, at)

    def observe(self, t: np.ndarray, omega1: np.ndarray, omega2: np.ndarray, slip_count: np.ndarray) -> None:
        """Rows after the last step (arrays of equal length)."""
        if self._following is not None:
            self._following.observe(t, np.column_stack([omega1, omega2]), slip_count)

    def as_list(self, final: dict | None, state_changes: list[dict]) -> list[dict]:
        """The records, the last step's ``followed`` up to ``final`` (the run's last row)."""
        if self._following is not None and final is not None:
            self._following.close(final["t"], final)
        for record in self.records:
            followed = record["followed"]
            followed["state_changes"] = [change for change in state_changes
                                         if record["t"] < change["t"] <= followed["until"]]
        return self.records


class _Following:
    """What followed one fault step, for the records of its changes."""

    def __init__(self, records: list[dict], at: dict):
        self.records = records
        self.start = np.array([at["omega1"], at["omega2"]], float)
        self.slips = int(at["slip_count"])
        self.lowest = self.start.copy()
        self.out_of_step_t: float | None = None
        self.ran_down_t: list[float | None] = [None, None]
        self.slips_until_ran_down: int | None = None
        for record in records:
            record["followed"] = {}

    def observe(self, t: np.ndarray, speeds: np.ndarray, slip_count: np.ndarray) -> None:
        if not len(t):
            return
        self.lowest = np.minimum(self.lowest, speeds.min(axis=0))
        if self.out_of_step_t is None:
            slipped = np.flatnonzero(slip_count > self.slips)
            if slipped.size:
                self.out_of_step_t = round(float(t[slipped[0]]), 9)
        for rotor in range(2):
            if self.ran_down_t[rotor] is None and self.start[rotor] > TURNING_SPEED:
                down = np.flatnonzero(speeds[:, rotor] < RAN_DOWN_FRACTION * self.start[rotor])
                if down.size:
                    self.ran_down_t[rotor] = round(float(t[down[0]]), 9)
                    if self.slips_until_ran_down is None:
                        self.slips_until_ran_down = int(slip_count[down[0]]) - self.slips

    def close(self, t: float, last: dict) -> None:
        """The step's ``followed`` up to t [s], with ``last`` the pair then (as FaultLog.add's ``at``)."""
        slips = int(last["slip_count"]) - self.slips
        followed = {"until": round(float(t), 9), "state": last["state"],
                    "in_step": slips == 0 and last["state"] in HELD_STATES, "slips": slips,
                    "out_of_step_t": self.out_of_step_t, "ran_down_t": list(self.ran_down_t),
                    "slips_until_ran_down": self.slips_until_ran_down,
                    "lowest_omega": self.lowest.tolist(),
                    "end": {"omega1": float(last["omega1"]), "omega2": float(last["omega2"]),
                            "alpha": float(last["alpha"])}}
        for record in self.records:
            record["followed"] = dict(followed)


def _prediction(parameters: Parameters, at: dict, rotor_loads, snapshot: lookahead.Snapshot) -> dict:
    """The look-ahead's outcome and margin for the pair as it is at the step, and the static margin (see the
    module docstring)."""
    omega = float(at["omega"])
    if at["state"] not in HELD_STATES:
        return {"kind": "none", "reason": f"the pair is {at['state']} at the step, not held in a synchronous state"}
    kind, static = analysis.fault_margin(parameters, omega, rotor_loads, at["state"])
    if kind == "none":
        return {"kind": "none", "reason": "both motors are without supply: the pair runs down"}
    tripped = [rotor for rotor, supplied in enumerate(parameters.faults.motor_supply, start=1) if not supplied]
    rotor = tripped[0] if tripped else 1 if analysis.synchronization_need(parameters, omega, rotor_loads) > 0 else 2
    ahead = lookahead.outlook(snapshot, eq.pack(parameters), rotor)
    return {"kind": kind, "rotor": rotor, "expected": "in step" if ahead.in_step else "out of step",
            "out_of_step_after": _seconds(ahead.out_of_step_after), "margin": ahead.margin,
            "margin_bearing_loss": ahead.margin_bearing_loss, "horizon": ahead.horizon,
            "static_margin": static if math.isfinite(static) else None, "omega": omega}


def _seconds(value: float) -> float | None:
    """A time [s] for the JSON: None when it did not happen (inf) or is unknown (nan)."""
    return round(value, 9) if math.isfinite(value) else None
