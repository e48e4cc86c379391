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

from .model.parameters import DEFAULT_PRESET, ParameterError, load_file, load_preset, preset_names


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vibsync-plot", description="PNG figures of the vibratory-conveyor twin "
                                     "(sync map like Fig. 5, speed ramp like Fig. 7, load staircase like Fig. 9).")
    commands = parser.add_subparsers(dest="command", required=True)
    sync_map = commands.add_parser("map", help="sign of G over the rotor speed for some presets (Fig. 5)")
    sync_map.add_argument("--presets", nargs="+", default=["table1_5a_7b_7d", DEFAULT_PRESET], metavar="P",
                          help="shipped presets, one panel each (default: table1_5a_7b_7d "
                               f"{DEFAULT_PRESET}, Fig. 5a and 5b); available: {', '.join(preset_names())}")
    sync_map.add_argument("--omega-max", type=float, metavar="W", help="top of the speed axis [rad/s] "
                          "(default: 1.05 x the base speed)")
    ramp = commands.add_parser("ramp", help="omega1, alpha, x_C, y_C of a run with the predicted bands (Fig. 7)")
    ramp.add_argument("csv", type=Path, metavar="RUN.csv", help="vibsync-sim --csv output")
    source = ramp.add_mutually_exclusive_group()
    source.add_argument("--preset", metavar="P", help="parameters for the predicted bands (default: those the "
                        f"CSV's first line names, the run's preset or file and overrides; else {DEFAULT_PRESET})")
    source.add_argument("--params", type=Path, metavar="FILE", help="parameter YAML file for the predicted bands")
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
        run = figures.read_run(args.csv)
        return figures.ramp_figure(run, _ramp_parameters(args, figures.read_provenance(args.csv)), title=args.csv.stem)
    labels = args.labels or [path.stem for path in args.csv]
    if len(labels) != len(args.csv):
        raise ValueError(f"--labels: {len(labels)} given for {len(args.csv)} CSV files; give one per file")
    return figures.staircase_figure([(label, figures.read_run(path)) for label, path in zip(labels, args.csv)])


def _ramp_parameters(args, provenance: dict | None):
    """The parameters of the bands: --preset or --params, else the run's (its CSV says); warned where they differ."""
    if args.params or args.preset:
        parameters = load_file(args.params) if args.params else load_preset(args.preset)
        if provenance is not None:
            run = _run_parameters(provenance)
            if run is not None and run != parameters:
                asked = f"--params {args.params}" if args.params else f"--preset {args.preset}"
                print(f"vibsync-plot: warning: {args.csv} was run with {_describe(provenance)}; the bands are "
                      f"those of {asked}, as asked", file=sys.stderr)
        return parameters
    run = _run_parameters(provenance) if provenance is not None else None
    if run is None:
        print(f"vibsync-plot: warning: {args.csv} does not say its parameters; the bands are those of the default "
              f"preset {DEFAULT_PRESET} (give --preset or --params)", file=sys.stderr)
        return load_preset(DEFAULT_PRESET)
    return run


def _run_parameters(provenance: dict):
    """The parameters a CSV's provenance names, or None where they cannot be made again (a file moved)."""
    from .scenario import parameters_from

    try:
        return parameters_from(provenance)
    except ParameterError:
        return None


def _describe(provenance: dict) -> str:
    source = f"preset {provenance['preset']}" if provenance.get("preset") else provenance.get("parameter_file")
    overrides = " and overrides" if provenance.get("overrides") else ""
    return f"scenario {provenance.get('scenario')}, {source}{overrides}"


if __name__ == "__main__":
    sys.exit(main())
