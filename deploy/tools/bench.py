"""``mecanum-hil bench``: every speed figure of the stack, measured in one process.

Figures: control-law step (closed form, generic compiled, and a plain numpy reference), the
controller node's whole period, the lockstep real-time factor, real-time jitter, the bus
budget, and the scaling of campaigns on a local Dask cluster. ``--quick`` is a reduced run for
CI smoke use.
"""

from __future__ import annotations

import math
import os
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mecanum_hil.controller.form import ModelForm
from mecanum_hil.controller.generic import compile_system
from mecanum_hil.controller.law import UnifiedLaw
from mecanum_hil.controller.models import MecanumModel, mecanum_point, mecanum_symbolic
from mecanum_hil.controller.setup import build_supervisor, mecanum_gains
from mecanum_hil.controller.supervisor import ModeController
from mecanum_hil.controller.trajectories import Reference
from mecanum_hil.deploy.bus.buses import open_bus, unique_channel
from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.deploy.tools.node_timing import time_node_periods
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import wrap_angle
from mecanum_hil.mecanum.protocol import frame_bits

Timer = Callable[[], int]


def _stats(samples_ns: list[int] | np.ndarray) -> dict[str, float]:
    values = np.asarray(samples_ns, dtype=float) / 1000.0
    return {"median": float(np.median(values)), "p99": float(np.percentile(values, 99))}


def _time_calls(function: Callable[[int], object], calls: int) -> dict[str, float]:
    clock = time.perf_counter_ns
    samples = np.empty(calls, dtype=np.int64)
    for i in range(calls):
        start = clock()
        function(i)
        samples[i] = clock() - start
    return _stats(samples)


def numpy_reference_law(gains: config.Gains) -> Callable[[list[float], int, Any], np.ndarray]:
    """The same unified law written plainly: numpy arrays and numpy.linalg.solve on 3x3."""
    kp = np.array(gains.position_p)
    kd = np.array(gains.position_d)

    def law(x: list[float], sigma: int, sample: Any) -> np.ndarray:
        _, _, theta, v1, v2 = x
        c, s = np.cos(theta), np.sin(theta)
        position = np.array([x[0], x[1]])
        velocity = np.array([v1 * c - v2 * s, v1 * s + v2 * c])
        desired = np.array([sample.x[0], sample.y[0]])
        desired_rate = np.array([sample.x[1], sample.y[1]])
        desired_accel = np.array([sample.x[2], sample.y[2]])
        v_position = desired_accel + kd * (desired_rate - velocity) + kp * (desired - position)
        if sigma == 1:
            v_lower = sample.theta[1] + gains.orientation * wrap_angle(sample.theta[0] - theta)
        else:
            v_lower = -gains.transversal * v2
        matrix = np.array(
            [[c, -s, -v1 * s - v2 * c], [s, c, v1 * c - v2 * s], [0.0, 1.0 - sigma, float(sigma)]]
        )
        return np.linalg.solve(matrix, np.array([*v_position, v_lower]))

    return law


def bench_control_step(scenario: config.Scenario, calls: int) -> dict[str, Any]:
    reference = Reference(scenario.trajectory)
    samples = [reference(0.01 * i) for i in range(1000)]
    rng = np.random.default_rng(0)
    states = [
        [s.x[0] + dx, s.y[0] + dy, th, v1, v2]
        for s, dx, dy, th, v1, v2 in zip(
            samples,
            rng.normal(0, 0.05, 1000),
            rng.normal(0, 0.05, 1000),
            rng.uniform(-math.pi, math.pi, 1000),
            rng.uniform(0.8, 1.4, 1000),
            rng.uniform(-0.2, 0.2, 1000),
            strict=True,
        )
    ]
    gains = mecanum_gains(scenario.gains)
    results: dict[str, Any] = {"calls": calls}
    models: dict[str, ModelForm] = {
        "closed_form": MecanumModel(),
        "generic": compile_system(mecanum_symbolic(), mecanum_point()),
    }
    for name, model in models.items():
        mode = ModeController(UnifiedLaw(model, gains), build_supervisor(scenario))

        def step(i: int, mode: ModeController = mode) -> None:
            sample = samples[i % 1000]
            mode.step(sample.t, states[i % 1000], (i // 500) % 2, sample)

        results[name] = _time_calls(step, calls)
    plain = numpy_reference_law(scenario.gains)
    results["reference_numpy"] = _time_calls(
        lambda i: plain(states[i % 1000], (i // 500) % 2, samples[i % 1000]), calls
    )
    return results


def bench_node_period(scenario: config.Scenario, periods: int) -> dict[str, Any]:
    """ControllerNode.step with four fresh encoder frames each period, over a virtual bus."""
    channel = unique_channel("bench")
    node_bus, drive_bus = open_bus("virtual", channel), open_bus("virtual", channel)
    try:
        samples, node = time_node_periods(scenario, node_bus, drive_bus, periods)
    finally:
        node_bus.shutdown()
        drive_bus.shutdown()
    return {
        **_stats(samples),
        "periods": periods,
        "running_periods": node.running_steps,
        "stop_reason": node.stop_reason,
    }


def _at_rate(
    scenario: config.Scenario, rate: float, duration: float, priority: int | None = None
) -> config.Scenario:
    """The scenario at another control rate, encoders as fast as the loop (at most 1 kHz);
    ``priority``: the SCHED_FIFO priority of its real-time runs."""
    changes = {
        "controller.realtime_priority": priority,
        "controller.rate_hz": rate,
        "drive.encoder_period": max(1.0 / rate, 0.001),
        "drive.physics_step": min(scenario.drive.physics_step, 1.0 / rate),
        "operator.enabled": False,
    }
    return config.override(config.shortened(scenario, duration, longer=True), changes, "bench")


def bench_lockstep(
    scenario: config.Scenario, rates: list[float], duration: float
) -> dict[str, Any]:
    results = {}
    for rate in rates:
        run = InProcessRun(_at_rate(scenario, rate, duration), None, noise=False, operator=False)
        summary = run.run()
        results[f"{rate:g}"] = {
            "realtime_factor": summary["realtime_factor"],
            "simulated": summary["duration"],
            "wall_time": summary["wall_time"],
        }
    return results


def with_plant(scenario: config.Scenario, model: str) -> config.Scenario:
    """``scenario`` on the plant ``model`` (dynamic or kinematic)."""
    return config.override(scenario, {"plant.model": model}, "bench")


def bench_plant_step(scenario: config.Scenario, steps: int) -> dict[str, Any]:
    """One physics step of the simulated drives [us]: the four axes' loops and the drivetrain
    (and the plant alone), driving the robot at speed, for each plant model."""
    results: dict[str, Any] = {"physics_step_s": scenario.physics_step}
    for model in ("dynamic", "kinematic"):
        results[model] = _plant_step(with_plant(scenario, model), steps)
    return results


def _plant_step(scenario: config.Scenario, steps: int) -> dict[str, Any]:
    from mecanum_hil.firmware_sim.axis import Axis, AxisParams
    from mecanum_hil.firmware_sim.mechanics import build
    from mecanum_hil.mecanum.kinematics import WHEELS, inverse
    from mecanum_hil.mecanum.protocol import ControlMode, InputMode, WheelScaling

    dt = scenario.physics_step
    plant = build(scenario)
    params = AxisParams.of(scenario.drive)
    dynamic = scenario.plant.model == "dynamic"
    axes = [Axis(i, params, plant.motor_inertia, dynamic) for i in range(4)]
    scaling = WheelScaling.of(scenario.robot)
    speeds = inverse(scenario.robot.geometry, 0.8, 0.3, 0.2)
    for axis, wheel, speed in zip(axes, WHEELS, speeds, strict=True):
        axis.watchdog_enabled = False
        axis.request_state(8, 0.0)
        axis.control.control_mode = ControlMode.VELOCITY_CONTROL
        axis.control.input_mode = InputMode.VEL_RAMP
        axis.update_mode()
        axis.set_input_vel(scaling.to_motor(wheel, speed), 0.0)
    motor_speed, angle, torque, mean = (
        plant.motor_speed, plant.motor_angle, plant.motor_torque, plant.mean_speed,
    )  # fmt: skip

    def tick(k: int) -> None:
        t = (k + 1) * dt
        laws = [axis.law(t, dt) for axis in axes]
        plant.step(laws, dt)
        for i, axis in enumerate(axes):
            axis.settle(motor_speed[i], angle[i], torque[i], mean[i], dt)

    laws = [axis.law(dt, dt) for axis in axes]
    return {
        "tick": _time_calls(tick, steps),
        "plant": _time_calls(lambda _k: plant.step(laws, dt), steps),
    }


STEADY_AFTER = 3.0
"""Seconds of a real-time run left out of its CPU figures at its start (start-up, arming)..."""
STEADY_BEFORE_END = 1.0
"""...and at its end (the stop), each at most a quarter (a tenth) of the run."""


def steady_window(duration: float) -> tuple[float, float]:
    """The steady part of a real-time run of ``duration`` [s], in its node time [s]."""
    return min(STEADY_AFTER, 0.25 * duration), duration - min(STEADY_BEFORE_END, 0.1 * duration)


def realtime_run(
    scenario: config.Scenario,
    out: Path,
    stress: Callable[[str], object] | None = None,
    exclude: Callable[[], set[int]] = set,
    ros: bool = False,
) -> dict[str, Any]:
    """One --realtime run of ``scenario`` (in ``out``/run), as the CLI runs it.

    ``stress(operator_url)``: started once the operator channel is announced (the stress bench).
    The summary gains ``cpu``: each process's CPU time per period over the run's steady part
    (:func:`cpu_figures`); ``exclude()``: this process's children that are not the run's;
    ``ros``: the run with --ros (deploy/tools/ros_bench.py).
    """
    from mecanum_hil.deploy.record.outputs import RunDirectory
    from mecanum_hil.deploy.runs.separate import STARTUP_GRACE, RealtimeOptions, run_realtime
    from mecanum_hil.deploy.tools.cpu import CpuWindow, in_function

    out.mkdir(parents=True, exist_ok=True)
    directory = RunDirectory(out / "run")
    directory.begin()

    def announce(text: str) -> None:
        if stress is not None and text.startswith("operator channel on "):
            stress(text.split()[-1])

    # The run's t = 0 is STARTUP_GRACE after it is called; a loop that starts later (the
    # recorder's or the drives' imports on a loaded machine) opens the window as late.
    zero = time.monotonic() + STARTUP_GRACE
    begin, end = steady_window(scenario.duration)
    main = threading.main_thread().ident or 0
    window = CpuWindow(
        zero, zero + end, scenario.period, exclude, lambda: in_function(main, "paced_loop"), begin
    )
    try:
        summary = run_realtime(
            scenario,
            directory,
            RealtimeOptions(noise=False, operator_port=0, announce=announce, ros=ros),
        )
    finally:
        window.stop()
    stop_time = summary.get("stop_time")
    figures = window.figures()
    if figures is not None:
        # A run stopped inside the window was stopping, not running: its figures say so.
        figures["steady"] = summary["stop_reason"] is None or (stop_time or 0.0) >= end
        opened, closed = figures.pop("window_monotonic", [zero, zero])
        figures["window_node_time_s"] = [opened - zero, closed - zero]
    summary["cpu"] = figures
    return summary


def period_work(scenario: config.Scenario) -> dict[str, Any]:
    """One period's own work [us median], to set beside the processes' CPU per period: the law
    and supervisor, the controller node's whole step (frames in and out on a virtual bus), one
    physics tick of the simulated drives (the four axes and the plant) for each plant."""
    law = bench_control_step(scenario, 5_000)["closed_form"]["median"]
    node = bench_node_period(scenario, 1_000)["median"]
    plant = bench_plant_step(scenario, 2_000)
    return {
        "law": law,
        "node_step": node,
        "physics_tick": {m: plant[m]["tick"]["median"] for m in ("dynamic", "kinematic")},
        "physics_step_s": max(scenario.physics_step, 0.001),
    }


def bench_realtime(
    scenario: config.Scenario,
    rates: list[float],
    duration: float,
    priority: int | None = None,
    floor_seconds: float | None = None,
) -> dict[str, Any]:
    """--realtime at each of ``rates`` [Hz] for ``duration`` [s], each after the host's floor
    (an empty loop paced the same way, ``floor_seconds``, default ``duration``): lateness,
    misses and each process's CPU per period beside the floor's and a period's own work."""
    from mecanum_hil.deploy.tools.stress import host_floor

    results: dict[str, Any] = {}
    for rate in rates:
        at_rate = _at_rate(scenario, rate, duration, priority)
        floor = host_floor(rate, duration if floor_seconds is None else floor_seconds, priority)
        with tempfile.TemporaryDirectory(prefix="mecanum-bench-") as tmp:
            summary = realtime_run(at_rate, Path(tmp))
        results[f"{rate:g}"] = {
            "jitter_ms": summary.get("jitter_ms"),
            "deadline_misses": summary["deadline_misses"],
            "stop_reason": summary["stop_reason"],
            "realtime_priority": summary["realtime_priority"],
            "memory_locked": summary["memory_locked"],
            "cpu": summary["cpu"],
            "host_floor": floor,
        }
    results["work_us"] = period_work(scenario)
    return results


def bench_stress(
    scenario: config.Scenario, duration: float, priority: int | None = None
) -> dict[str, Any]:
    """100 and 500 Hz real time, ``duration`` [s] each, beside deploy.tools.stress's stressors."""
    from mecanum_hil.deploy.tools import stress

    def run(rate: float, stressors: stress.Stressors) -> dict[str, Any]:
        at_rate = _at_rate(scenario, rate, duration, priority)
        served = config.override(at_rate, {"operator.enabled": True}, "bench")
        with tempfile.TemporaryDirectory(prefix="mecanum-stress-") as tmp:
            return realtime_run(served, Path(tmp), stressors.flood, stressors.pids)

    results = stress.bench_stress(run, [100.0, 500.0], duration, priority)
    results["duration"] = duration
    results["work_us"] = period_work(scenario)
    return results


def bus_budget(scenario: config.Scenario, rates: list[float]) -> dict[str, Any]:
    """Frames per period and bus fraction (worst-case stuffing) with encoders at the loop rate."""
    per_period_bits = 8 * frame_bits(8)  # four Set_Input_Vel and four Get_Encoder_Estimates
    heartbeat_bits = 4 * frame_bits(8) / scenario.drive.heartbeat_period  # [bit/s]
    table: dict[str, Any] = {"frames_per_period": 8, "bits_per_period": per_period_bits}
    for bitrate in (1_000_000, 500_000):
        key = f"{bitrate // 1000}k"
        table[key] = {
            f"{rate:g}": (per_period_bits * rate + heartbeat_bits) / bitrate for rate in rates
        }
        table[key]["max_rate_hz"] = (bitrate - heartbeat_bits) / per_period_bits
    return table


def machine_load() -> dict[str, Any]:
    load1, load5, _ = os.getloadavg()
    return {"cpus": os.cpu_count(), "loadavg_1m": load1, "loadavg_5m": load5}


def run_bench(
    scenario: config.Scenario,
    quick: bool,
    progress: Callable[[str], None] | None = None,
    realtime_priority: int | None = None,
) -> dict[str, Any]:
    def say(text: str) -> None:
        if progress is not None:
            progress(text)

    results: dict[str, Any] = {"quick": quick, "machine_before": machine_load()}
    say("control step")
    results["control_step_us"] = bench_control_step(scenario, 20_000 if quick else 100_000)
    say("node period")
    results["node_period_us"] = bench_node_period(scenario, 2_000 if quick else 20_000)
    say("plant step")
    results["plant_step_us"] = bench_plant_step(scenario, 5_000 if quick else 50_000)
    say("lockstep")
    results["lockstep_realtime_factor"] = bench_lockstep(
        scenario,
        [100.0, 1000.0] if quick else [100.0, 200.0, 500.0, 1000.0],
        5.0 if quick else 60.0,
    )
    other = "kinematic" if scenario.plant.model == "dynamic" else "dynamic"
    results["lockstep_realtime_factor_" + other] = bench_lockstep(
        with_plant(scenario, other), [100.0], 5.0 if quick else 60.0
    )
    say("real time")
    rates = [100.0, 500.0] if quick else [100.0, 500.0, 1000.0]
    results["realtime"] = bench_realtime(scenario, rates, 2.0 if quick else 20.0, realtime_priority)
    say("ros")
    from mecanum_hil.deploy.tools.ros_bench import bench_ros

    ros_rates = [100.0] if quick else [100.0, 500.0]
    results["ros"] = bench_ros(scenario, ros_rates, 2.0 if quick else 20.0, realtime_priority)
    results["bus_load"] = bus_budget(scenario, [100.0, 200.0, 500.0, 1000.0])
    # The node's own work against the time its eight frames hold a 1 Mbit/s bus: below 1 the
    # bus, not the code, bounds the loop rate.
    bus_time_us = results["bus_load"]["bits_per_period"]  # one bit is 1 us at 1 Mbit/s
    results["node_period_us"]["bus_time_us_1M"] = bus_time_us
    results["node_period_us"]["fraction_of_bus_time"] = (
        results["node_period_us"]["median"] / bus_time_us
    )
    say("slcan")
    from mecanum_hil.deploy.tools.slcan_bench import bench_slcan

    results["slcan"] = bench_slcan(scenario, quick)
    results["slcan"]["node_period_us"]["virtual_median"] = results["node_period_us"]["median"]
    say("sweep")
    results["sweep"] = bench_sweep(scenario, quick)
    results["machine_after"] = machine_load()
    return results


ROLES = ("controller", "drives", "recorder")


def format_cpu(results: dict[str, Any]) -> list[str]:
    """CPU per period of each process at each rate, beside the floor's and a period's work."""
    work = results.get("work_us")
    lines = ["  CPU per period [us] (user+system, steady part), by process; the floor's loop:"]
    for rate, v in results.items():
        if not isinstance(v, dict) or "cpu" not in v:
            continue
        cpu = v["cpu"] or {}
        cells = []
        for role in ROLES:
            figure = cpu.get(role)
            cells.append(f"{role} " + ("-" if not figure else f"{figure['us_per_period']:.0f}"))
        floor = (v.get("host_floor") or {}).get("cpu_us_per_period")
        steady = "" if cpu.get("steady", True) else "  (stopped: not steady)"
        floor_text = "-" if floor is None else f"{floor:.0f}"
        lines.append(f"  {rate:>4} Hz  {', '.join(cells)}; floor {floor_text}{steady}")
    if work:
        ticks = work["physics_tick"]
        lines.append(
            f"  a period's work [us median]: law {work['law']:.1f}, node step "
            f"{work['node_step']:.0f}; a physics tick ({1000 * work['physics_step_s']:g} ms) "
            f"dynamic {ticks['dynamic']:.0f}, kinematic {ticks['kinematic']:.0f}"
        )
    return lines


def format_stress(results: dict[str, Any]) -> str:
    lines = [
        f"stressed real time, {results['duration']:g} s each, beside {results['cpu_spinners']} "
        f"CPU spinners, an fsync'ing writer and {results['flood_clients']} operator clients",
        "  rate    jitter ms p50    p99    max  misses  stop  lost rows/frames  flood answers",
    ]
    for rate in ("100", "500"):
        v = results[rate]
        j = v["jitter_ms"] or {"p50": math.nan, "p99": math.nan, "max": math.nan}
        lost = v["recording_lost"] or {"rows": 0, "frames": 0}
        lines.append(
            f"  {rate:>4} Hz  {j['p50']:13.3f} {j['p99']:6.3f} {j['max']:6.3f}  "
            f"{v['deadline_misses']:6}  {v['stop_reason'] or 'none'}  "
            f"{lost['rows']}/{lost['frames']}  {v['flood'].get('answers', 0)}"
        )
    lines.append("  the host's floor (an empty loop, same pacing, priority and stress) and steal:")
    for rate in ("100", "500"):
        v = results[rate]
        floor = v.get("host_floor") or {}
        j = floor.get("jitter_ms") or {"p50": math.nan, "p99": math.nan, "max": math.nan}
        steal = v.get("steal_ms")
        lines.append(
            f"  {rate:>4} Hz  {j['p50']:13.3f} {j['p99']:6.3f} {j['max']:6.3f}  "
            f"{floor.get('deadline_misses', '-'):>6}  steal over the run "
            f"{'-' if steal is None else f'{steal:.0f} ms'}"
        )
    priority = results["100"]["realtime_priority"]
    lines.append(f"  SCHED_FIFO {'on' if priority else 'off'}")
    lines += format_cpu(results)
    return "\n".join(lines)


def _campaign(scenario: config.Scenario, runs: int, workers: int) -> dict[str, Any]:
    """``runs`` offline runs over noise seeds on a fresh local cluster of ``workers``."""
    from mecanum_hil.deploy.tools.sweep import connect, run_plan
    from mecanum_hil.mecanum import sweep

    noisy = {"noise": {"q": 0.0, "k": 1.0}} if scenario.noise is None else {}
    base = config.override(scenario, noisy, "bench").model_dump(mode="json")
    seeds = {"noise.seed": {"range": [1, runs + 1]}}
    spec = sweep.Sweep.model_validate({"scenario": "bench", "runner": "simulate", "vary": seeds})
    plan = sweep.plan(spec, Path("bench.yaml"), base, "bench")
    load = os.getloadavg()[0]
    with connect(workers) as cluster:
        outcome = run_plan(cluster, plan)
    task_times = [row["wall_time"] for row in outcome.rows.values()]
    run = float(np.mean(task_times))
    # What the campaign took beyond its runs' own time, per run: submission, scheduling,
    # transfer of the scenario and the summary, collection.
    overhead = (outcome.wall_time * workers - sum(task_times)) / runs
    return {
        "runs": runs,
        "workers": workers,
        "wall_time_s": outcome.wall_time,
        "run_s": run,
        "overhead_per_run_s": overhead,
        "overhead_fraction": overhead / run,
        "failures": sum(1 for row in outcome.rows.values() if row["error"]),
        # The cores the campaign actually got: below ``workers`` when other work shares them.
        "cores_used": sum(row["cpu_time"] for row in outcome.rows.values()) / outcome.wall_time,
        "loadavg_1m": load,
    }


def bench_sweep(scenario: config.Scenario, quick: bool) -> dict[str, Any]:
    """Campaign scaling, 2 workers against 1, and Dask's cost per run (cluster start excluded).

    --quick: 4 runs of 5 s on 2 workers only (the overhead, no scaling figure).
    """
    if quick:
        two = _campaign(config.shortened(scenario, 5.0, longer=True), 4, 2)
        return {"one_worker": None, "two_workers": two, "speedup": None}
    one = _campaign(scenario, 16, 1)
    two = _campaign(scenario, 16, 2)
    return {
        "one_worker": one,
        "two_workers": two,
        "speedup": one["wall_time_s"] / two["wall_time_s"],
    }


def format_table(results: dict[str, Any]) -> str:
    """The bench's results as the text table it prints."""
    lines = [
        *_step_lines(results), *_realtime_lines(results), *_bus_lines(results),
        *_sweep_lines(results["sweep"]),
    ]  # fmt: skip
    m0, m1 = results["machine_before"], results["machine_after"]
    load = f"load {m0['loadavg_1m']:.2f} before, {m1['loadavg_1m']:.2f} after"
    lines.append(f"machine: {m0['cpus']} CPUs, {load}")
    return "\n".join(lines)


def _step_lines(results: dict[str, Any]) -> list[str]:
    """The control step's, the node period's and the plant step's times; lockstep's speed."""
    step = results["control_step_us"]
    closed, generic, plain = (
        step[k]["median"] for k in ("closed_form", "generic", "reference_numpy")
    )
    node = results["node_period_us"]
    lines = ["control_step_us            median      p99"]
    for name in ("closed_form", "generic", "reference_numpy"):
        lines.append(f"  {name:<24}{step[name]['median']:>7.2f}  {step[name]['p99']:>7.2f}")
    lines += [
        f"  closed form / numpy reference: {closed / plain:.3f}",
        f"  generic / closed form:         {generic / closed:.2f}",
        f"node_period_us             {node['median']:>7.1f}  {node['p99']:>7.1f}",
        f"  of the {node['bus_time_us_1M']:.0f} us its 8 frames take at 1 Mbit/s: "
        f"{node['fraction_of_bus_time']:.2f}",
    ]
    plant = results.get("plant_step_us")
    if plant is not None:
        lines.append(f"plant_step_us (physics step {1000 * plant['physics_step_s']:g} ms)")
        for model in ("dynamic", "kinematic"):
            tick, alone = plant[model]["tick"], plant[model]["plant"]
            lines.append(
                f"  {model:<10} axes and plant {tick['median']:6.2f} median {tick['p99']:6.2f} "
                f"p99; the plant alone {alone['median']:6.2f} median"
            )
    for key in sorted(k for k in results if k.startswith("lockstep_realtime_factor")):
        model = key.removeprefix("lockstep_realtime_factor").lstrip("_") or "scenario's plant"
        lines.append(f"lockstep_realtime_factor ({model})")
        for rate, v in results[key].items():
            lines.append(f"  {rate:>6} Hz  {v['realtime_factor']:7.1f}x")
    return lines


def _realtime_lines(results: dict[str, Any]) -> list[str]:
    """The real-time runs' lateness and deadline misses beside the host's floor; their CPU."""
    lines = ["realtime (lateness ms: p50 p99 max, deadline misses; the host's floor's)"]
    nan = {"p50": math.nan, "p99": math.nan, "max": math.nan}
    for rate, v in results["realtime"].items():
        if rate == "work_us":
            continue
        j = v["jitter_ms"] or nan
        floor = v.get("host_floor") or {}
        f = floor.get("jitter_ms") or nan
        figures = f"{j['p50']:6.3f} {j['p99']:6.3f} {j['max']:6.3f}"
        lines.append(
            f"  {rate:>6} Hz  {figures}  misses {v['deadline_misses']}; floor "
            f"{f['p50']:.3f} {f['p99']:.3f} {f['max']:.3f}, misses "
            f"{floor.get('deadline_misses', '-')}"
        )
    lines += format_cpu(results["realtime"])
    if "ros" in results:
        from mecanum_hil.deploy.tools.ros_bench import format_ros

        lines += format_ros(results["ros"])
    return lines


def _bus_lines(results: dict[str, Any]) -> list[str]:
    """The bus load at each rate and bit rate; the SLCAN adapter's throughput."""
    bus = results["bus_load"]
    lines = ["bus_load (8 frames per period + heartbeats, worst-case stuffing)"]
    for key in ("1000k", "500k"):
        fractions = "  ".join(
            f"{rate} Hz {100 * f:5.1f} %" for rate, f in bus[key].items() if rate != "max_rate_hz"
        )
        lines.append(f"  {key:>5}: {fractions}  ceiling {bus[key]['max_rate_hz']:.0f} Hz")
    if "slcan" in results:
        through, period = results["slcan"]["throughput"], results["slcan"]["node_period_us"]
        lines += [
            "slcan (simulated adapter over TCP, paced at 1 Mbit/s)",
            f"  frames/s to drives {through['to_drives_per_s']:7.0f}, to host "
            f"{through['to_host_per_s']:7.0f}, bus limit {through['bus_limit_per_s']:.0f}",
            f"  node period {period['median']:7.1f} us median, {period['p99']:7.1f} p99 "
            f"(virtual bus {period['virtual_median']:.1f})",
        ]
    return lines


def _sweep_lines(campaign: dict[str, Any]) -> list[str]:
    """The offline campaigns on one and two workers."""
    lines = ["sweep (offline runs over seeds; overhead: Dask's cost per run)"]
    for name in ("one_worker", "two_workers"):
        c = campaign[name]
        if c is not None:
            lines.append(
                f"  {c['workers']} worker(s): {c['runs']} runs in {c['wall_time_s']:.1f} s, "
                f"run {c['run_s']:.2f} s, overhead {1000 * c['overhead_per_run_s']:.1f} ms "
                f"({100 * c['overhead_fraction']:.1f} %), {c['cores_used']:.2f} cores used, "
                f"load {c['loadavg_1m']:.2f}"
            )
    if campaign["speedup"] is not None:
        lines.append(f"  2 workers / 1: {campaign['speedup']:.2f}x")
    return lines
