"""The drive data the paper leaves out against Fig. 7 and Fig. 9 A: the table of docs/drive.md.

Each row overrides the shipped presets' motor, inverter ramp and rotor inertia and runs
  * Fig. 7 (row 5b, xi = 0.01): the state at 50 Hz before the ramp and the switches on the way
    down (paper: desired; ~140, ~130, ~100 rad/s), and
  * Fig. 9 A (soft suspension): when and at which dM synchronism is lost (paper: 0.6 N m, 80-90 s),
and prints the slip stiffness D of one motor and the slip period that the overdamped phase
equation D dDelta/dt = dM - M_s sin(Delta) predicts at dM = 0.6 N m (M_s: eq 4.2 in general form
with that drive at 50 Hz, analysis.general_sync_moment_branches): T = 2 pi D / sqrt(dM^2 - M_s^2).
Every row overrides J_w, the motor and the ramp, so it does not matter that fig9_a ships the Fig. 9
drive (docs/drive.md, "Two drives").

Usage: python tools/drive_study.py [--asymmetry-at T]   (about 15 s on two cores)

--asymmetry-at T switches Fig. 7's 0.02 N m motor asymmetry on at T [s] instead of t = 0, so
that the rotors start up exactly alike (docs/drive.md, "a symmetric start-up").
"""
from __future__ import annotations

import argparse
import copy
import functools
import math
import sys
from multiprocessing import Pool
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vibsync_ros.model import analysis  # noqa: E402
from vibsync_ros.runner import locked_switches, run_scenario  # noqa: E402
from vibsync_ros.scenario import parse_scenario, scenarios_dir  # noqa: E402

CASE_A_LOAD = 0.6            # [N m] the step during which the paper's case A is lost

# (rated slip s_n, J_w [kg m^2], breakdown ratio M_k/M_n, inverter ramp_up [rad/s^2])
DRIVES = [(s_n, j_w, 2.5, 31.4) for s_n in (0.005, 0.01, 0.02, 0.03, 0.05) for j_w in (0.02, 0.05, 0.1)] + \
         [(0.02, 0.05, 3.5, 157.0), (0.05, 0.05, 3.5, 157.0)]


def slip_stiffness(parameters) -> float:
    """dM_el/d(omega) at synchronism of the Kloss curve [N m s/rad] (drive.py): 2 M_k / (s_k omega_base)."""
    motor = parameters.motor
    return 2.0 * motor.breakdown_torque / (motor.breakdown_slip * parameters.omega_base)


def run(name: str, drive: tuple, asymmetry_at: float | None = None) -> tuple[dict, object]:
    """The scenario ``name`` with ``drive``: its summary (with the ramp start added) and its parameters."""
    rated_slip, j_w, breakdown_ratio, ramp_up = drive
    path = scenarios_dir() / f"{name}.yaml"
    data = yaml.safe_load(path.read_text())
    if asymmetry_at is not None and name == "fig7":
        data["loads"]["delta_m_load"][0]["t"] = asymmetry_at
    overrides = copy.deepcopy(data.get("overrides", {}))
    overrides.setdefault("motor", {}).update(rated_slip=rated_slip, breakdown_torque_ratio=breakdown_ratio)
    overrides.setdefault("inverter", {}).update(ramp_up=ramp_up)
    overrides.setdefault("conveyor", {}).update(J_w=j_w, J_xy=j_w / 2)
    data["overrides"] = overrides
    scenario = parse_scenario(data, name=name, base_dir=path.parent)
    summary = run_scenario(scenario).as_dict()
    summary["ramp_start"] = scenario.setpoint.segments[-1].start
    return summary, scenario.parameters


def fig7_cell(summary: dict) -> str:
    before = [c["to"] for c in summary["state_changes"] if c["t"] < summary["ramp_start"]]
    switches = locked_switches(summary, after=summary["ramp_start"])
    at_50_hz = before[-1] if before else "starting"
    return f"{at_50_hz}; " + (", ".join(f"{w:.1f} → {to}" for w, _, to in switches) or "no switch")


def fig9_cell(summary: dict) -> str:
    lost = summary["synchronism_lost"]
    return f"lost at {lost['t']:.1f} s, {lost['delta_m_load']:.1f} N m" if lost else "carried"


def row(drive: tuple, asymmetry_at: float | None = None) -> str:
    rated_slip, j_w, breakdown_ratio, ramp_up = drive
    fig7, _ = run("fig7", drive, asymmetry_at)
    fig9, parameters = run("fig9_a", drive)
    d = slip_stiffness(parameters)
    m_s = float(analysis.general_sync_moment_branches(parameters, parameters.omega_base, damping=True).desired_max)
    period = 2 * math.pi * d / math.sqrt(CASE_A_LOAD ** 2 - m_s ** 2)
    return (f"| {rated_slip:g} | {j_w:g} | {breakdown_ratio:g} | {ramp_up:g} | {d:.3f} | {period:.0f} | "
            f"{fig7_cell(fig7)} | {fig9_cell(fig9)} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--asymmetry-at", type=float, metavar="T", help="Fig. 7's motor asymmetry from T [s]")
    asymmetry_at = parser.parse_args().asymmetry_at
    print("| s_n | J_w [kg m²] | M_k/M_n | ramp up [rad/s²] | D [N m s/rad] | slip period at 0.6 N m [s] "
          "| Fig. 7: at 50 Hz; switches [rad/s] | Fig. 9 A |")
    print("|---|---|---|---|---|---|---|---|")
    with Pool(2) as pool:
        for line in pool.imap(functools.partial(row, asymmetry_at=asymmetry_at), DRIVES):
            print(line, flush=True)


if __name__ == "__main__":
    main()
