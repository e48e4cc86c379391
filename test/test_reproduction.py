"""The paper's figures reproduced by the full model: each test cites its figure and its number.

The runs are the shipped scenarios (config/scenarios/) through ``runner.run_scenario``, the
same path as ``vibsync-sim``; the synchronization state is the estimator's. The long ones
(Fig. 7, 8, 9: 175-150 s of simulated time each) are marked slow. docs/reproduction.md
lists the paper's value next to the twin's for every test here.
"""
import functools
import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from vibsync_ros.model import analysis
from vibsync_ros.model.batch import ROW
from vibsync_ros.model.estimator import STATES
from vibsync_ros.model.parameters import load_preset
from vibsync_ros.runner import locked_switches, run_scenario
from vibsync_ros.scenario import load_scenario, parse_scenario, scenarios_dir


class Trace:
    """Observer keeping the columns the tests need (one row per output sample)."""

    NAMES = ("t", "phi1", "alpha", "x_c", "y_c", "psi", "delta_m_load")

    def __init__(self):
        self.blocks = []

    def __call__(self, rows):
        self.blocks.append(rows)

    def columns(self) -> dict:
        rows = np.concatenate(self.blocks)
        columns = {name: rows[:, getattr(ROW, name)] for name in self.NAMES}
        columns["omega"] = 0.5 * (rows[:, ROW.omega1] + rows[:, ROW.omega2])   # mean rotor speed
        columns["state"] = np.array(STATES)[rows[:, ROW.state].astype(int)]
        return columns


def run(scenario):
    trace = Trace()
    summary = run_scenario(scenario, [trace]).as_dict()
    return summary, trace.columns()


@functools.lru_cache(maxsize=None)
def run_shipped(name: str, decimation: int | None = None):
    """A shipped scenario's summary and trace, run once per test session."""
    return run(load_scenario(name).replace(decimation=decimation))


def wrap(angle):
    return np.remainder(np.asarray(angle) + math.pi, 2 * math.pi) - math.pi


def circular_mean(angles) -> float:
    return float(np.angle(np.mean(np.exp(1j * np.asarray(angles)))))


def last_seconds(trace: dict, seconds: float) -> np.ndarray:
    return trace["t"] >= trace["t"][-1] - seconds


# --- Fig. 4: steady state against eq 2.15 ------------------------------------------------

FIG4_ALPHA = -2.44  # [rad] Fig. 4 caption, dM = 0.5 N m


def test_fig4_settled_phase_difference():
    """Fig. 4: with dM = 0.5 N m the vibrators settle at alpha = -2.44 rad (within 0.03 rad)."""
    _, trace = run_shipped("fig4", decimation=2)
    alpha = circular_mean(trace["alpha"][last_seconds(trace, 5.0)])
    print(f"Fig. 4: settled alpha = {alpha:.4f} rad (paper {FIG4_ALPHA})")
    assert abs(wrap(alpha - FIG4_ALPHA)) < 0.03


def harmonic_amplitude(values: np.ndarray, phase: np.ndarray) -> complex:
    """Complex amplitude A of values ~ Re[A exp(i phase)] over whole revolutions of ``phase``."""
    whole = phase >= phase[-1] - 2 * math.pi * math.floor((phase[-1] - phase[0]) / (2 * math.pi))
    return complex(2.0 * np.mean(values[whole] * np.exp(-1j * phase[whole])))


def test_fig4_amplitudes_match_eq_2_15():
    """Fig. 4: the full model's steady amplitudes of x_C, y_C, Psi equal eq 2.15 within 1 %."""
    _, trace = run_shipped("fig4", decimation=2)
    window = last_seconds(trace, 2.0)
    parameters = load_scenario("fig4").parameters
    omega = float(np.mean(trace["omega"][window]))
    alpha = circular_mean(trace["alpha"][window])
    expected = analysis.steady_state_amplitudes(parameters, omega, alpha, damping=True)
    for index, name in enumerate(("x_c", "y_c", "psi")):
        simulated = harmonic_amplitude(trace[name][window], trace["phi1"][window])
        print(f"Fig. 4: |A_{name}| full model {abs(simulated):.5g}, eq 2.15 {abs(expected[index]):.5g}")
        assert abs(simulated) == pytest.approx(abs(expected[index]), rel=0.01)


# --- Fig. 5: where the desired state is stable -------------------------------------------

FIG7_SWITCH_SPEEDS = (140.0, 130.0, 100.0)  # [rad/s] Fig. 7 text, on the way down


def test_fig5_sign_changes_of_G():
    """Fig. 5: with k_x five times higher (5b) the undesired ranges move up to the working point.

    Fig. 5b's sign changes above the suspension's y resonance are the speeds where Fig. 7
    switches (about 100, 130, 140 rad/s); Fig. 5a (the scan's plot is unreadable) changes
    sign only far below the working point, and both are desired at 50 Hz.
    """
    preset_a, preset_b = load_preset("table1_5a_7b_7d"), load_preset("table1_5b_7c")
    changes_b = analysis.transition_speeds(preset_b)
    changes_a = analysis.transition_speeds(preset_a)
    print(f"Fig. 5: sign changes of G, 5a {np.round(changes_a, 1)}, 5b {np.round(changes_b, 1)} rad/s")
    upper_b = sorted(changes_b[changes_b > 50.0], reverse=True)
    assert len(upper_b) == 3
    for speed, paper in zip(upper_b, FIG7_SWITCH_SPEEDS):
        assert speed == pytest.approx(paper, rel=0.05)
    assert changes_a.max() < 0.5 * 157.08
    for parameters in (preset_a, preset_b):
        assert analysis.predicted_state(parameters, 157.08) == "desired"


FIXED_SPEED_DRIVE = {"motor": {"rated_torque": 20.0, "rated_slip": 0.1, "breakdown_torque_ratio": 2.5}}
"""eq 2.13 (and the Blekhman criterion 3.1) assume constant rotor speeds. A drive of 20 N m holds
them within 1 % (the presets' 1 N m motors are pulled into the nearest resonance while alpha
moves from its initial value); its 10 % rated slip keeps the motors' speed-torque slope, which
damps the relative motion of the rotors, small enough for alpha to settle within 30 s."""

FIG5_CASES = [("table1_5a_7b_7d", omega) for omega in (157.08, 100.0, 61.0, 50.0)] + \
             [("table1_5b_7c", omega) for omega in (157.08, 150.0, 133.0, 115.0, 85.0)]


def fixed_speed_scenario(preset: str, omega: float, alpha0: float):
    """Rotors started at omega with alpha = alpha0, inverter held at omega, no load, 30 s."""
    data = {"preset": preset, "overrides": FIXED_SPEED_DRIVE, "duration": 30.0, "decimation": 20,
            "initial": {"phi1": 0.0, "phi2": alpha0, "omega1": omega, "omega2": omega, "omega_s": omega},
            "setpoint": [{"type": "step", "t": 0.0, "omega_s": omega}]}
    return parse_scenario(data, name=f"fig5_{preset}_{omega:g}_{alpha0:g}")


@pytest.mark.parametrize("preset, omega", FIG5_CASES)
def test_fig5_simulation_settles_in_the_predicted_state(preset, omega):
    """Fig. 5, eq 3.4: from several initial phases the full model ends where the sign of G says."""
    for alpha0 in (0.7, 1.6, 2.5, -2.0):
        scenario = fixed_speed_scenario(preset, omega, alpha0)
        summary, trace = run(scenario)
        window = last_seconds(trace, 2.0)
        speed = float(np.mean(trace["omega"][window]))
        predicted = analysis.predicted_state(scenario.parameters, speed)
        alpha = circular_mean(trace["alpha"][window])
        print(f"Fig. 5 {preset} at {speed:.1f} rad/s from alpha0 = {alpha0}: alpha = {alpha:.3f} rad, "
              f"{summary['final']['state']} (G predicts {predicted})")
        assert abs(wrap(alpha - (math.pi if predicted == "desired" else 0.0))) < 0.1
        assert summary["final"]["state"] == predicted


# --- Fig. 7 and 8: the inverter slows the rotors down ------------------------------------

def ramp_start(name: str) -> float:
    return load_scenario(name).setpoint.segments[-1].start


def state_before_ramp(name: str) -> str:
    _, trace = run_shipped(name)
    return str(trace["state"][np.searchsorted(trace["t"], ramp_start(name)) - 1])


@pytest.mark.slow
def test_fig7_switches_near_140_130_100_rad_s():
    """Fig. 7 (xi = 0.01): desired at 157.1 rad/s; undesired below ~140, desired below ~130, undesired below ~100."""
    summary, _ = run_shipped("fig7")
    switches = locked_switches(summary, after=ramp_start("fig7"))
    print(f"Fig. 7: before the ramp {state_before_ramp('fig7')}; switches "
          f"{[(round(w, 1), a, b) for w, a, b in switches]}")
    assert state_before_ramp("fig7") == "desired"
    assert [to for _, _, to in switches] == ["undesired", "desired", "undesired"]
    for (speed, _, _), paper in zip(switches, FIG7_SWITCH_SPEEDS):
        assert speed == pytest.approx(paper, rel=0.05)


@pytest.mark.slow
def test_fig8_more_damping_fewer_switches():
    """Fig. 8 (xi = 0.06): the same ramp passes between the states fewer times than Fig. 7."""
    fig7 = locked_switches(run_shipped("fig7")[0], after=ramp_start("fig7"))
    fig8 = locked_switches(run_shipped("fig8")[0], after=ramp_start("fig8"))
    print(f"Fig. 8: switches {[(round(w, 1), a, b) for w, a, b in fig8]} (Fig. 7: {len(fig7)})")
    assert state_before_ramp("fig8") == "desired"
    assert 1 <= len(fig8) < len(fig7)


# --- Fig. 9: the load staircase of eq 4.5 ------------------------------------------------

LOAD_ON = 30.0  # [s] Fig. 9: the staircase starts


def load_at_loss(case: str) -> float:
    """dM [N m] at which case ``case`` lost synchronism; inf if it carried the whole staircase.

    Each case must be in the desired state at 50 Hz when the load comes on (a start-up captured
    at a resonance would "carry" everything without ever having been synchronized).
    """
    summary, trace = run_shipped(f"fig9_{case}")
    on = np.searchsorted(trace["t"], LOAD_ON) - 1
    assert trace["state"][on] == "desired" and trace["omega"][on] > 150.0, (case, trace["state"][on])
    lost = summary["synchronism_lost"]
    print(f"Fig. 9 case {case.upper()}: " + (f"lost at t = {lost['t']:.1f} s, dM = {lost['delta_m_load']:.2g} N m"
                                             if lost else "carried the whole staircase"))
    return lost["delta_m_load"] if lost else math.inf


@pytest.mark.slow
def test_fig9_case_a_loses_synchronism_at_0_6_n_m():
    """Fig. 9 A (soft suspension): lost while dM = 0.6 N m, between 80 and 90 s (eq 4.3: 0.54 N m; eq 4.2: 0.59)."""
    lost = run_shipped("fig9_a")[0]["synchronism_lost"]
    assert lost is not None
    assert lost["delta_m_load"] == pytest.approx(0.6)
    assert 80.0 <= lost["t"] < 90.0


def fig9_variant(case: str, load_on: float, asymmetry_at: float | None = None, duration: float | None = None):
    """The shipped Fig. 9 scenario with the staircase from ``load_on`` [s] and, optionally, a motor asymmetry
    of 0.02 N m (Fig. 7's) from ``asymmetry_at``; cut at ``duration`` (default: the load comes on)."""
    data = yaml.safe_load((scenarios_dir() / f"fig9_{case}.yaml").read_text())
    program = data["loads"]["delta_m_load"]
    program[0]["t"] = load_on
    if asymmetry_at is not None:
        program.insert(0, {"type": "step", "t": asymmetry_at, "value": 0.02})
    data["duration"] = load_on if duration is None else duration
    return parse_scenario(data, name=f"fig9_{case}_from_{load_on:g}")


@pytest.mark.slow
@pytest.mark.parametrize("case", "abcde")
def test_fig9_desired_at_50_hz_whenever_the_asymmetry_appears(case):
    """Each Fig. 9 case is desired at 50 Hz before its load, whether the staircase (the only asymmetry of the
    Fig. 9 scenarios) starts at 20, 30 or 40 s or a motor asymmetry appears once the rotors are up (4 or 10 s)."""
    for load_on, asymmetry_at in ((20.0, None), (40.0, None), (30.0, 4.0), (30.0, 10.0)):
        summary, trace = run(fig9_variant(case, load_on, asymmetry_at))
        print(f"Fig. 9 {case.upper()}, load from {load_on:g} s, asymmetry from {asymmetry_at}: "
              f"{trace['state'][-1]} at {trace['omega'][-1]:.2f} rad/s")
        assert trace["state"][-1] == "desired" and trace["omega"][-1] > 150.0
        assert summary["synchronism_lost"] is None


@pytest.mark.slow
@pytest.mark.parametrize("load_on", [20.0, 40.0])
def test_fig9_case_a_is_lost_in_its_0_6_n_m_step_whenever_the_load_starts(load_on):
    """Fig. 9 A: the loss falls into the 0.6 N m step (the sixth) wherever the staircase starts."""
    step_start = load_on + 50.0
    summary, _ = run(fig9_variant("a", load_on, duration=step_start + 10.0))
    lost = summary["synchronism_lost"]
    assert lost is not None and lost["delta_m_load"] == pytest.approx(0.6)
    assert step_start <= lost["t"] < step_start + 10.0


@pytest.mark.slow
def test_fig9_stiffer_suspensions_carry_more():
    """Fig. 9 B (ROSTA) carries more than A, C (ROSTA AB D) more than B: a stronger synchronizing bond."""
    a, b, c = (load_at_loss(case) for case in "abc")
    assert a < b < c


@pytest.mark.slow
def test_fig9_lower_synchronization_plane_carries_more():
    """Fig. 9 D, E: the plane below C raises the synchronizing moment (D over B, E over A)."""
    assert load_at_loss("d") > load_at_loss("b")
    assert load_at_loss("e") > load_at_loss("a")


# --- The numbers the docs quote are the runs' numbers ------------------------------------

REPO = Path(__file__).resolve().parents[1]


def unquoted(text: str, speeds) -> list[str]:
    """The speeds [rad/s], written to 0.1 rad/s as the docs write them, that ``text`` does not quote."""
    return [f"{speed:.1f}" for speed in speeds if not re.search(rf"(?<![\d.]){speed:.1f}(?!\d)", text)]


def paragraph(path: str, start: str) -> str:
    """The paragraph of ``path`` (relative to the repository) that begins with ``start``."""
    text = (REPO / path).read_text(encoding="utf-8")
    return text[text.index(start):].split("\n\n")[0]


def table_row(path: str, start: str) -> str:
    text = (REPO / path).read_text(encoding="utf-8")
    return text[text.index("\n" + start):].splitlines()[1]


def test_docs_quote_the_sign_changes_of_g():
    changes = analysis.transition_speeds(load_preset("table1_5b_7c"))
    assert not unquoted(table_row("docs/reproduction.md", "| 5b |"), changes[changes > 50.0])


@pytest.mark.slow
def test_docs_quote_the_fig7_and_fig8_switch_speeds():
    """README (what it shows, the tour's step 1) and docs/reproduction.md quote the speeds the runs give."""
    fig7 = [speed for speed, _, _ in locked_switches(run_shipped("fig7")[0], after=ramp_start("fig7"))]
    fig8 = [speed for speed, _, _ in locked_switches(run_shipped("fig8")[0], after=ramp_start("fig8"))]
    changes = [change["omega"] for change in run_shipped("fig7")[0]["state_changes"]
               if change["t"] > ramp_start("fig7")]
    assert len(fig7) == 3 and len(changes) == 6
    assert not unquoted(paragraph("README.md", "The two rotors are coupled"), fig7)
    assert not unquoted(paragraph("README.md", "Its summary lists every state change"), changes)
    start_up = run_shipped("fig7")[0]["state_changes"][0]
    assert start_up["to"] == "desired" and f"from {start_up['t']:.1f} s" in paragraph("README.md", "Its summary lists")
    assert not unquoted(table_row("docs/reproduction.md", "| 7 |"), fig7)
    assert not unquoted(table_row("docs/reproduction.md", "| 8 |"), fig8)


@pytest.mark.slow
def test_docs_quote_when_fig9_a_and_b_lose_synchronism():
    """docs/reproduction.md's Fig. 9 rows: the time [s] and load [N m] at which cases A and B lost synchronism."""
    for case, row in (("a", "| 9 A |"), ("b", "| 9 B, C |")):
        lost = run_shipped(f"fig9_{case}")[0]["synchronism_lost"]
        text = table_row("docs/reproduction.md", row)
        assert f"lost at {lost['t']:.1f} s" in text and f"{lost['delta_m_load']:.1f} N m" in text, (case, lost, text)
