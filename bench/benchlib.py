"""Shared parts of the bench/ scripts: the machine, timers, the Fig. 4 scenario and the fast-vs-reference gate.

Every script calls ``require_fast_matches_reference`` before it reports a speed (issue 4):
max |d alpha| < 1e-4 rad over 10 s of the Fig. 4 scenario, fast path against reference path.
Run from the repository root: ``PYTHONPATH=. python bench/<script>.py``.
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from vibsync_ros.model import drive  # noqa: E402
from vibsync_ros.model.integrator import derivative  # noqa: E402
from vibsync_ros.model.parameters import Parameters, load_preset  # noqa: E402
from vibsync_ros.model.simulation import ConveyorSimulation, wrap_angle  # noqa: E402

FIG4_PRESET = "table1_4"
FIG4_DELTA_M_LOAD = 0.5   # [N m] Fig. 4 (docs/model.md)
ALPHA_TOLERANCE = 1e-4    # [rad] issue 4
CHECK_DURATION = 10.0     # [s]
SAMPLE_INTERVAL = 0.01    # [s] alpha compared every 10 ms


def machine() -> str:
    """One line naming the CPU, the cores and the software versions."""
    import numba
    import scipy

    model = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{model}, {os.cpu_count()} cores, {platform.system()} {platform.release()}; Python "
            f"{platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
            f"numba {numba.__version__}")


def load_average() -> str:
    """The 1-minute load average (a busy machine slows the wall-clock figures) [processes]."""
    try:
        return f"{os.getloadavg()[0]:.2f}"
    except OSError:
        return "n/a"


def fig4_parameters() -> Parameters:
    """Table 1 row "4" with the differential load of Fig. 4 (dM = 0.5 N m)."""
    return load_preset(FIG4_PRESET).replace("loads", delta_m_load=FIG4_DELTA_M_LOAD)


def fig4_simulation(path: str = "fast", dt: float | None = None) -> ConveyorSimulation:
    """A Fig. 4 run from rest: inverter ramping to the preset's setpoint (157.08 rad/s)."""
    kwargs = {} if dt is None else {"dt": dt}
    return ConveyorSimulation(fig4_parameters(), path=path, **kwargs)


def alpha_trace(path: str, duration: float = CHECK_DURATION, interval: float = SAMPLE_INTERVAL):
    """(alpha every ``interval``, wall time [s]) of a Fig. 4 run on ``path``."""
    sim = fig4_simulation(path)
    steps = round(interval / sim.dt)
    alphas = []
    start = time.perf_counter()
    for _ in range(round(duration / interval)):
        sim.step(steps)
        alphas.append(sim.sample().alpha)
    return np.array(alphas), time.perf_counter() - start


def require_fast_matches_reference(duration: float = CHECK_DURATION) -> float:
    """Exit unless max |d alpha| (fast - reference) < 1e-4 rad over ``duration`` of Fig. 4; returns it [rad]."""
    fast_alpha, _ = alpha_trace("fast", duration)
    reference_alpha, reference_wall = alpha_trace("reference", duration)
    worst = max(abs(wrap_angle(a)) for a in fast_alpha - reference_alpha)
    verdict = "ok" if worst < ALPHA_TOLERANCE else "FAILED"
    print(f"check: fast vs reference, Fig. 4 ({FIG4_PRESET}, dM = {FIG4_DELTA_M_LOAD} N m, from rest), "
          f"{duration:g} s: max |d alpha| = {worst:.2e} rad (limit {ALPHA_TOLERANCE:g}) {verdict}; "
          f"final alpha {fast_alpha[-1]:+.4f} rad")
    if worst >= ALPHA_TOLERANCE:
        sys.exit("fast path disagrees with the reference path: no speed reported")
    return worst


def best_and_median(run, repeats: int) -> tuple[float, float, float]:
    """Best and median wall time and best CPU time of this thread of ``run()`` over ``repeats`` calls [s].

    On a shared machine the CPU time is the robust figure: wall time also counts the waits for a core.
    """
    walls, cpus = [], []
    for _ in range(repeats):
        cpu, start = time.thread_time(), time.perf_counter()
        run()
        walls.append(time.perf_counter() - start)
        cpus.append(time.thread_time() - cpu)
    return min(walls), statistics.median(walls), min(cpus)


def inverter_schedule(parameters: Parameters):
    """omega_s(t) of the inverter from 0 at t = 0 toward the preset's setpoint (drive.ramp_toward) [rad/s]."""
    inv = parameters.inverter

    def omega_s(t: float) -> float:
        return drive.ramp_toward(0.0, inv.omega_setpoint, inv.ramp_up, inv.ramp_down, t)

    return omega_s


def plain_rhs(parameters: Parameters, packed: np.ndarray, rotor_loads: np.ndarray, omega_s_of_t=None):
    """f(t, y) for scipy: integrator.derivative (plain numpy) with the inverter ramp as a function of time."""
    omega_s_of_t = omega_s_of_t or inverter_schedule(parameters)

    def rhs(t, y):
        return derivative(y, omega_s_of_t(t), rotor_loads, packed)

    return rhs


def start(doc: str, parser: argparse.ArgumentParser | None = None) -> argparse.Namespace:
    """The script's options (``parser``, else none but --help), then the machine, the load and the gate."""
    parser = parser or argparse.ArgumentParser()
    parser.description = doc.splitlines()[0]
    args = parser.parse_args()
    print(f"machine: {machine()}; load average {load_average()}")
    require_fast_matches_reference()
    return args
