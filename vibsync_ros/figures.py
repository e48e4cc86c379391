"""Figures like the paper's Figs. 5, 7 and 9, drawn with matplotlib (Agg backend, PNG).

Each ``*_figure`` function returns a matplotlib Figure of FIGURE_SIZE pixels whose lines carry
the input data unchanged (the tests read them back from the Line2D objects); ``save_png``
writes it. Runs come from the CSV that ``vibsync-sim --csv`` writes (``read_run``).
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.patches  # noqa: E402  (after the backend choice)
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .display import PHASE_VIEW, phase_in_view  # noqa: E402
from .model import analysis, stability  # noqa: E402
from .model.parameters import Parameters  # noqa: E402

DPI = 100
FIGURE_SIZE = (1000, 700)        # [px] width, height of every figure
RUN_COLUMNS = ("t", "omega1", "omega2", "alpha", "x_c", "y_c")
"""Columns ``read_run`` needs (of vibsync-sim's CSV: t [s], omega [rad/s], alpha [rad], x_c, y_c [m])."""
UNDESIRED_COLOR = "#f4b6b6"
UNDESIRED_LINE = "#c03030"
UNSTABLE_COLOR = "#fdd9a0"      # map: sgn G > 0, yet the desired state is dynamically unstable
UNDRIVABLE_COLOR = "#c9c3e6"    # map: the statically stable state's orbit needs more than the breakdown torque
RESONANCE_COLOR = "#b9e3c6"     # map: a Floquet multiplier of the stable state's orbit grows (parametric resonance)
TWO_PI = 2.0 * math.pi


def new_figure(rows: int, size_px: tuple[int, int] = FIGURE_SIZE):
    """A figure of ``size_px`` pixels with ``rows`` stacked axes sharing the x axis."""
    figure, axes = plt.subplots(rows, 1, sharex=True, squeeze=False,
                                figsize=(size_px[0] / DPI, size_px[1] / DPI), dpi=DPI)
    return figure, list(axes[:, 0])


def save_png(figure, path: str | Path) -> Path:
    """Write ``figure`` as PNG at its own pixel size (no tight bounding box) and close it."""
    path = Path(path)
    figure.savefig(path, format="png", dpi=DPI)
    plt.close(figure)
    return path


# --- Fig. 5: the synchronization map ---------------------------------------------------------

def sign_of_g(parameters: Parameters, omega: np.ndarray) -> np.ndarray:
    """sgn G over ``omega`` (corrected eq 3.3, analysis.synchronization_function): +1 where the
    desired state alpha = pi is stable, -1 where alpha = 0 is (analysis.py, eq 3.4)."""
    return np.sign(analysis.synchronization_function(parameters, omega))


LABEL_ROWS = (8.0, 20.0)   # heights of the transition labels above the +1 line [points]
LABEL_GAP = 0.05           # least distance between two labels in one row [fraction of the speed axis]


def label_transitions(ax, speeds, top: float) -> None:
    """Dotted lines at the transition speeds, each labelled above the +1 line, in the lowest
    row where it does not overlap its neighbour (close transitions, e.g. 58.1 and 63.7 rad/s)."""
    last_in_row = [-math.inf] * len(LABEL_ROWS)
    for speed in sorted(speeds):
        ax.axvline(speed, color="gray", linestyle=":", linewidth=1)
        row = next((r for r, last in enumerate(last_in_row) if speed - last >= LABEL_GAP * top), None)
        if row is None:                                  # every row is taken here: the least crowded one
            row = int(np.argmin(last_in_row))
        last_in_row[row] = speed
        ax.annotate(f"{speed:.1f}", (speed, 1.0), xytext=(0.0, LABEL_ROWS[row]), textcoords="offset points",
                    ha="center", va="center", fontsize=8, color="dimgray",
                    bbox=dict(boxstyle="round,pad=0.15", facecolor="white", edgecolor="none"))


def sync_map_figure(presets: dict[str, Parameters], omega_max: float | None = None, points: int = 4000):
    """sgn G over the rotor speed, one panel per preset (like Fig. 5); transitions dotted."""
    figure, axes = new_figure(len(presets))
    for ax, (name, parameters) in zip(axes, presets.items()):
        top = parameters.omega_base * 1.05 if omega_max is None else omega_max
        omega = np.linspace(top / points, top, points)
        for start, end in unstable_desired_bands(parameters, top):
            ax.axvspan(start, end, color=UNSTABLE_COLOR, linewidth=0)
        bands = held_bands(parameters, top)
        for kind, color in (("undrivable", UNDRIVABLE_COLOR), ("resonance", RESONANCE_COLOR)):
            for start, end in bands[kind]:
                ax.axvspan(start, end, color=color, linewidth=0)
        ax.plot(omega, sign_of_g(parameters, omega), drawstyle="steps-mid", color="tab:blue", label="sgn G")
        label_transitions(ax, analysis.transition_speeds(parameters, top), top)
        ax.set_ylim(-1.4, 1.75)
        ax.set_yticks([-1, 1], ["−1: α = 0\n(undesired)", "+1: α = π\n(desired)"])
        ax.set_title(f"{name}: k_x = {parameters.conveyor.k_x:.3g} N/m, k_y = {parameters.conveyor.k_y:.3g} N/m, "
                     f"k_Ψ = {parameters.conveyor.k_psi:.3g} N m/rad", fontsize=10)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("rotor speed ω [rad/s]")
    figure.suptitle("Synchronization map: sign of G (corrected eq 3.3) over the speed; "
                    "dotted: transition speeds [rad/s];\n"
                    "orange: G > 0, yet the desired state is dynamically unstable with the preset's drive;\n"
                    "violet: its orbit needs more than the breakdown torque; green: a combination resonance "
                    "(Floquet)", fontsize=10)
    figure.tight_layout()
    return figure


STABILITY_SPEEDS = 400
"""Speeds at which ``unstable_desired_bands`` evaluates the dynamic stability (stability.py)."""


def unstable_desired_bands(parameters: Parameters, omega_max: float) -> list[tuple[float, float]]:
    """Speed intervals in (0, omega_max] where sgn G > 0 (eq 3.4) but the desired state is dynamically unstable
    with the preset's drive (stability.state_stability), to STABILITY_SPEEDS points [rad/s]."""
    omega = np.linspace(omega_max / STABILITY_SPEEDS, omega_max, STABILITY_SPEEDS)
    band = analysis.desired_is_stable(parameters, omega) & ~stability.state_stability(parameters, omega).stable
    edges = list(np.flatnonzero(np.diff(band.astype(np.int8))) + 1)
    starts, ends = [0] + edges, edges + [len(omega) - 1]
    return [(float(omega[a]), float(omega[b])) for a, b in zip(starts, ends) if band[a]]


def held_bands(parameters: Parameters, omega_max: float) -> dict[str, list[tuple[float, float]]]:
    """Speed intervals in (0, omega_max] where the statically stable state is not held [rad/s]: "undrivable" (its
    orbit needs more than the breakdown torque, drivability.py) and "resonance" (a growing Floquet multiplier,
    stability.floquet_growth_table), to STABILITY_SPEEDS points."""
    omega = np.linspace(omega_max / STABILITY_SPEEDS, omega_max, STABILITY_SPEEDS)
    result = stability.stability_map(parameters, omega)
    desired = result.static_sign > 0
    drivable = np.where(desired, result.drivable["desired"], result.drivable["undesired"])
    growth = np.where(desired, result.floquet_growth["desired"], result.floquet_growth["undesired"])
    return {"undrivable": _intervals(omega, ~drivable & (result.static_sign != 0)),
            "resonance": _intervals(omega, growth > 0.0)}


def _intervals(omega: np.ndarray, band: np.ndarray) -> list[tuple[float, float]]:
    """(start, end) of each run of True in ``band`` over ``omega``."""
    edges = list(np.flatnonzero(np.diff(band.astype(np.int8))) + 1)
    starts, ends = [0] + edges, edges + [len(omega) - 1]
    return [(float(omega[a]), float(omega[b])) for a, b in zip(starts, ends) if band[a]]


# --- Fig. 7: a speed ramp -------------------------------------------------------------------

def read_run(path: str | Path) -> dict[str, np.ndarray]:
    """The numeric columns of a ``vibsync-sim --csv`` file (``state`` as strings), by name."""
    path = Path(path)
    with path.open(newline="") as handle:
        reader = csv.reader(line for line in handle if not line.startswith("#"))
        header = next(reader, None)
        rows = list(reader)
    if header is None:
        raise ValueError(f"{path}: empty file; expected a vibsync-sim CSV with columns {', '.join(RUN_COLUMNS)}")
    missing = [c for c in RUN_COLUMNS if c not in header]
    if missing:
        raise ValueError(f"{path}: missing column(s) {', '.join(missing)}; a vibsync-sim CSV has "
                         f"{', '.join(RUN_COLUMNS)}, ...")
    if not rows:
        raise ValueError(f"{path}: no data rows")
    columns = dict(zip(header, zip(*rows)))
    run = {name: np.array(values, dtype=object if name == "state" else float) for name, values in columns.items()}
    return run


def read_provenance(path: str | Path) -> dict | None:
    """What the CSV's first line says of its run (sim_cli.csv_preamble): scenario, preset, ...; None without it."""
    with Path(path).open() as handle:
        first = handle.readline()
    if not first.startswith("# "):
        return None
    try:
        return json.loads(first[2:]).get("vibsync-sim")
    except (ValueError, AttributeError):
        return None


BAND_SMOOTHING = 0.5  # [s] the bands follow the running mean of the speed over this window (no flicker)


def running_mean(t: np.ndarray, x: np.ndarray, window: float) -> np.ndarray:
    """Mean of ``x`` over the trailing ``window`` seconds at each ``t`` (t ascending)."""
    sums = np.concatenate([[0.0], np.cumsum(x)])
    first = np.searchsorted(t, t - window, side="left")
    last = np.arange(1, len(t) + 1)
    return (sums[last] - sums[first]) / (last - first)


def undesired_intervals(parameters: Parameters, t: np.ndarray, omega: np.ndarray) -> list[tuple[float, float]]:
    """Time intervals where the state predicted at the speed ``omega(t)`` is "undesired" (sgn G < 0)."""
    undesired = ~analysis.desired_is_stable(parameters, omega)
    edges = list(np.flatnonzero(np.diff(undesired.astype(np.int8))) + 1)
    starts, ends = [0] + edges, edges + [len(t) - 1]
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends) if undesired[a]]


def phase_line(t: np.ndarray, alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(t, alpha in [-pi/2, 3 pi/2)) with a NaN (a gap in the drawn line) wherever it wraps.

    In [-pi/2, 3 pi/2) (display.phase_in_view) both locked states lie inside, the undesired
    alpha = 0 and the desired alpha = pi, and neither wraps; a slip crosses from one edge to
    the other at 3 pi/2, drawn as a gap instead of a vertical line.
    """
    wrapped = phase_in_view(alpha)
    jumps = np.flatnonzero(np.abs(np.diff(wrapped)) > math.pi) + 1
    return np.insert(t, jumps, t[jumps]), np.insert(wrapped, jumps, np.nan)


def _phase_axis(ax) -> None:
    ax.set_ylim(PHASE_VIEW[0] - 0.2, PHASE_VIEW[1] + 0.2)
    ax.set_yticks([-math.pi / 2, 0, math.pi / 2, math.pi, 1.5 * math.pi], ["−π/2", "0", "π/2", "π", "3π/2"])
    ax.axhline(math.pi, color="gray", linewidth=0.8, linestyle="--")
    ax.axhline(0.0, color=UNDESIRED_LINE, linewidth=0.8, linestyle=":")


def ramp_figure(run: dict[str, np.ndarray], parameters: Parameters, title: str = ""):
    """omega1 (and the setpoint), alpha, x_C, y_C over time (like Fig. 7), the predicted undesired bands shaded.

    The bands: sgn G < 0 at the rotors' mean speed, averaged over BAND_SMOOTHING seconds.
    """
    figure, axes = new_figure(4)
    t = run["t"]
    mean_speed = running_mean(t, 0.5 * (run["omega1"] + run["omega2"]), BAND_SMOOTHING)
    traces = [("ω1 [rad/s]", (t, run["omega1"])), ("α [rad]", phase_line(t, run["alpha"])),
              ("x_C [mm]", (t, 1e3 * run["x_c"])), ("y_C [mm]", (t, 1e3 * run["y_c"]))]
    bands = undesired_intervals(parameters, t, mean_speed)
    for ax, (label, (x, y)) in zip(axes, traces):
        for start, end in bands:
            ax.axvspan(start, end, color=UNDESIRED_COLOR, linewidth=0)
        ax.plot(x, y, color="tab:blue", linewidth=0.8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if "setpoint" in run:
        axes[0].plot(t, run["setpoint"], color="dimgray", linewidth=0.8, linestyle="--", label="setpoint ω_s")
    _phase_axis(axes[1])
    handles = [matplotlib.patches.Patch(color=UNDESIRED_COLOR, label="undesired α = 0 predicted (sgn G < 0)"),
               *axes[0].get_lines()]
    handles[1].set_label("ω1")
    axes[0].legend(handles=handles, loc="lower left", fontsize=8, framealpha=0.9)
    axes[-1].set_xlabel("t [s]")
    figure.suptitle((title + ": " if title else "") + "speed ramp; shaded where sgn G predicts the undesired state "
                    "at the run's speed; desired α = π dashed")
    figure.tight_layout()
    return figure


# --- Fig. 9: the load staircase -------------------------------------------------------------

def loss_of_synchronism(run: dict[str, np.ndarray]) -> int | None:
    """Index of the row where synchronism is lost: the first slip (full turn of alpha) of a run; None without."""
    if "slip_count" not in run:
        return None
    slipped = np.flatnonzero(run["slip_count"] > run["slip_count"][0])
    return int(slipped[0]) if slipped.size else None


def staircase_figure(runs: Sequence[tuple[str, dict[str, np.ndarray]]]):
    """alpha over time for each run (like Fig. 9, cases A-E), one panel each, with dM and M_sync,max on a twin
    axis and a marker where synchronism is lost (the first slip)."""
    figure, axes = new_figure(len(runs))
    for ax, (label, run) in zip(axes, runs):
        ax.plot(*phase_line(run["t"], run["alpha"]), color="tab:blue", linewidth=0.8, label="α")
        _phase_axis(ax)
        ax.set_ylabel(f"{label}\nα [rad]")
        ax.grid(alpha=0.3)
        if "delta_m_load" in run:
            load_axis = ax.twinx()
            load_axis.plot(run["t"], run["delta_m_load"], color="tab:red", linewidth=0.8)
            if "m_sync_max" in run:
                load_axis.plot(run["t"], run["m_sync_max"], color="tab:red", linewidth=0.8, linestyle="--")
                # the axis for the loads and the steady M_sync,max, not its peaks while the rotors run up
                steady = np.nanpercentile(run["m_sync_max"], 90)
                load_axis.set_ylim(0.0, 1.25 * max(float(np.max(np.abs(run["delta_m_load"]))), float(steady), 1e-3))
            load_axis.set_ylabel("[N m]", color="tab:red", fontsize=8)
        lost = loss_of_synchronism(run)
        if lost is not None:
            t_lost = run["t"][lost]
            ax.axvline(t_lost, color="black", linewidth=1.0, linestyle="-.")
            load = f" at ΔM = {run['delta_m_load'][lost]:.3g} N m" if "delta_m_load" in run else ""
            ax.annotate(f"lost at {t_lost:.1f} s{load}", (t_lost, PHASE_VIEW[1]), xytext=(-4, -2),
                        textcoords="offset points", ha="right", va="top", fontsize=8,
                        bbox=dict(boxstyle="round,pad=0.15", facecolor="white", edgecolor="none"))
    axes[-1].set_xlabel("t [s]")
    figure.suptitle("Load staircase: phase difference α (blue; desired π dashed, undesired 0 dotted) under the "
                    "differential load ΔM (red, eq 4.5)\nagainst M_sync,max (red dashed, eq 4.2); dash-dot: "
                    "synchronism lost (first slip)", fontsize=10)
    figure.tight_layout()
    return figure
