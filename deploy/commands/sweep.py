"""``mecanum-hil sweep``: a campaign of runs over a grid, on Dask: results.csv, sweep.json and
the campaign's figure."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mecanum_hil.deploy.commands import common
from mecanum_hil.mecanum.errors import EXIT_INTERRUPTED, ConfigError

if TYPE_CHECKING:
    from mecanum_hil.deploy.tools.sweep import Cluster, Outcome
    from mecanum_hil.mecanum.sweep import Plan


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser("sweep", help="a campaign of runs over a grid, on Dask")
    parser.add_argument(
        "sweep", help="sweep YAML file, or a built-in sweep's name (mecanum-hil list)"
    )
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument(
        "--workers",
        type=common.whole(1),
        help="worker processes of the local cluster (default: cores)",
    )
    parser.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler")
    parser.add_argument("--keep-runs", action="store_true", help="keep each run's directory")
    parser.add_argument(
        "--dashboard", action="store_true", help="serve Dask's dashboard on 127.0.0.1"
    )
    parser.add_argument(
        "--duration",
        type=common.seconds,
        metavar="SECONDS",
        help="shorten every run of the grid to this many seconds (as run --duration)",
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from mecanum_hil.deploy.record.outputs import make_directory
    from mecanum_hil.deploy.tools import campaign
    from mecanum_hil.mecanum import sweep

    plan = sweep.load(args.sweep)
    if args.duration is not None:
        try:
            plan = sweep.shortened(plan, args.duration)
        except ConfigError as exc:
            raise ConfigError(f"--duration {args.duration:g}: {exc}") from None
    out = make_directory(Path(args.out))
    for name in (campaign.RESULTS, campaign.CAMPAIGN, campaign.FIGURE):
        (out / name).unlink(missing_ok=True)  # a previous campaign's outputs would mislead
    started = time.perf_counter()
    outcome, cluster = _campaign(args, plan, out / campaign.RUNS if args.keep_runs else None)
    rows = outcome.rows
    campaign.write_results(out / campaign.RESULTS, plan, rows)
    figure = campaign.save_figure(out / campaign.FIGURE, plan, rows, Path(args.sweep).stem)
    figures = _figures(args, plan, outcome, cluster, figure)
    figures["wall_time"] = time.perf_counter() - started
    campaign.write_campaign(out / campaign.CAMPAIGN, figures)
    print(
        f"{len(rows)}/{figures['runs']} runs in {outcome.wall_time:.1f} s: "
        f"{figures['failures']} failed, {figures['stopped']} stopped, {outcome.retries} retried"
    )
    print(f"outputs in {out}/: results.csv sweep.json" + (" figure.png" if figure is None else ""))
    if figure is not None:
        print(f"no figure: {figure}")
    if outcome.interrupted:
        print("mecanum-hil: interrupted: the finished rows are kept", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0 if figures["failures"] == 0 else 1


def _campaign(args: argparse.Namespace, plan: Plan, runs: Path | None) -> tuple[Outcome, Cluster]:
    """Every run of ``plan`` on the cluster the options name, a progress bar advancing a row."""
    from mecanum_hil.deploy.tools.progress import progress_bar
    from mecanum_hil.deploy.tools.sweep import connect, run_plan

    total = len(plan.combinations)
    with connect(args.workers, args.scheduler, args.dashboard) as cluster:
        print(
            f"{total} runs ({plan.runner}) on {cluster.workers} worker(s) at {cluster.scheduler}",
            file=sys.stderr,
        )
        if cluster.dashboard:
            print(f"dashboard at {cluster.dashboard}", file=sys.stderr)
        with progress_bar(total, f"sweep {Path(args.sweep).name}", unit="runs") as update:
            finished: list[object] = []

            def advance(row: object) -> None:
                finished.append(row)
                update(len(finished))

            return run_plan(cluster, plan, runs, advance), cluster


def _figures(
    args: argparse.Namespace, plan: Plan, outcome: Outcome, cluster: Cluster, figure: str | None
) -> dict[str, Any]:
    """sweep.json's content but its wall time: what ran where, and how it ended."""
    from mecanum_hil.deploy.tools.campaign import FIGURE

    rows = outcome.rows
    return {
        "sweep": str(args.sweep),
        "scenario": str(plan.scenario_path),
        "runner": plan.runner,
        "vary": list(plan.keys),
        "runs": len(plan.combinations),
        "finished": len(rows),
        "failures": sum(1 for row in rows.values() if row["error"]),
        "stopped": sum(1 for row in rows.values() if (row["summary"] or {}).get("stop_reason")),
        "retries": outcome.retries,
        "interrupted": outcome.interrupted,
        "wall_time": None,
        "run_wall_time": outcome.wall_time,
        "workers": cluster.workers,
        "scheduler": "local" if cluster.local else cluster.scheduler,
        "figure": FIGURE if figure is None else None,
    }
