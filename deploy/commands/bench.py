"""``mecanum-hil bench``: the stack's speed figures, its stressed real time or its kill matrix."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, Any

from mecanum_hil.deploy.commands import common

if TYPE_CHECKING:
    from mecanum_hil.mecanum import config

DEFAULT_CONFIG = "circle"
"""The scenario the bench measures unless told another."""

STAGES = 7
"""The progress bar's stages of the bench (deploy.tools.bench.run_bench)."""


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser("bench", help="measure the stack's speed figures")
    parser.add_argument("--config", default=DEFAULT_CONFIG, help="scenario to measure")
    parser.add_argument("--json", help="also write the figures to this file")
    parser.add_argument(
        "--quick", action="store_true", help="a reduced run (26 s measured, 2 cores at load 2)"
    )
    parser.add_argument(
        "--realtime-priority",
        type=common.whole(1, 99),
        metavar="N",
        help="SCHED_FIFO priority of the real-time runs",
    )
    parser.add_argument(
        "--stress",
        action="store_true",
        help="real time at 100 and 500 Hz beside CPU, disk and operator stress (instead)",
    )
    parser.add_argument(
        "--ros",
        action="store_true",
        help="only the --ros figures: real time at 100 and 500 Hz without --ros, with it, and "
        "beside a ROS 2 reader that stopped reading (instead)",
    )
    parser.add_argument(
        "--ros-duration",
        type=common.seconds,
        default=20.0,
        metavar="S",
        help="--ros: seconds of each run",
    )
    parser.add_argument(
        "--ros-repeats",
        type=common.whole(1, 20),
        default=1,
        metavar="N",
        help="--ros: the three runs at each rate this many times in turn, the medians compared",
    )
    parser.add_argument(
        "--kill-matrix",
        action="store_true",
        help="kill each process of each real-time runner (SIGKILL) at seeded random instants "
        "and tabulate what each run left (instead)",
    )
    parser.add_argument(
        "--seed", type=common.whole(0), default=1, help="--kill-matrix: seed of the instants"
    )
    parser.add_argument(
        "--moments",
        type=common.whole(0),
        default=1,
        help="--kill-matrix: instants per process while it runs, after one in its start-up",
    )
    parser.add_argument(
        "--stress-duration",
        type=common.seconds,
        default=60.0,
        metavar="S",
        help="seconds of each stressed run (default 60)",
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from mecanum_hil.mecanum import config

    scenario = config.load(args.config)
    if args.kill_matrix:
        return _kill_matrix(args, scenario)
    if args.ros:
        from mecanum_hil.deploy.tools.ros_bench import bench_ros, format_ros

        ros = bench_ros(
            scenario,
            [100.0, 500.0],
            args.ros_duration,
            args.realtime_priority,
            args.ros_repeats,
        )
        print("\n".join(format_ros(ros)))
        common.write_json(args.json, {"ros": ros})
        return 0
    if args.stress:
        from mecanum_hil.deploy.tools.bench import bench_stress, format_stress

        stress = bench_stress(scenario, args.stress_duration, args.realtime_priority)
        print(format_stress(stress))
        common.write_json(args.json, {"stress": stress})
        return 0
    from mecanum_hil.deploy.tools.bench import format_table, run_bench
    from mecanum_hil.deploy.tools.progress import progress_bar

    with progress_bar(STAGES, "bench", unit="stages") as update:
        done = 0

        def stage(text: str) -> None:
            nonlocal done
            update(done)
            done += 1

        results = run_bench(scenario, args.quick, stage, args.realtime_priority)
    print(format_table(results))
    common.write_json(args.json, results)
    return 0


def _kill_matrix(args: argparse.Namespace, scenario: config.Scenario) -> int:
    """--kill-matrix: each real-time runner's processes killed at seeded instants, tabulated."""
    from mecanum_hil.deploy.tools.kill_matrix import as_json, format_matrix, kill_matrix

    outcomes = kill_matrix(
        scenario,
        args.seed,
        args.moments,
        progress=lambda text: print(f"kill matrix: {text}", file=sys.stderr, flush=True),
    )
    print(format_matrix(outcomes))
    common.write_json(args.json, as_json(outcomes))
    return 0
