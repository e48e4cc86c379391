"""The words of the live view (rerun_logger): the Status panel, the events, the recent-events panel.

Pure functions of numbers and strings, so that what an engineer reads is tested as text. The
panel leads with the state (the word: the 3D trough and the alpha trace carry the state's colour,
live_view.STATE_COLORS), then the rotor speeds each, the load against the
synchronizing moment and the margin where they mean something (the desired state: eq 4.2, 4.3),
the active faults with the analysis' maintenance margin, and c of Table 2 with its thresholds.
Only characters of VIEWER_CHARACTERS: a glyph missing from the viewer's font (Inter) makes the
Rerun 0.41 viewer panic.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .messages import HELD_STATES
from .model.analysis import C_FACTORS

VIEWER_CHARACTERS = frozenset(map(chr, range(32, 127))) | set("\nαδπφωΔΨ→−–—·°×")
"""What the texts may hold: ASCII and the symbols seen drawn by the viewer."""
STATE_MEANINGS = {"starting": "the rotors run up", "desired": "α = π: the forces add along the trough",
                  "undesired": "α = 0: the forces add across the trough",
                  "unsynchronized": "α slips: no common phase"}
RECENT_EVENTS = 8
"""Events in the recent-events panel (the newest first, none after the time shown)."""


@dataclass(frozen=True)
class PanelValues:
    """What the Status panel shows at one time (SI: s, rad/s, rad, N m)."""

    t: float                        # model time
    segment: int                    # 1, then one more after each reset
    omega1: float
    omega2: float
    setpoint: float
    state: str
    predicted_state: str
    phase_lag: float
    delta_m_load: float
    m_sync_max: float
    margin: float
    slip_count: int
    c_factor: float
    machine_class: str
    nearest_transition: float
    faults: tuple = ()              # FaultParameters.active() strings
    maintenance_margin: float = math.nan        # the look-ahead's (nan: pending, or no tripped rotor in step)
    static_maintenance_margin: float = math.nan  # the analysis' averaged figure
    pole_pairs: int = 0             # p of f = omega_s p / (2 pi): the setpoint in Hz beside rad/s (0: not shown)


def number(value, form: str, unit: str = "") -> str:
    """``value`` in ``form`` with its unit, or an em dash where it is not a finite number."""
    if value is None or not math.isfinite(float(value)):
        return "—"
    return f"{float(value):{form}}" + (f" {unit}" if unit else "")


def status_markdown(v: PanelValues) -> str:
    """The Status panel (markdown)."""
    held = v.state == "desired"
    segment = f" · segment {v.segment} (after a reset)" if v.segment > 1 else ""
    lines = [f"**{v.state.upper()}**: {STATE_MEANINGS.get(v.state, '')}", "",
             f"predicted at this speed: **{v.predicted_state}**, next change at "
             f"{number(v.nearest_transition, '.1f', 'rad/s')} · t = {v.t:.1f} s{segment}", "",
             "| ω1 | ω2 | setpoint ω_s | load ΔM | M_sync,max (eq 4.2) | margin | phase lag δ | slips |",
             "|---|---|---|---|---|---|---|---|",
             f"| {number(v.omega1, '.1f', 'rad/s')} | {number(v.omega2, '.1f', 'rad/s')} "
             f"| {number(v.setpoint, '.1f', 'rad/s')}{_hz(v.setpoint, v.pole_pairs)} "
             f"| {number(v.delta_m_load, '+.2f', 'N m')} "
             f"| {number(v.m_sync_max, '.2f', 'N m')} | {number(v.margin if held else None, '+.2f', 'N m')} "
             f"| {number(math.degrees(v.phase_lag) if held else None, '+.1f', '°')} | {v.slip_count} |", ""]
    if v.faults:
        lines.append(f"**FAULT: {', '.join(v.faults)}**"
                     + _maintenance(v.maintenance_margin, v.static_maintenance_margin, v.state))
    else:
        lines.append("No fault active.")
    lines += ["", _c_line(v.c_factor, v.machine_class)]
    if not held:
        lines += ["", "(margin and δ: only while the desired state is held)"]
    return "\n".join(lines) + "\n"


def _hz(omega_s: float, pole_pairs: int) -> str:
    """" (50.0 Hz)": the inverter frequency of a synchronous speed, so that Hz typed as rad/s shows."""
    if not pole_pairs or not math.isfinite(omega_s):
        return ""
    return f" ({omega_s * pole_pairs / (2.0 * math.pi):.1f} Hz)"


def _maintenance(margin: float, static: float, state: str) -> str:
    """The tripped rotor's outlook: the look-ahead's margin (the extra resistance a sudden trip survives), the
    static one labelled as such; none while the rotor is out of step (no text says the trough keeps it then)."""
    if not (math.isfinite(margin) or math.isfinite(static)):
        return ""
    if state not in HELD_STATES:
        return " · the tripped rotor is out of step: the trough does not keep it"
    static_text = f"static {static:+.2f} N m" if math.isfinite(static) else "no static margin"
    if not math.isfinite(margin):
        return f" · maintenance margin: look-ahead pending ({static_text})"
    verdict = "the tripped rotor is kept in step through the trough" if margin > 0 else \
        "the tripped rotor runs down"
    return f" · maintenance margin {margin:+.2f} N m by look-ahead ({static_text}): {verdict}"


def _c_line(c: float, machine_class: str) -> str:
    thresholds = ", ".join(f"{name}s at least {low:g}" for name, (low, _) in sorted(C_FACTORS.items(),
                                                                            key=lambda item: -item[1][0]))
    met = f"meets the {machine_class} class" if machine_class != "none" else "meets no class"
    return f"c = M_sync,max / M_n = {number(c, '.2f')} at this speed: {met} (Table 2: {thresholds})"


def state_change_text(before: str, after: str, omega: float, delta_m_load: float,
                      m_sync_max: float) -> str:
    return (f"{before} → {after} at {omega:.1f} rad/s; ΔM {delta_m_load:+.2f} N m, M_sync,max "
            f"{number(m_sync_max, '.2f', 'N m')}")


def slip_text(first: int, last: int, omega: float, delta_m_load: float, m_sync_max: float) -> str:
    slips = f"slip {last}" if first == last else f"slips {first}–{last}"
    return (f"{slips} at {omega:.1f} rad/s: ΔM {delta_m_load:+.2f} N m against M_sync,max "
            f"{number(m_sync_max, '.2f', 'N m')}")


def fault_text(active: tuple, maintenance_margin: float, static_margin: float = math.nan,
               state: str = "desired") -> str:
    if not active:
        return "faults cleared: both motors supplied, no fault active"
    return f"fault: {', '.join(active)}" + _maintenance(maintenance_margin, static_margin, state)


def recent_markdown(events) -> str:
    """The recent-events panel: (model t, segment, level, text) newest first; the segment named after a reset."""
    if not events:
        return "No events yet.\n"
    last_segment = events[-1][1]

    def line(t, segment, level, text):
        where = f" (segment {segment})" if segment != last_segment or segment > 1 else ""
        return f"- `{t:8.2f} s`{where} {'**' + level + '**' if level != 'INFO' else level}: {text}"

    return "\n".join(line(*event) for event in reversed(events)) + "\n"
