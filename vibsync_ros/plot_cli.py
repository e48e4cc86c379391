"""``vibsync-plot``: PNG figures like the paper's Figs. 5, 7 and 9 (figures.py).

    vibsync-plot map --presets table1_5a_7b_7d table1_5b_7c -o fig5.png
    vibsync-plot ramp RUN.csv [--preset table1_5b_7c | --params FILE] -o fig7.png
    vibsync-plot staircase A.csv B.csv ... [--labels A B ...] -o fig9.png

Exit codes: 0 written, 2 bad option, preset, parameter file or CSV.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .model.parameters import DEFAULT_PRESET, ParameterError, load_file, load_preset


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vibsync-plot", description="PNG figures of the vibratory-conveyor twin "
                                     "(sync map like Fig. 5, speed ramp like Fig. 7, load staircase like Fig. 9).")
    commands = parser.add_subparsers(dest="command", required=True)
    sync_map = commands.add_parser("map", help="sign of G over the rotor speed for some presets (Fig. 5)")
    sync_map.add_argument("--presets", nargs="+", default=["table1_5a_7b_7d", DEFAULT_PRESET], metavar="P")
    sync_map.add_argument("--omega-max", type=float, metavar="W", help="top of the speed axis [rad/s] "
                          "(default: 1.05 x the base speed)")
    ramp = commands.add_parser("ramp", help="omega1, alpha, x_C, y_C of a run with the predicted bands (Fig. 7)")
    ramp.add_argument("csv", type=Path, metavar="RUN.csv", help="vibsync-sim --csv output")
    source = ramp.add_mutually_exclusive_group()
    source.add_argument("--preset", default=DEFAULT_PRESET, metavar="P", help="parameters of the run "
                        f"(for the predicted bands; default {DEFAULT_PRESET})")
    source.add_argument("--params", type=Path, metavar="FILE", help="parameter YAML file of the run")
    staircase = commands.add_parser("staircase", help="alpha over time for several runs (Fig. 9, cases A-E)")
    staircase.add_argument("csv", type=Path, nargs="+", metavar="RUN.csv")
    staircase.add_argument("--labels", nargs="+", metavar="L", help="one per CSV (default: the file names)")
    for command in (sync_map, ramp, staircase):
        command.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.png")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        figure = _figure(args)
        if not args.output.parent.resolve().is_dir():
            raise ValueError(f"-o {args.output}: folder {args.output.parent} does not exist")
        from .figures import save_png
        save_png(figure, args.output)
    except (ParameterError, ValueError, OSError) as error:
        print(f"vibsync-plot: error: {error}", file=sys.stderr)
        return 2
    print(f"vibsync-plot: wrote {args.output}")
    return 0


def _figure(args):
    from . import figures  # matplotlib only when a figure is drawn

    if args.command == "map":
        return figures.sync_map_figure({name: load_preset(name) for name in args.presets}, args.omega_max)
    if args.command == "ramp":
        parameters = load_file(args.params) if args.params else load_preset(args.preset)
        return figures.ramp_figure(figures.read_run(args.csv), parameters, title=args.csv.stem)
    labels = args.labels or [path.stem for path in args.csv]
    if len(labels) != len(args.csv):
        raise ValueError(f"--labels: {len(labels)} given for {len(args.csv)} CSV files; give one per file")
    return figures.staircase_figure([(label, figures.read_run(path)) for label, path in zip(labels, args.csv)])


if __name__ == "__main__":
    sys.exit(main())
