"""The ``mecanum-hil`` command line.

Errors of the stack print one line and exit with code 2; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

from controller.supervisor import MODE_NAMES
from mecanum import __version__, catalog, config
from mecanum.errors import ERROR_EXIT_STATUS, MecanumHilError, ReportedError

VIEWERS = ("none", "spawn", "web")
VIEWER_HELP = "none: write run.rrd; spawn: native viewer; web: web viewer on 127.0.0.1"
EXIT_ERROR = ERROR_EXIT_STATUS
DEFAULT_BENCH_CONFIG = "circle"
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143
"""128 + the signal's number, as a shell reports a process a signal ended."""
CONFIG_HELP = "scenario YAML file, or a built-in scenario's name (mecanum-hil list)"
ROS_HELP = (
    "publish odometry, joint states, diagnostics, mode and sigma on ROS 2, and take sigma, "
    "STOP and RESUME from it (ros: in the scenario; pip install 'mecanum-hil[ros]')"
)


def _scenario(args: argparse.Namespace) -> config.Scenario:
    """The scenario of CONFIG, shortened to ``--duration`` where the command has it."""
    scenario = config.load(args.config)
    seconds = getattr(args, "duration", None)
    if seconds is None:
        return scenario
    try:
        return config.shortened(scenario, seconds)
    except config.ConfigError as exc:
        raise config.ConfigError(f"--duration {seconds:g}: {exc}") from None


def _check_operator_port(scenario: config.Scenario, port: int | None) -> None:
    """A busy operator port refuses the run before it makes its output directory."""
    from deploy.operator import check_port

    check_port(scenario.operator, port)


def _seconds(text: str) -> float:
    """A duration option: a finite number of seconds > 0."""
    try:
        seconds = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a number of seconds") from None
    if not (math.isfinite(seconds) and seconds > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: seconds must be finite and > 0")
    return seconds


def _port(text: str) -> int:
    """--operator-port: a TCP port, 0 to 65535 (0: a free one)."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a port number") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: a port is 0 to 65535 (0: a free one)")
    return port


DURATION_OPTION: dict[str, Any] = {
    "type": _seconds,
    "metavar": "SECONDS",
    "help": "shorten the scenario to this many seconds (settle_time at most half of them, "
    "the sigma switches after them dropped)",
}
"""--duration of the commands that run a scenario (config.shortened)."""


def _simulate(args: argparse.Namespace) -> int:
    from deploy.record.columns import TRACE_COLUMNS
    from deploy.record.figures import NOISE_FIGURE, save_noise_figure, save_paper_figure
    from deploy.record.outputs import FIGURE, OutputError, RunDirectory
    from deploy.record.telemetry import RECORDING, record_trace
    from deploy.tools.progress import progress_bar
    from deploy.tools.simulate import simulate

    scenario = _scenario(args)
    out = RunDirectory(args.out)
    out.begin()
    with progress_bar(scenario.duration, f"simulate {Path(args.config).name}") as update:
        result = simulate(scenario, args.controller, noise=not args.no_noise, progress=update)
    writer = out.trace_writer(TRACE_COLUMNS)
    try:
        writer.write_all(result.trace)
    finally:
        writer.close()
    if writer.error is not None:
        raise OutputError(f"cannot write {writer.error}")
    title = f"{Path(args.config).stem}: {args.controller} law"
    save_paper_figure(TRACE_COLUMNS, result.trace, out.file(FIGURE), title)
    save_noise_figure(TRACE_COLUMNS, result.trace, out.file(NOISE_FIGURE), title)
    telemetry = record_trace(
        out.file(RECORDING),
        scenario,
        TRACE_COLUMNS,
        result.trace,
        result.events,
        args.viewer,
        title,
    )
    result.summary["scenario"] = str(args.config)
    out.write_summary(result.summary)
    s = result.summary

    def figure(key: str, scale: float, unit: str, digits: int) -> str:
        value = s.get(key)
        return "n/a" if value is None else f"{value * scale:.{digits}f} {unit}"

    print(
        f"{args.controller}: rms position error {figure('rms_position_error', 1e3, 'mm', 2)} "
        f"after {scenario.settle_time:g} s, peak wheel speed "
        f"{figure('peak_wheel_speed', 1, 'rad/s', 1)}, max v2 jump "
        f"{figure('max_v2_jump', 1, 'm/s', 3)}, energy {figure('energy', 1, 'J', 0)} "
        f"(dexterous only {figure('energy_dexterous_only', 1, 'J', 0)})"
    )
    written = ["trace.csv", "summary.json", "figure.png", "run.rrd"]
    if not len(result.trace):
        written.remove("figure.png")  # no row to draw
    print(f"outputs in {out.path}/: {' '.join(written)}")
    if s["stop_reason"]:
        print(f"stopped: {s['stop_reason']}")
    _hold_viewer(telemetry)
    return 0 if s["stop_reason"] is None else 1


def _hold_viewer(telemetry: object) -> None:
    """Keep a live viewer up after the run until Ctrl-C, when someone is at the terminal."""
    url = getattr(telemetry, "url", None)
    if url is None:
        return
    try:
        if sys.stdin.isatty():
            print(f"viewer at {url} (Ctrl-C to stop it)")
            while True:
                time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        telemetry.close_viewer()  # type: ignore[attr-defined]


def _ros_scenario(args: argparse.Namespace, scenario: config.Scenario) -> config.Scenario:
    """--ros: the wheels are there (else one line, exit 2, before the run makes anything), and
    the simulated drives report what the bridge publishes."""
    if not getattr(args, "ros", False):
        return scenario
    from deploy.ros import require, with_drive_reports

    require()
    return with_drive_reports(scenario)


def _run(args: argparse.Namespace) -> int:
    from deploy.record.outputs import RunDirectory
    from deploy.runs.lockstep import InProcessRun
    from deploy.tools.progress import progress_bar

    scenario = _ros_scenario(args, _scenario(args))
    if (args.processes or args.realtime) and args.viewer != "none":
        raise config.ConfigError(
            f"--viewer {args.viewer}: live viewing is for lockstep runs; a real-time run writes "
            "run.rrd when it ends (open it with rerun)"
        )
    # A busy operator port refuses the run before it makes anything; a --slcan run's controller
    # takes a free port unless given one, a --processes run's always does.
    if not args.processes:
        _check_operator_port(
            scenario, 0 if args.slcan and args.operator_port is None else args.operator_port
        )
    out = RunDirectory(args.out)
    out.begin()
    telemetry = None
    if args.processes:
        from deploy.runs.separate import run_processes

        summary = run_processes(
            scenario,
            Path(args.config),
            out,
            noise=not args.no_noise,
            duration=args.duration,
            ros=args.ros,
        )
    elif args.realtime:
        from deploy.runs.separate import run_realtime

        summary = run_realtime(
            scenario,
            Path(args.config),
            out,
            noise=not args.no_noise,
            operator_port=args.operator_port,
            announce=lambda text: print(text, file=sys.stderr, flush=True),
            ros=args.ros,
        )
    elif args.slcan:
        from deploy.runs.slcan import run_slcan

        port = 0 if args.operator_port is None else args.operator_port
        summary = run_slcan(scenario, Path(args.config), out, not args.no_noise, port, ros=args.ros)
    else:
        run = InProcessRun(
            scenario,
            out,
            noise=not args.no_noise,
            operator_port=args.operator_port,
            viewer=args.viewer,
            ros=args.ros,
        )
        telemetry = run.telemetry
        if run.operator_url:
            print(f"operator channel on {run.operator_url}", file=sys.stderr)
        if telemetry is not None and telemetry.url:
            print(f"viewer at {telemetry.url}", file=sys.stderr)
        with progress_bar(scenario.duration, f"run {Path(args.config).name}") as update:
            summary = run.run(progress=update)
    _print_run(summary, out.path)
    _hold_viewer(telemetry)
    return 0 if summary.get("stop_reason") is None and not summary.get("limited") else 1


def _print_run(summary: dict[str, object], path: Path) -> None:
    rms = summary.get("rms_position_error")
    rms_text = "n/a" if rms is None else f"{float(rms) * 1000:.1f} mm"  # type: ignore[arg-type]
    print(
        f"{summary['mode']}: {summary['duration']:.2f} s simulated in {summary['wall_time']:.2f} s "
        f"({summary['realtime_factor']:.1f}x), rms position error (true pose) {rms_text}, "
        f"frames tx {summary['frames_tx']}, bus load {100 * float(summary['bus_load']):.1f} %"  # type: ignore[arg-type]
    )
    rolling = summary.get("rolling_reason")
    if summary.get("stop_reason"):  # the stop and what it left, in one line
        print(f"stopped: {summary['stop_reason']}" + (f"; {rolling}" if rolling else ""))
    else:
        if summary.get("limited"):
            print(f"warning: {summary['limited']}", file=sys.stderr)
        if rolling:
            print(f"warning: {rolling}", file=sys.stderr)
    for warning in cast("list[str]", summary.get("warnings") or []):
        print(f"warning: {warning}", file=sys.stderr)
    print(f"outputs in {path}/: trace.csv summary.json can.log figure.png run.rrd")


def _controller(args: argparse.Namespace) -> int:
    from deploy.record.outputs import RunDirectory
    from deploy.runs.nodes import run_controller

    scenario = _ros_scenario(args, _scenario(args))
    _check_operator_port(scenario, args.operator_port)
    out = RunDirectory(args.out)
    out.begin()
    interface = args.interface or scenario.bus.interface
    channel = args.channel or scenario.bus.channel
    summary = run_controller(
        scenario,
        interface,
        channel,
        out,
        args.start_at,
        args.operator_port,
        announce=lambda text: print(text, file=sys.stderr, flush=True),
        # One side of run --processes: that run logs the bus and records the merged trace.
        recording=not args.part_of_run and not args.lean,
        bus_log=not args.part_of_run,
        run_summary=not args.part_of_run,
        figures=not args.lean,
        ros=args.ros,
    )
    idle = summary["idle_confirmed"]
    confirmed = sum(1 for at in idle.values() if at is not None)
    rolling = summary.get("rolling_reason")
    if summary["stop_reason"]:  # the stop and what it left, in one line
        silent = [wheel for wheel, at in idle.items() if at is None]
        unconfirmed = f"; no IDLE heartbeat from {', '.join(silent)}" if silent else ""
        left = f"; {rolling}" if rolling else ""
        print(f"stopped: {summary['stop_reason']}{left}{unconfirmed}", file=sys.stderr)
        return 1
    if rolling and not args.part_of_run:  # else the run says it
        print(f"warning: {rolling}", file=sys.stderr)
    print(
        f"controller: {summary['ended_by']} after {summary['simulated']:.2f} s of the scenario, "
        f"{confirmed} of {len(idle)} drives confirmed IDLE; outputs in {out.path}/"
    )
    if not args.part_of_run:  # else the run says it
        for warning in [summary.get("limited"), *(summary.get("warnings") or [])]:
            if warning:
                print(f"warning: {warning}", file=sys.stderr)
    if summary.get("limited"):
        return 1
    return 0 if summary["all_idle"] else 1


def _firmware(args: argparse.Namespace) -> int:
    from deploy.record.outputs import RunDirectory, make_directory
    from deploy.runs.nodes import run_firmware

    scenario = config.load(args.config)
    if args.ros:  # a part of a --ros run: the drives report what the bridge publishes
        from deploy.ros import with_drive_reports

        scenario = with_drive_reports(scenario)
    out = None
    if args.out:
        out = RunDirectory(make_directory(Path(args.out)))
    if args.slcan_server:
        from deploy.slcan.bridge import serve_firmware
        from deploy.slcan.server import parse_address

        if args.interface or args.channel:
            raise config.ConfigError("--slcan-server serves its own bus: no --interface/--channel")
        host, port = parse_address(args.slcan_server)
        serve_firmware(
            scenario,
            host,
            port,
            out,
            args.start_at,
            not args.no_noise,
            args.duration,
            announce=lambda text: print(text, flush=True),
            ros=args.ros,
        )
        return 0
    interface = args.interface or scenario.bus.interface
    channel = args.channel or scenario.bus.channel
    serve = None
    if args.serve or args.serve_datagram:
        if args.serve and args.serve_datagram:
            raise config.ConfigError("--serve and --serve-datagram: one bus at a time")

        def serve(url: str) -> None:
            print(f"{'datagram bus' if args.serve_datagram else 'bus server'} on {url}", flush=True)

    run_firmware(
        scenario,
        interface,
        channel,
        out,
        args.start_at,
        not args.no_noise,
        args.duration,
        serve=serve,
        datagram=args.serve_datagram,
        ros=args.ros,
    )
    return 0


def _operator(args: argparse.Namespace) -> int:
    from deploy.operator import send_command

    lines = {
        "mode": lambda: "MODE " + args.mode.upper().replace("-", "_"),
        "status": lambda: "STATUS",
        "stop": lambda: "STOP",
        "resume": lambda: "RESUME",
    }
    reply = send_command(args.connect, lines[args.action](), token=args.token)
    print(reply)
    return 0 if reply.startswith("OK") else 1


def _compare(args: argparse.Namespace) -> int:
    from deploy.record.outputs import make_directory
    from deploy.tools.compare import compare_figure, load_run, table

    directories = [Path(args.dir_a), Path(args.dir_b)]
    runs = [(d.resolve().name, *load_run(d)) for d in directories]
    print(table([(name, summary) for name, summary, _, _ in runs]))
    out = make_directory(Path(args.out)) if args.out else directories[0]
    path = compare_figure(
        [(name, columns, rows) for name, _, columns, rows in runs],
        out / f"compare-{runs[0][0]}-{runs[1][0]}.png",
    )
    print(f"wrote {path}")
    return 0


def _faults(args: argparse.Namespace) -> int:
    from deploy.tools.fault_table import fault_table, format_fault_table

    if args.seeds is not None:
        return _detections(args)
    scenario = config.load(args.config)
    rows = fault_table(scenario, args.seed)
    print(format_fault_table(rows))
    _write_json(args.json, rows)
    return 0


def _seed_count(text: str) -> int:
    """--seeds: a whole number of seeds, 1 to 1000."""
    try:
        count = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a whole number") from None
    if not 1 <= count <= 1000:
        raise argparse.ArgumentTypeError(f"{count}: from 1 to 1000 seeds")
    return count


def _false_alarms(args: argparse.Namespace) -> int:
    from deploy.tools.false_alarms import format_sweep, sweep

    scenario = _scenario(args)
    name = Path(args.config).name

    def progress(case: str) -> None:
        print(f"false-alarms {name}: {case}", file=sys.stderr)

    cases = sweep(scenario, args.seeds, None, progress)
    print(format_sweep(cases))
    rows = [
        {
            "plant": c.plant,
            "seed": c.seed,
            "imu": c.imu,
            "ended_by": c.run.ended_by,
            "stop_reason": c.run.stop_reason,
            "warnings": list(c.run.warnings),
            "margins": c.run.margins,
        }
        for c in cases
    ]
    _write_json(args.json, rows)
    return int(any(c.run.fired for c in cases))


def _detections(args: argparse.Namespace) -> int:
    """faults --seeds: each fault over seeds, with and without the IMU, and target 8's misses."""
    from dataclasses import asdict

    from deploy.tools.fault_table import (
        detection_table,
        format_detection_table,
        on_the_path,
        target_misses,
    )

    scenario = on_the_path(_scenario(args))
    name = Path(args.config).name

    def progress(case: str) -> None:
        print(f"faults {name}: {case}", file=sys.stderr)

    found: dict[str, object] = {}
    for imu in {"no": (False,), "yes": (True,), "both": (False, True)}[args.imu]:
        table = detection_table(scenario, range(args.seeds), imu, progress)
        print(format_detection_table(table, imu))
        for fault, runs in table.items():
            for miss in target_misses(fault, runs):
                print(f"target missed{' (IMU)' if imu else ''}: {miss}")
        found["imu" if imu else "no_imu"] = {k: [asdict(r) for r in v] for k, v in table.items()}
    _write_json(args.json, found)
    return 0


def _speeds(text: str) -> tuple[float, ...]:
    """--speeds: positive numbers separated by commas."""
    try:
        speeds = tuple(float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: numbers separated by commas") from None
    if not speeds or min(speeds) <= 0 or not all(math.isfinite(s) for s in speeds):
        raise argparse.ArgumentTypeError(f"{text!r}: speeds must be finite and > 0")
    return speeds


def _workers(text: str) -> int:
    """argparse type: a count of processes, 1 to 64."""
    try:
        count = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a whole number") from None
    if not 1 <= count <= 64:
        raise argparse.ArgumentTypeError(f"{text!r}: 1 to 64")
    return count


def _energy(args: argparse.Namespace) -> int:
    from deploy.tools.energy import SPEEDS, as_json, energy_table, format_table, ratios
    from deploy.tools.saving import saving

    scenario = config.load(args.config)
    name = Path(args.config).name
    speeds = args.speeds or SPEEDS

    def progress(case: str) -> None:
        print(f"energy {name}: {case}", file=sys.stderr)

    rows = energy_table(scenario, speeds, progress=progress)
    print(format_table(rows))
    result = as_json(rows)
    progress("the modes' saving (the schedule against the run held dexterous)")
    result["saving"] = _saving_line(saving(scenario.model_dump(mode="json")), name)
    print(result["saving"])
    if args.ranges:
        from deploy.tools.energy_ranges import ratio_spreads, saving_spread

        progress(f"over the parameters' ranges ({args.workers} workers)")
        spreads = ratio_spreads(scenario, sorted(ratios(rows)), args.workers)
        result["ranges"] = {s.name: s.text() for s in spreads}
        for spread in spreads:
            print(f"sideways / forward at {spread.name}: {spread.text()}")
        spread = saving_spread(scenario, args.workers)
        result["ranges"]["saving"] = spread.text(1, 100.0, " %")
        print(f"the modes' saving: {result['ranges']['saving']}")
    _write_json(args.json, result)
    if args.figure:
        from deploy.tools.energy import direction_figure, direction_sweep

        sweep = direction_sweep(scenario, speeds, progress=progress)
        path = direction_figure(sweep, Path(args.figure), f"{name}: steady motion over the bus")
        print(f"wrote {path}")
    return 0


def _saving_line(result: Any, name: str) -> str:
    """One line of a Saving (deploy/tools/saving.py)."""
    if not result.reported:
        return f"the modes' saving on {name}: not reported (the held-dexterous run left the path)"
    span = "the whole run" if result.whole else f"{result.start:.1f} to {result.end:.1f} s"
    return (
        f"the modes' saving on {name}: {100 * result.share:.1f} % ({result.scheduled:.0f} J "
        f"against {result.held:.0f} J held dexterous, over {span}; the paths "
        f"{1e3 * result.apart:.1f} mm RMS apart)"
    )


def _identify(args: argparse.Namespace) -> int:
    import can

    from deploy.tools.identify import format_estimates, identify, write_controller

    scenario = config.load(args.config)
    tap = None
    bus_log = None
    if args.out:
        from deploy.bus.buses import TappedBus
        from deploy.bus.buslog import CAN_LOG, BusLog
        from deploy.record.outputs import make_directory

        out = make_directory(Path(args.out))
        bus_log = BusLog(out / CAN_LOG)
        log = bus_log

        def tap(bus: can.BusABC) -> can.BusABC:
            return TappedBus(bus, on_send=lambda m: log.record(m, rx=False), on_recv=log.record)

    if args.energy:
        try:
            return _identify_energy(args, scenario, tap)
        finally:
            if bus_log is not None:
                bus_log.close()
    print(
        f"identify {Path(args.config).name}: the robot drives straight ahead and back "
        "(about 1 m each way: clear the floor, or put it on blocks)",
        file=sys.stderr,
    )

    def progress(line: str) -> None:
        print(f"identify: {line}", file=sys.stderr)

    try:
        result = identify(scenario, args.interface, args.channel, tap, progress=progress)
    finally:
        if bus_log is not None:
            bus_log.close()
    if bus_log is not None and bus_log.error is not None:
        print(f"mecanum-hil: cannot write {bus_log.error}", file=sys.stderr)
    print(format_estimates(result, scenario))
    if args.write and result.unconverged:
        print(f"not written into {args.write}: the fit did not converge", file=sys.stderr)
    elif args.write:
        write_controller(Path(args.write), result.controller_values())
        print(f"wrote the controller values into {args.write}")
    return 0 if result.confirmed_idle and not result.unconverged else 1


def _identify_energy(
    args: argparse.Namespace,
    scenario: config.Scenario,
    tap: Any,
) -> int:
    from deploy.tools.identify_energy import (
        format_fit,
        identify_energy,
        write_scenario,
        written_values,
    )

    spec = scenario.identification
    length, width = spec.area
    print(
        f"identify --energy {Path(args.config).name}: the robot drives forward, sideways, "
        f"diagonally and spins, each both ways, within {length:g} x {width:g} m centred on "
        "where it stands (clear that floor)",
        file=sys.stderr,
    )

    def between(on_stand: bool) -> None:
        where = "on its stand, the wheels free" if on_stand else "on the floor"
        try:
            input(f"identify --energy: put the robot {where}, then press Enter ")
        except EOFError:
            raise config.ConfigError(
                f"identify --energy: no operator to put the robot {where} (stdin closed)"
            ) from None

    def progress(line: str) -> None:
        print(f"identify --energy: {line}", file=sys.stderr)

    result = identify_energy(
        scenario, args.interface, args.channel, tap, between=between, progress=progress
    )
    print(format_fit(result, scenario))
    if args.write:
        values = written_values(result.fit, scenario)
        write_scenario(Path(args.config), Path(args.write), values)
        keys = ", ".join(f"{s}.{k}" for s, section in values.items() for k in section)
        print(f"wrote {args.write}: {Path(args.config).name} with {keys}")
    return 0 if result.confirmed_idle else 1


def _write_json(path: str | None, data: object) -> None:
    """The --json file of a command, when one was asked for."""
    if path:
        from deploy.record.outputs import OutputError

        try:
            Path(path).write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
        except OSError as exc:
            raise OutputError(f"{path}: not written: {exc.strerror}") from None


def _bench(args: argparse.Namespace) -> int:
    from deploy.tools.bench import bench_stress, format_stress, format_table, run_bench
    from deploy.tools.progress import progress_bar

    scenario = config.load(args.config)
    if args.kill_matrix:
        from deploy.tools.kill_matrix import as_json, format_matrix, kill_matrix

        outcomes = kill_matrix(
            scenario,
            args.seed,
            args.moments,
            progress=lambda text: print(f"kill matrix: {text}", file=sys.stderr, flush=True),
        )
        print(format_matrix(outcomes))
        _write_json(args.json, as_json(outcomes))
        return 0
    if args.ros:
        from deploy.tools.ros_bench import bench_ros, format_ros

        ros = bench_ros(scenario, [100.0, 500.0], args.ros_duration, args.realtime_priority)
        print("\n".join(format_ros(ros)))
        _write_json(args.json, {"ros": ros})
        return 0
    if args.stress:
        stress = bench_stress(scenario, args.stress_duration, args.realtime_priority)
        print(format_stress(stress))
        _write_json(args.json, {"stress": stress})
        return 0
    with progress_bar(7, "bench", unit="stages") as update:
        done = {"stages": 0}

        def stage(text: str) -> None:
            update(done["stages"])
            done["stages"] += 1

        results = run_bench(scenario, args.quick, stage, args.realtime_priority)
    print(format_table(results))
    _write_json(args.json, results)
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from deploy.record.outputs import make_directory
    from deploy.tools import campaign
    from deploy.tools.progress import progress_bar
    from deploy.tools.sweep import connect, run_plan
    from mecanum import sweep

    plan = sweep.load(args.sweep)
    out = make_directory(Path(args.out))
    for name in (campaign.RESULTS, campaign.CAMPAIGN, campaign.FIGURE):
        (out / name).unlink(missing_ok=True)  # a previous campaign's outputs would mislead
    runs = out / campaign.RUNS if args.keep_runs else None
    total = len(plan.combinations)
    started = time.perf_counter()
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

            outcome = run_plan(cluster, plan, runs, advance)
    rows = outcome.rows
    campaign.write_results(out / campaign.RESULTS, plan, rows)
    failures = sum(1 for row in rows.values() if row["error"])
    stopped = sum(1 for row in rows.values() if (row["summary"] or {}).get("stop_reason"))
    figure = campaign.save_figure(out / campaign.FIGURE, plan, rows, Path(args.sweep).stem)
    campaign.write_campaign(
        out / campaign.CAMPAIGN,
        {
            "sweep": str(args.sweep),
            "scenario": str(plan.scenario_path),
            "runner": plan.runner,
            "vary": list(plan.keys),
            "runs": total,
            "finished": len(rows),
            "failures": failures,
            "stopped": stopped,
            "retries": outcome.retries,
            "interrupted": outcome.interrupted,
            "wall_time": time.perf_counter() - started,
            "run_wall_time": outcome.wall_time,
            "workers": cluster.workers,
            "scheduler": "local" if cluster.local else cluster.scheduler,
            "figure": campaign.FIGURE if figure is None else None,
        },
    )
    print(
        f"{len(rows)}/{total} runs in {outcome.wall_time:.1f} s: {failures} failed, "
        f"{stopped} stopped, {outcome.retries} retried"
    )
    print(f"outputs in {out}/: results.csv sweep.json" + (" figure.png" if figure is None else ""))
    if figure is not None:
        print(f"no figure: {figure}")
    if outcome.interrupted:
        print("mecanum-hil: interrupted: the finished rows are kept", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0 if failures == 0 else 1


def _check(args: argparse.Namespace) -> int:
    from controller.feasibility import check

    scenario = _scenario(args)
    for line in check(scenario, Path(args.config).name):
        print(f"warning: {line}", file=sys.stderr)
    resolved = scenario.model_dump(mode="json")
    if not args.get:
        print(json.dumps(resolved, indent=2))
        return 0
    for path in args.get:
        value: object = resolved
        for key in path.split("."):
            if not isinstance(value, dict) or key not in value:
                raise config.ConfigError(f"--get {path}: no such key")
            value = value[key]
        print(value if args.raw and isinstance(value, str) else json.dumps(value))
    return 0


def _list(args: argparse.Namespace) -> int:
    kinds: tuple[tuple[catalog.Kind, str], ...] = (("scenario", "scenarios"), ("sweep", "sweeps"))
    for kind, heading in kinds:
        found = catalog.builtins(kind)
        width = max(len(b.name) for b in found)
        print(f"{heading} ({catalog.USAGE[kind]}):")
        for builtin in found:
            print(f"  {builtin.name:<{width}}  {builtin.description}")
    print(f"dbc: {catalog.DBC}, the project's DBC of CAN Simple 0.6")
    print(f"files in {catalog.directory()}/; mecanum-hil copy NAME writes one out to edit")
    return 0


def _copy(args: argparse.Namespace) -> int:
    builtin = None
    if args.name in ("dbc", catalog.DBC, Path(catalog.DBC).stem):
        source = catalog.dbc_path()
    else:
        builtin = catalog.find(args.name.removesuffix(catalog.SUFFIX))
        if builtin is None:
            names = ", ".join(b.name for b in catalog.builtins())
            raise config.ConfigError(f"{args.name}: no built-in of that name ({names}, dbc)")
        source = builtin.path
    target = Path(args.dest)
    if target.is_dir():
        target = target / source.name
    if target.exists() and not args.force:
        raise config.ConfigError(f"{target}: exists (--force replaces it)")
    target.write_bytes(source.read_bytes())
    print(f"wrote {target}")
    if builtin is not None:
        print(f"edit it, then: {catalog.USAGE[builtin.kind].replace('NAME', str(target))}")
    return 0


def _schema(args: argparse.Namespace) -> int:
    from mecanum import sweep
    from mecanum.reference import SECTIONS, SWEEP_SECTIONS, markdown_reference

    if args.markdown:
        print(markdown_reference(SWEEP_SECTIONS if args.sweep else SECTIONS), end="")
    else:
        model = sweep.Sweep if args.sweep else config.Scenario
        print(json.dumps(model.model_json_schema(), indent=2))
    return 0


def _plot(args: argparse.Namespace) -> int:
    from deploy.record.figures import NOISE_FIGURE, save_noise_figure, save_paper_figure
    from deploy.record.outputs import FIGURE, TRACE, read_trace

    directory = Path(args.dir)
    trace_path = directory / TRACE
    if not trace_path.is_file():
        raise config.ConfigError(f"{directory}: no {TRACE} to plot")
    columns, rows = read_trace(trace_path)
    path = save_paper_figure(columns, rows, directory / FIGURE, directory.name)
    if path is None:
        raise config.ConfigError(f"{trace_path}: no rows to plot")
    print(f"wrote {path}")
    noise_path = save_noise_figure(columns, rows, directory / NOISE_FIGURE, directory.name)
    if noise_path is not None:
        print(f"wrote {noise_path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mecanum-hil",
        description="Unified feedback-linearizing control of a Mecanum robot, offline and on CAN.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    simulate = commands.add_parser("simulate", help="offline closed loop (scipy), no bus")
    simulate.add_argument("config", help=CONFIG_HELP)
    simulate.add_argument("--out", required=True, help="output directory")
    simulate.add_argument("--controller", choices=("unified", "naive"), default="unified")
    simulate.add_argument("--no-noise", action="store_true", help="ignore the scenario's noise")
    simulate.add_argument("--viewer", choices=VIEWERS, default="none", help=VIEWER_HELP)
    simulate.add_argument("--duration", **DURATION_OPTION)
    simulate.set_defaults(handler=_simulate)

    run = commands.add_parser("run", help="controller + firmware simulator over a CAN bus")
    run.add_argument("config", help=CONFIG_HELP)
    run.add_argument("--out", required=True, help="output directory")
    mode = run.add_mutually_exclusive_group()
    mode.add_argument("--realtime", action="store_true", help="pace by the wall clock")
    mode.add_argument(
        "--processes", action="store_true", help="controller and firmware as separate processes"
    )
    mode.add_argument(
        "--slcan",
        action="store_true",
        help="real time, the drives behind a simulated SLCAN adapter in their own process",
    )
    run.add_argument("--no-noise", action="store_true", help="ignore the scenario's noise")
    run.add_argument("--viewer", choices=VIEWERS, default="none", help=VIEWER_HELP)
    run.add_argument("--operator-port", type=_port, default=None, help="override operator.port")
    run.add_argument("--duration", **DURATION_OPTION)
    run.add_argument("--ros", action="store_true", help=ROS_HELP)
    run.set_defaults(handler=_run)

    node_options = argparse.ArgumentParser(add_help=False)
    node_options.add_argument("config", help=CONFIG_HELP)
    node_options.add_argument("--interface", help="python-can interface (default: bus.interface)")
    node_options.add_argument("--channel", help="python-can channel (default: bus.channel)")
    node_options.add_argument("--start-at", type=float, help=argparse.SUPPRESS)

    controller = commands.add_parser(
        "controller", parents=[node_options], help="the controller node alone, in real time"
    )
    controller.add_argument("--out", default="runs/controller", help="output directory")
    controller.add_argument(
        "--operator-port", type=_port, default=None, help="override operator.port"
    )
    controller.add_argument("--duration", **DURATION_OPTION)
    controller.add_argument(
        "--lean",
        action="store_true",
        help="no run.rrd and no figure.png (rerun and matplotlib stay unloaded: a small "
        "computer starts and ends sooner; mecanum-hil plot DIR draws the figure later)",
    )
    controller.add_argument("--ros", action="store_true", help=ROS_HELP)
    controller.add_argument("--part-of-run", action="store_true", help=argparse.SUPPRESS)
    controller.set_defaults(handler=_controller)

    firmware = commands.add_parser(
        "firmware-sim",
        parents=[node_options],
        help="the simulated motor drives alone, in real time",
    )
    firmware.add_argument("--out", help="directory for plant.csv (the true pose)")
    firmware.add_argument("--no-noise", action="store_true")
    firmware.add_argument(
        "--duration", type=_seconds, metavar="SECONDS", help="stop after this many seconds"
    )
    firmware.add_argument(
        "--serve",
        action="store_true",
        help="host the bus: a python-can-remote server on 127.0.0.1 (its URL is printed)",
    )
    firmware.add_argument(
        "--serve-datagram",
        action="store_true",
        help="host a two-node bus on 127.0.0.1, one UDP datagram a frame (its URL is printed; "
        "the controller joins it with --interface datagram)",
    )
    firmware.add_argument(
        "--slcan-server",
        metavar="[HOST:]PORT",
        help="serve the drives behind a simulated SLCAN adapter on TCP (loopback; 0: a free port)",
    )
    firmware.add_argument("--ros", action="store_true", help=argparse.SUPPRESS)
    firmware.set_defaults(handler=_firmware)

    operator = commands.add_parser("operator", help="send a command to a running controller")
    operator.add_argument(
        "--connect", default="tcp://127.0.0.1:7700", help="tcp://HOST:PORT or a pyserial URL"
    )
    operator.add_argument("--token", help="shared token (AUTH) for a channel off loopback")
    actions = operator.add_subparsers(dest="action", required=True, metavar="ACTION")
    mode_action = actions.add_parser("mode", help="request a mode")
    mode_action.add_argument("mode", choices=tuple(reversed(MODE_NAMES.values())))
    for name, text in (
        ("status", "print the controller's state"),
        ("stop", "hold the wheels at zero"),
        ("resume", "resume the trajectory"),
    ):
        actions.add_parser(name, help=text)
    operator.set_defaults(handler=_operator)

    compare = commands.add_parser("compare", help="two runs side by side, and their figures")
    compare.add_argument("dir_a")
    compare.add_argument("dir_b")
    compare.add_argument(
        "--out", metavar="DIR", help="folder of compare-A-B.png (default: the first run's)"
    )
    compare.set_defaults(handler=_compare)

    faults = commands.add_parser("faults", help="the standard fault table of a scenario (lockstep)")
    faults.add_argument("config", help=CONFIG_HELP)
    faults.add_argument("--seed", type=int, default=3, help="seed of the random faults")
    faults.add_argument("--json", help="also write the rows to this file")
    faults.add_argument(
        "--seeds",
        type=_seed_count,
        default=None,
        help="the detection table instead: the drives' and the robot's faults over this many "
        "seeds with the scenario's noise, started on its path, the faults from half its "
        "duration (--duration)",
    )
    faults.add_argument(
        "--imu", choices=("no", "yes", "both"), default="both", help="with --seeds: robot.imu"
    )
    faults.add_argument("--duration", **DURATION_OPTION)
    faults.set_defaults(handler=_faults)

    quiet = commands.add_parser(
        "false-alarms",
        help="each check's margin where nothing is wrong: the scenario with its noise over "
        "seeds, on both plants, with and without robot.imu (lockstep)",
    )
    quiet.add_argument("config", help=CONFIG_HELP)
    quiet.add_argument(
        "--seeds", type=_seed_count, default=20, help="seeds of the noise and the IMU"
    )
    quiet.add_argument("--duration", **DURATION_OPTION)
    quiet.add_argument("--json", help="also write the runs to this file")
    quiet.set_defaults(handler=_false_alarms)

    energy = commands.add_parser(
        "energy",
        help="energy per metre of steady motion forward, diagonally, sideways and spinning",
    )
    energy.add_argument("config", help=CONFIG_HELP)
    energy.add_argument(
        "--speeds", type=_speeds, default=None, metavar="V,V,...", help="[m/s] (0.25,0.5,1.0)"
    )
    energy.add_argument("--json", help="also write the rows to this file")
    energy.add_argument(
        "--figure",
        metavar="FILE",
        help="also draw power and energy per metre against the direction of travel (0 to 180 "
        "deg in 15 deg steps: 13 runs a speed more)",
    )
    energy.add_argument(
        "--ranges",
        action="store_true",
        help="also the ratio and the saving over the parameters' ranges (each parameter at "
        "each end: minutes)",
    )
    energy.add_argument(
        "--workers", type=_workers, default=1, help="processes for --ranges (default 1)"
    )
    energy.set_defaults(handler=_energy)

    identify_parser = commands.add_parser(
        "identify",
        parents=[node_options],
        help="measure the drives' lag, dead time and ramp (the robot drives ahead and back)",
    )
    identify_parser.add_argument(
        "--write",
        metavar="FILE",
        help="set the controller values in FILE; with --energy: write the scenario with the "
        "fitted losses and the energy proxy to FILE",
    )
    identify_parser.add_argument(
        "--energy",
        action="store_true",
        help="identify the losses instead (steady motion within identification.area, and the "
        "wheels free on a stand first): their parameters, intervals and the energy proxy",
    )
    identify_parser.add_argument("--out", help="directory for can.log")
    identify_parser.set_defaults(handler=_identify)

    bench = commands.add_parser("bench", help="measure the stack's speed figures")
    bench.add_argument("--config", default=str(DEFAULT_BENCH_CONFIG), help="scenario to measure")
    bench.add_argument("--json", help="also write the figures to this file")
    bench.add_argument(
        "--quick", action="store_true", help="a reduced run (26 s measured, 2 cores at load 2)"
    )
    bench.add_argument(
        "--realtime-priority",
        type=int,
        metavar="N",
        help="SCHED_FIFO priority of the real-time runs",
    )
    bench.add_argument(
        "--stress",
        action="store_true",
        help="real time at 100 and 500 Hz beside CPU, disk and operator stress (instead)",
    )
    bench.add_argument(
        "--ros",
        action="store_true",
        help="only the --ros figures: real time at 100 and 500 Hz without --ros, with it, and "
        "beside a ROS 2 reader that stopped reading (instead)",
    )
    bench.add_argument(
        "--ros-duration", type=float, default=20.0, help="--ros: seconds of each run"
    )
    bench.add_argument(
        "--kill-matrix",
        action="store_true",
        help="kill each process of each real-time runner (SIGKILL) at seeded random instants "
        "and tabulate what each run left (instead)",
    )
    bench.add_argument("--seed", type=int, default=1, help="--kill-matrix: seed of the instants")
    bench.add_argument(
        "--moments",
        type=int,
        default=1,
        help="--kill-matrix: instants per process while it runs, after one in its start-up",
    )
    bench.add_argument(
        "--stress-duration",
        type=_seconds,
        default=60.0,
        metavar="S",
        help="seconds of each stressed run (default 60)",
    )
    bench.set_defaults(handler=_bench)

    sweep = commands.add_parser("sweep", help="a campaign of runs over a grid, on Dask")
    sweep.add_argument(
        "sweep", help="sweep YAML file, or a built-in sweep's name (mecanum-hil list)"
    )
    sweep.add_argument("--out", required=True, help="output directory")
    sweep.add_argument(
        "--workers", type=int, help="worker processes of the local cluster (default: cores)"
    )
    sweep.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler")
    sweep.add_argument("--keep-runs", action="store_true", help="keep each run's directory")
    sweep.add_argument(
        "--dashboard", action="store_true", help="serve Dask's dashboard on 127.0.0.1"
    )
    sweep.set_defaults(handler=_sweep)

    check = commands.add_parser("check", help="validate a scenario and print it resolved")
    check.add_argument("config", help=CONFIG_HELP)
    check.add_argument(
        "--get",
        metavar="KEY.PATH",
        action="append",
        help="print one resolved value as JSON (for scripts); repeated: one a line, in order",
    )
    check.add_argument("--raw", action="store_true", help="with --get: strings without quotes")
    check.add_argument("--duration", **DURATION_OPTION)
    check.set_defaults(handler=_check)

    schema = commands.add_parser("schema", help="print the JSON schema of scenario files")
    schema.add_argument(
        "--markdown",
        action="store_true",
        help="the key reference (docs/scenario-reference.md) instead",
    )
    schema.add_argument("--sweep", action="store_true", help="of sweep files instead")
    schema.set_defaults(handler=_schema)

    listing = commands.add_parser(
        "list", help="the built-in scenarios and sweeps, by name (any CONFIG or SWEEP argument)"
    )
    listing.set_defaults(handler=_list)

    copy = commands.add_parser(
        "copy", help="write a built-in scenario, sweep or the DBC out to edit"
    )
    copy.add_argument("name", help="a name of mecanum-hil list, or dbc")
    copy.add_argument("dest", nargs="?", default=".", help="file or folder (default: here)")
    copy.add_argument("--force", action="store_true", help="replace an existing file")
    copy.set_defaults(handler=_copy)

    plot = commands.add_parser("plot", help="redraw figure.png from a run's trace.csv")
    plot.add_argument("dir")
    plot.set_defaults(handler=_plot)
    return parser


def _resolve_builtins(args: argparse.Namespace) -> None:
    """A CONFIG or SWEEP argument that names no file but a built-in: the built-in's path."""
    if getattr(args, "config", None) is not None:
        args.config = str(catalog.resolve(args.config, "scenario"))
    if getattr(args, "sweep", None) is not None and args.command == "sweep":
        args.sweep = str(catalog.resolve(args.sweep, "sweep"))


RUN_COMMANDS = ("run", "controller", "firmware-sim", "identify")
"""Commands that drive the robot: SIGTERM stops them as Ctrl-C does, from their first line."""


def main(argv: Sequence[str] | None = None) -> int:
    from deploy.lifetime import adopt_child_role
    from deploy.pacing import Terminated, terminate_as_interrupt

    child = adopt_child_role()  # in a process a run started: it dies with the run
    if child:
        from deploy.record.outputs import quiet_output_failures

        quiet_output_failures()  # the run says what could not be written, once
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.debug:
        _debug_logging()
    if args.command in RUN_COMMANDS:
        terminate_as_interrupt()  # systemctl stop during start-up ends the run like Ctrl-C
    try:
        _resolve_builtins(args)
        return int(args.handler(args))
    except MecanumHilError as exc:
        _traceback(args)
        if not isinstance(exc, ReportedError):  # else said by a process of the run already
            print(f"mecanum-hil: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt as exc:
        _traceback(args)
        if child:  # a part of a run, ended by the run: the run reports, in one line
            return 0 if isinstance(exc, Terminated) else EXIT_INTERRUPTED
        name = "SIGTERM" if isinstance(exc, Terminated) else "SIGINT"
        where = f": outputs in {args.out}/" if getattr(args, "out", None) else ""
        print(f"mecanum-hil: interrupted by {name}{where}", file=sys.stderr)
        return EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED


def _traceback(args: argparse.Namespace) -> None:
    """--debug: the traceback of what ended the command, before its usual line and exit status."""
    if args.debug:
        traceback.print_exc()


def _debug_logging() -> None:
    """--debug: the stack's own debug log on stderr (the libraries' stays at warnings)."""
    import logging

    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(name)s: %(message)s"))
    for name in ("mecanum", "controller", "firmware_sim", "deploy"):
        logger = logging.getLogger(name)
        logger.setLevel(logging.DEBUG)
        logger.addHandler(handler)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
