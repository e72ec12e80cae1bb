"""The ``mecanum-hil`` command line.

Errors of the stack print one line and exit with code 2; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from mecanum import config
from mecanum.errors import MecanumHilError

EXIT_ERROR = 2
EXIT_INTERRUPTED = 130


def _simulate(args: argparse.Namespace) -> int:
    from deploy.figures import save_paper_figure
    from deploy.metrics import TRACE_COLUMNS
    from deploy.outputs import FIGURE, RunDirectory
    from deploy.progress import progress_bar
    from deploy.simulate import simulate

    scenario = config.load(args.config)
    out = RunDirectory(args.out)
    out.begin()
    with progress_bar(scenario.duration, f"simulate {Path(args.config).name}") as update:
        result = simulate(scenario, args.controller, noise=not args.no_noise, progress=update)
    writer = out.trace_writer(TRACE_COLUMNS)
    try:
        writer.write_all(result.trace)
    finally:
        writer.close()
    title = f"{Path(args.config).stem}: {args.controller} law"
    save_paper_figure(TRACE_COLUMNS, result.trace, out.file(FIGURE), title)
    result.summary["scenario"] = str(args.config)
    out.write_summary(result.summary)
    s = result.summary
    print(
        f"{args.controller}: rms position error {s['rms_position_error'] * 1000:.2f} mm after "
        f"{scenario.settle_time:g} s, peak wheel speed {s['peak_wheel_speed']:.1f} rad/s, "
        f"max v2 jump {s['max_v2_jump']:.3f} m/s, energy {s['energy']:.0f} J "
        f"(dexterous only {s['energy_dexterous_only']:.0f} J)"
    )
    print(f"outputs in {out.path}/: trace.csv summary.json figure.png")
    return 0


def _check(args: argparse.Namespace) -> int:
    scenario = config.load(args.config)
    print(json.dumps(scenario.model_dump(mode="json"), indent=2))
    return 0


def _schema(args: argparse.Namespace) -> int:
    print(json.dumps(config.Scenario.model_json_schema(), indent=2))
    return 0


def _plot(args: argparse.Namespace) -> int:
    from deploy.figures import save_paper_figure
    from deploy.outputs import FIGURE, TRACE, read_trace

    directory = Path(args.dir)
    trace_path = directory / TRACE
    if not trace_path.is_file():
        raise config.ConfigError(f"{directory}: no {TRACE} to plot")
    columns, rows = read_trace(trace_path)
    path = save_paper_figure(columns, rows, directory / FIGURE, directory.name)
    print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mecanum-hil",
        description="Unified feedback-linearizing control of a Mecanum robot, offline and on CAN.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    simulate = commands.add_parser("simulate", help="offline closed loop (scipy), no bus")
    simulate.add_argument("config", help="scenario YAML file")
    simulate.add_argument("--out", required=True, help="output directory")
    simulate.add_argument("--controller", choices=("unified", "naive"), default="unified")
    simulate.add_argument("--no-noise", action="store_true", help="ignore the scenario's noise")
    simulate.set_defaults(handler=_simulate)

    check = commands.add_parser("check", help="validate a scenario and print it resolved")
    check.add_argument("config")
    check.set_defaults(handler=_check)

    schema = commands.add_parser("schema", help="print the JSON schema of scenario files")
    schema.set_defaults(handler=_schema)

    plot = commands.add_parser("plot", help="redraw figure.png from a run's trace.csv")
    plot.add_argument("dir")
    plot.set_defaults(handler=_plot)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args))
    except MecanumHilError as exc:
        if args.debug:
            raise
        print(f"mecanum-hil: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        if args.debug:
            raise
        print("mecanum-hil: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
