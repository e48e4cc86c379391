"""The seed study of vibsync-fit (docs/calibration.md, 'How well it works'), in one process.

    PYTHONPATH=.:test python tools/fit_seed_study.py [--dt 0.0005] SEED [SEED ...]

For each seed: test_calibration's hidden machine (row 5b with stiffness +-25 %, damping x0.5-2, e +-10 %), its
105 s run-down at 500 Hz with a real sensor's noise (simulated at ``--dt``; the fit's model steps 1 ms), the
fit (calibration.fit), and per fitted parameter its error against the truth, marked X outside the issue's
tolerance (stiffness 1 %, damping 15 %, e 2 %), with the largest deviation of the static transition speeds.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from test_calibration import NOISE, RATE, hidden_machine, rundown_setpoint

from vibsync_ros import calibration as cal
from vibsync_ros.model import analysis
from vibsync_ros.model.parameters import load_preset
from vibsync_ros.model.rundown import simulate_imu


def recording(machine, seed: int, dt: float) -> cal.Recording:
    t = np.arange(0.0, 105.0, 1.0 / RATE)
    setpoint = rundown_setpoint(t)
    run = simulate_imu(machine, t, setpoint, dt=dt, delta_m_load=0.02)
    imu = run.imu + np.random.default_rng(seed + 1000).normal(size=run.imu.shape) * NOISE
    return cal.Recording(t, setpoint, imu, (0.0, 0.0, 0.0))


def line(seed: int, truth, base, result, seconds: float) -> str:
    passed, errors = True, []
    for key in cal.DEFAULT_FIT:
        found, true = cal.value_of(result.parameters, key), cal.value_of(truth, key)
        if key in result.not_identifiable:
            passed &= found == cal.value_of(base, key)
            continue
        tolerance = 0.01 if ".k_" in key else 0.15 if "damping" in key else 0.02
        error = found / true - 1
        errors.append(f"{key.split('.')[1]} {100 * error:+.2f} %" + (" X" if abs(error) > tolerance else ""))
        passed &= abs(error) <= tolerance
    fitted_speeds, true_speeds = (analysis.general_transition_speeds(p, damping=True) for p in (result.parameters,
                                                                                                truth))
    deviation = max((float(np.min(np.abs(fitted_speeds - speed))) for speed in true_speeds), default=0.0)
    return (f"seed {seed}: {'within' if passed else 'OUTSIDE'} tolerance, rms {result.residual_rms:.3f}, "
            f"{result.simulations} simulations in {seconds:.0f} s; {', '.join(errors)}; transitions within "
            f"{deviation:.2f} rad/s; not identifiable: {', '.join(k.split('.')[1] for k in result.not_identifiable)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("seeds", type=int, nargs="+")
    parser.add_argument("--dt", type=float, default=1e-3, help="[s] the step of the model that makes the recording")
    args = parser.parse_args()
    base = load_preset("table1_5b_7c")
    for seed in args.seeds:
        truth = hidden_machine(seed)
        data = recording(truth, seed, args.dt)
        started = time.perf_counter()
        result = cal.fit(data, base)
        load = open("/proc/loadavg").read().split()[0]
        print(line(seed, truth, base, result, time.perf_counter() - started), f"(load {load})", flush=True)


if __name__ == "__main__":
    main()
