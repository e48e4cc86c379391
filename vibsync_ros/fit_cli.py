"""``vibsync-fit``: calibrate a preset to a recorded inverter run-down (calibration.py, docs/calibration.md).

Exit codes: 0 fitted, 1 the fit does not match the recording, 2 bad recording, preset or option, 130 interrupted.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

EPILOG = """\
The recording: a ROS 2 MCAP with /trough/imu (sensor_msgs/Imu at the preset's point P, body axes) and
/speed_setpoint (std_msgs/Float64, rad/s), or a CSV with columns t, setpoint_rad_s, imu_ax, imu_ay, imu_az,
imu_wx, imu_wy, imu_wz (SI). Record a slow run-down through the suspension's resonances: from 50 Hz to 5 Hz at
about 1.5 rad/s^2, the IMU at 200 Hz or more (docs/calibration.md).

example:
  vibsync-fit rundown.mcap --preset table1_5b_7c -o my_conveyor.yaml --report fit.json --plot fit.png
  vibsync-sim fig7 --params my_conveyor.yaml
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vibsync-fit", description=__doc__.splitlines()[0].split(": ", 1)[1],
                                     epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("recording", type=Path, help="the run-down: .mcap (ROS 2) or .csv")
    parser.add_argument("--preset", required=True,
                        help="the base: a shipped preset name (vibsync-sim --list-presets) or a preset file")
    parser.add_argument("--fit", metavar="KEYS",
                        help="comma-separated dotted names to fit (default: the six stiffnesses, the six damping "
                             "ratios and conveyor.e)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="the fitted preset file (YAML) to write")
    parser.add_argument("--report", type=Path, help="write the report (JSON) here")
    parser.add_argument("--plot", type=Path, help="draw measured against fitted amplitudes over speed (PNG)")
    parser.add_argument("--point-p", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "Z"),
                        help="where the IMU sits, body axes from C [m] (the twin's point_p; default 0 0 0)")
    parser.add_argument("--imu-topic", default="/trough/imu", help="MCAP topic of the IMU (default %(default)s)")
    parser.add_argument("--setpoint-topic", default="/speed_setpoint",
                        help="MCAP topic of the inverter setpoint [rad/s] (default %(default)s)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    started = time.perf_counter()
    progress = (lambda text: None) if args.quiet else (lambda text: print(f"vibsync-fit: {text}", file=sys.stderr))
    try:
        from . import calibration
        from .model.parameters import ParameterError
        from .rundown_recording import RecordingError

        try:
            base, base_name = _base(args.preset)
            keys = calibration.DEFAULT_FIT if args.fit is None else tuple(k.strip() for k in args.fit.split(","))
            calibration.check_keys(base, keys)
            recording = calibration.read(args.recording, tuple(args.point_p),
                                         topics={"imu": args.imu_topic, "setpoint": args.setpoint_topic})
            progress(f"{args.recording}: {recording.t[-1]:.1f} s at {1 / (recording.t[1] - recording.t[0]):.0f} Hz, "
                     f"setpoint {recording.setpoint.max():.1f} -> {recording.setpoint.min():.1f} rad/s")
            calibration.check_run(recording, base)
            result = calibration.fit(recording, base, keys, progress=progress)
        except (ParameterError, RecordingError, OSError) as error:
            print(f"vibsync-fit: error: {error}", file=sys.stderr)
            return 2
        report = calibration.report(result, base, args.recording, base_name, time.perf_counter() - started)
        matches = result.residual_rms <= calibration.MAX_RESIDUAL_RMS
        _write(args, result, report, base_name, recording, base, preset=matches)
    except KeyboardInterrupt:
        print("vibsync-fit: interrupted; nothing written", file=sys.stderr)
        return 130
    if not matches:
        print(f"vibsync-fit: the fitted model does not match the recording (residual rms {result.residual_rms:.2f}, "
              f"at most {calibration.MAX_RESIDUAL_RMS}), so {args.output} is not written: check --point-p and the "
              "IMU's axes, and that the recording is of this machine; the fit may also have ended in a local "
              "minimum (docs/calibration.md)", file=sys.stderr)
        return 1
    progress(f"wrote {args.output} in {time.perf_counter() - started:.1f} s")
    return 0


def _base(preset: str):
    from .model.parameters import load_file, load_preset

    path = Path(preset)
    if path.suffix in (".yaml", ".yml") or path.is_file():
        return load_file(path), str(path)
    return load_preset(preset), preset


def _write(args, result, report, base_name, recording, base, preset: bool) -> None:
    """The report and the plot; the fitted preset only where the fit matches the recording."""
    from . import calibration

    if preset:
        args.output.write_text(calibration.fitted_yaml(result, base_name, args.recording))
    if args.report:
        args.report.write_text(json.dumps(report, indent=2, allow_nan=False, default=_finite) + "\n")
    if args.plot:
        calibration.plot(recording, result, base, args.plot)


def _finite(value):
    return None if isinstance(value, float) and not math.isfinite(value) else value


if __name__ == "__main__":
    sys.exit(main())
