"""run.rrd: the run as a rerun recording, written to file and optionally shown live.

Entities on the ``sim_time`` timeline [s]: the robot on the plane (footprint, heading, wheels) at
the true pose, and at the odometry pose in HIL; desired, actual and odometry paths; the stretches
where dexterous mode is requested; error, velocity, input and wheel series; the requested and
active mode as state timelines; supervisor events as text. A blueprint lays it out: the plane on
the left, the time series stacked on the right.

Viewers are started only on request, bound to 127.0.0.1, with rerun's analytics disabled.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mecanum_hil.controller.supervisor import SwitchEvent
from mecanum_hil.controller.trajectories import Reference, SigmaSchedule
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import ConfigError
from mecanum_hil.mecanum.kinematics import WHEELS, wrap_angle
from mecanum_hil.mecanum.modes import MODE_NAMES

log = logging.getLogger(__name__)

RECORDING = "run.rrd"
VIEWERS = ("none", "spawn", "web")
MODE_COLORS = {MODE_NAMES[0]: (150, 150, 150), MODE_NAMES[1]: (255, 160, 60)}
WHEEL_COLORS = {
    "fl": (31, 119, 180),
    "fr": (214, 39, 40),
    "rr": (44, 160, 44),
    "rl": (148, 103, 189),
}
ROBOT_COLORS = {"world/robot": (40, 40, 40), "world/odometry_robot": (31, 119, 180)}
"""The true robot, and the robot where its odometry believes it is."""
PATH_STYLES = {"actual": ((20, 20, 20), 0.015), "odometry": ((31, 119, 180), 0.01)}
"""Colour and line radius [m] of each traced path."""
ROBOT_RATE_HZ = 20.0
"""How often the robot's footprint is drawn [Hz]; the series carry every row."""
PATH_EVERY = 0.5
"""How often the growing path strips are re-sent [s]."""


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def disable_analytics(rerun: str) -> None:
    """Opt out of the viewer's usage data before any viewer starts."""
    subprocess.run([rerun, "analytics", "disable"], capture_output=True, check=False, timeout=30)  # noqa: S603


def rerun_executable() -> str:
    """The ``rerun`` command installed with rerun-sdk."""
    for candidate in (
        Path(shutil.which("rerun") or ""),
        Path(sys.executable).parent / "rerun",  # installed beside this interpreter (a venv)
    ):
        if candidate.name and candidate.is_file():
            return str(candidate)
    raise ConfigError("--viewer: the rerun command (from rerun-sdk) is not on PATH")


def place(poses: np.ndarray, outline: np.ndarray) -> np.ndarray:
    """An outline in the robot frame (k, 2) [m] at each pose (n, 3) [m, m, rad]: (n, k, 2)."""
    c, s = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
    a, b = outline[:, 0], outline[:, 1]
    return np.stack([poses[:, 0:1] + c * a - s * b, poses[:, 1:2] + s * a + c * b], axis=-1)


def rectangle(cx: float, cy: float, half_x: float, half_y: float) -> np.ndarray:
    """A closed rectangle (5, 2) centred at (cx, cy) [m]."""
    signs = [(1, 1), (-1, 1), (-1, -1), (1, -1), (1, 1)]
    return np.array([(cx + sx * half_x, cy + sy * half_y) for sx, sy in signs])


def footprint(poses: np.ndarray, lx: float, ly: float) -> np.ndarray:
    """The closed outline of the chassis (n, 5, 2) [m] at each pose (n, 3)."""
    return place(poses, rectangle(0.0, 0.0, lx, ly))


def wheel_outlines(poses: np.ndarray, lx: float, ly: float, r: float) -> np.ndarray:
    """The four wheels as small rectangles, in wheel order: (n * 4, 5, 2) [m]."""
    centres = {"fl": (lx, ly), "fr": (lx, -ly), "rr": (-lx, -ly), "rl": (-lx, ly)}
    per_wheel = [place(poses, rectangle(*centres[w.key], r, 0.4 * r)) for w in WHEELS]
    return np.stack(per_wheel, axis=1).reshape(-1, 5, 2)


class Viewer:
    """A live rerun viewer on 127.0.0.1 (native, or the web viewer), analytics disabled."""

    def __init__(self, viewer: str) -> None:
        if viewer not in VIEWERS or viewer == "none":
            raise ConfigError(f"--viewer {viewer}: expected spawn or web")
        rerun = rerun_executable()
        disable_analytics(rerun)
        grpc_port = _free_port()
        command = [rerun, "--bind", "127.0.0.1", "--port", str(grpc_port)]
        if viewer == "web":
            web_port = _free_port()
            command += ["--serve-web", "--web-viewer-port", str(web_port)]
        # rerun-sdk's own executable, arguments built here: no shell, no outside input.
        quiet = subprocess.DEVNULL
        # A group of its own: the rerun command is a wrapper whose viewer is its child, and a
        # viewer left behind keeps its ports.
        self.process: subprocess.Popen[bytes] | None = subprocess.Popen(  # noqa: S603
            command, stdout=quiet, stderr=quiet, start_new_session=True
        )
        self.grpc_url = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline:
            with socket.socket() as probe:
                if probe.connect_ex(("127.0.0.1", grpc_port)) == 0:
                    break
            time.sleep(0.05)
        else:
            self.close()
            raise ConfigError("--viewer: the rerun viewer did not start within 15 s")
        if viewer == "web":
            quoted = urllib.parse.quote(self.grpc_url, safe="")
            self.url = f"http://127.0.0.1:{web_port}/?url={quoted}"
        else:
            self.url = self.grpc_url

    def close(self) -> None:
        """Stop the viewer and everything it started (its process group)."""
        if self.process is None:
            return
        group = self.process.pid
        with contextlib.suppress(ProcessLookupError):
            os.killpg(group, signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.process.wait(timeout=5)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(group, signal.SIGKILL)  # what is left of the group, if anything
        self.process.wait(timeout=5)
        self.process = None


class Telemetry:
    """Streams trace rows into a rerun recording (file, plus a local viewer on request)."""

    def __init__(
        self,
        path: Path,
        scenario: config.Scenario,
        columns: Sequence[str],
        viewer: str = "none",
        title: str = "mecanum-hil",
        stream_to: str | None = None,
    ) -> None:
        """``stream_to``: the gRPC URL of a viewer started elsewhere (:class:`Viewer`)."""
        import rerun as rr
        import rerun.blueprint as rrb

        if viewer not in VIEWERS:
            raise ConfigError(f"--viewer {viewer}: expected one of {', '.join(VIEWERS)}")
        self.rr = rr
        self.path = path
        self.error: str | None = None
        """``PATH: reason`` when the recording could not be written whole."""
        self.scenario = scenario
        self.columns = list(columns)
        self.index = {name: i for i, name in enumerate(self.columns)}
        self.truth = "x_true" in self.index
        self.measured = "wheel_meas_fl" in self.index
        self.plant = "slip_fl" in self.index
        """The simulated plant's telemetry: slip, roller spin and power per wheel, drift."""
        self.viewer: Viewer | None = None
        self.url: str | None = None
        self.rec = rr.RecordingStream("mecanum-hil", recording_id=f"{title}-{time.time_ns()}")
        sinks: list[Any] = [rr.FileSink(str(path))]
        if viewer != "none":
            self.viewer = Viewer(viewer)
            self.url = self.viewer.url
            stream_to = self.viewer.grpc_url
        if stream_to is not None:
            sinks.append(rr.GrpcSink(stream_to))
        self.rec.set_sinks(*sinks, default_blueprint=self._blueprint(rrb))
        self.rec.send_recording_name(title)
        self._rows: list[Sequence[float]] = []
        self._sent = 0
        self._path_points: dict[str, list[list[float]]] = {"actual": [], "odometry": []}
        # x, y, theta are the true pose offline, the odometry over a bus (with *_true beside).
        self._traced: list[tuple[str, str, str]] = []
        """(path, robot entity, column suffix) of each pose a row carries."""
        if self.truth or not self.measured:
            self._traced.append(("actual", "world/robot", "_true" if self.truth else ""))
        if self.measured:
            self._traced.append(("odometry", "world/odometry_robot", ""))
        """Path points [m] since the last send; the ones sent are in ``_path_arrays``."""
        self._path_arrays = {name: np.empty((0, 2)) for name in self._path_points}
        robot_every = scenario.controller.rate_hz / ROBOT_RATE_HZ
        self._robot_every = max(1, round(robot_every))
        self._path_every = max(1, round(PATH_EVERY * scenario.controller.rate_hz))
        self._row_count = 0
        self._robot_poses: dict[str, list[tuple[float, float, float, float]]] = {
            entity: [] for entity in ROBOT_COLORS
        }
        """(t [s], x [m], y [m], theta [rad]) drawn since the last send, per robot entity."""
        self._last_mode: dict[str, int | None] = {"requested": None, "active": None}
        self._static()

    # -- set-up --------------------------------------------------------------------------
    def _blueprint(self, rrb: Any) -> Any:
        series = [
            rrb.TimeSeriesView(origin="/errors", name="tracking errors"),
            rrb.TimeSeriesView(contents=["/velocity/**", "/input/**"], name="v1, v2, u3"),
            rrb.TimeSeriesView(origin="/wheels", name="wheel speeds [rad/s]"),
        ]
        shares = [3, 3, 3]
        if self.plant:
            series += [
                rrb.TimeSeriesView(origin="/plant/power", name="electrical power [W]"),
                rrb.TimeSeriesView(
                    contents=["/plant/slip/**", "/errors/odometry_drift"],
                    name="slip [m/s], odometry drift [m]",
                ),
                rrb.TimeSeriesView(origin="/plant/roller", name="roller spin [rad/s]"),
            ]
            shares += [2, 2, 2]
        series += [
            rrb.StateTimelineView(origin="/mode", name="mode"),
            rrb.TextLogView(origin="/events", name="supervisor events"),
        ]
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial2DView(origin="/world", name="plane"),
                rrb.Vertical(*series, row_shares=[*shares, 1, 2]),
                column_shares=[3, 2],
            ),
            rrb.BlueprintPanel(state="collapsed"),
            rrb.SelectionPanel(state="collapsed"),
            rrb.TimePanel(state="collapsed"),
        )

    def _static(self) -> None:
        """What does not change over the run: the path, its zones, the series' styles."""
        self._static_path()
        self._static_styles()

    def _static_path(self) -> None:
        """The desired path, and the parts of it where dexterous mode is requested."""
        rr, rec, scenario = self.rr, self.rec, self.scenario
        reference = Reference(scenario.trajectory)
        times = np.arange(0.0, scenario.duration + 1e-9, 0.1)
        desired = [[reference(t).x[0], reference(t).y[0]] for t in times]
        rec.log(
            "world/path/desired",
            rr.LineStrips2D([desired], colors=[(120, 120, 120)], radii=0.02),
            static=True,
        )
        schedule = SigmaSchedule(scenario.sigma)
        zones = []
        current: list[list[float]] = []
        for t, point in zip(times, desired, strict=True):
            if schedule(t) == 1:
                current.append(point)
            elif current:
                zones.append(current)
                current = []
        if current:
            zones.append(current)
        if zones:
            rec.log(
                "world/zones",
                rr.LineStrips2D(
                    zones,
                    colors=[(255, 160, 60, 110)],
                    radii=0.25,
                    labels=["dexterous requested"] * len(zones),
                ),
                static=True,
            )

    def _static_styles(self) -> None:
        """The modes' states and each series' name and colour."""
        rr, rec = self.rr, self.rec
        for name in ("requested", "active"):
            rec.log(
                f"mode/{name}",
                rr.StateConfiguration(
                    values=list(MODE_COLORS),
                    labels=list(MODE_COLORS),
                    colors=list(MODE_COLORS.values()),
                ),
                static=True,
            )
        styles = {
            "errors/position": ("|p_d - p| [m]", (214, 39, 40)),
            "errors/orientation": ("wrap(theta_d - theta) [rad]", (44, 160, 44)),
            "velocity/v1": ("v1 [m/s]", (31, 119, 180)),
            "velocity/v2": ("v2 [m/s]", (255, 127, 14)),
            "input/u3": ("u3 [rad/s]", (23, 190, 207)),
        }
        if self.measured:
            styles["velocity/v1_meas"] = ("v1 measured [m/s]", (15, 60, 90))
            styles["velocity/v2_meas"] = ("v2 measured [m/s]", (128, 64, 7))
        if self.plant:
            styles["errors/odometry_drift"] = ("|odometry - true| [m]", (31, 119, 180))
        for wheel, color in WHEEL_COLORS.items():
            styles[f"wheels/cmd/{wheel}"] = (f"{wheel} commanded", color)
            if self.measured:
                dim = (color[0] // 2, color[1] // 2, color[2] // 2)
                styles[f"wheels/meas/{wheel}"] = (f"{wheel} measured", dim)
            if self.plant:
                for kind in ("slip", "roller", "power"):
                    styles[f"plant/{kind}/{wheel}"] = (f"{wheel} {kind}", color)
        for entity, (name, color) in styles.items():
            rec.log(entity, rr.SeriesLines(names=[name], colors=[color]), static=True)

    # -- rows ----------------------------------------------------------------------------
    def write(self, row: Sequence[float]) -> None:
        """One trace row (columns as given at construction)."""
        self._rows.append(row)
        self._row_count += 1
        col = self.index
        t = row[col["t"]]
        for name, key in (("requested", "sigma_requested"), ("active", "sigma")):
            value = int(row[col[key]])
            if value != self._last_mode[name]:
                self._last_mode[name] = value
                self.rec.set_time("sim_time", duration=t)
                self.rec.log(f"mode/{name}", self.rr.StateChange(state=MODE_NAMES[value]))
        draw = self._row_count % self._robot_every == 1 or self._robot_every == 1
        for path, entity, suffix in self._traced:
            x, y, theta = self._pose(row, suffix)
            self._path_points[path].append([x, y])
            if draw:
                self._robot_poses[entity].append((t, x, y, theta))
        if self._row_count % self._path_every == 0:
            self._send_paths(t)
            self._send_series()
            self._send_robots()

    def _pose(self, row: Sequence[float], suffix: str) -> tuple[float, float, float]:
        col = self.index
        return row[col["x" + suffix]], row[col["y" + suffix]], row[col["theta" + suffix]]

    def _send_robots(self) -> None:
        """The buffered robot poses as columns: one send per entity, not three logs per pose."""
        rr, robot = self.rr, self.scenario.robot
        lx, ly = robot.half_length, robot.half_width
        for entity, poses in self._robot_poses.items():
            if not poses:
                continue
            color = ROBOT_COLORS[entity]
            times = rr.TimeColumn("sim_time", duration=[pose[0] for pose in poses])
            count = len(poses)
            at = np.array([pose[1:] for pose in poses])
            self.rec.send_columns(
                f"{entity}/footprint",
                indexes=[times],
                columns=rr.LineStrips2D.columns(
                    strips=footprint(at, lx + 0.05, ly + 0.05),
                    colors=[color] * count,
                    radii=[0.015] * count,
                ).partition([1] * count),
            )
            heading = 0.6 * np.stack([np.cos(at[:, 2]), np.sin(at[:, 2])], axis=-1)
            self.rec.send_columns(
                f"{entity}/heading",
                indexes=[times],
                columns=rr.Arrows2D.columns(
                    origins=at[:, :2], vectors=heading, colors=[color] * count
                ).partition([1] * count),
            )
            wheels = wheel_outlines(at, lx, ly + 0.02, robot.wheel_radius)
            self.rec.send_columns(
                f"{entity}/wheels",
                indexes=[times],
                columns=rr.LineStrips2D.columns(
                    strips=wheels,
                    colors=list(WHEEL_COLORS.values()) * count,
                    radii=[0.01] * len(wheels),
                ).partition([len(WHEELS)] * count),
            )
            poses.clear()

    def _send_paths(self, t: float) -> None:
        """The paths so far, each as one strip (the viewer shows the latest at every time)."""
        rr = self.rr
        self.rec.set_time("sim_time", duration=t)
        for name, (color, radius) in PATH_STYLES.items():
            points = self._path_points[name]
            if not points:
                continue
            # Only the points since the last send are converted; the rest is kept as an array.
            self._path_arrays[name] = np.concatenate(
                [self._path_arrays[name], np.asarray(points, dtype=float).reshape(-1, 2)]
            )
            points.clear()
            strip = self._path_arrays[name][np.newaxis]
            self.rec.log(f"world/path/{name}", rr.LineStrips2D(strip, colors=[color], radii=radius))

    def _send_series(self) -> None:
        rr, col = self.rr, self.index
        rows = np.asarray(self._rows[self._sent :], dtype=float)
        if rows.size == 0:
            return
        self._sent = len(self._rows)
        suffix = "_true" if self.truth else ""
        times = rr.TimeColumn("sim_time", duration=rows[:, col["t"]])
        error = np.hypot(
            rows[:, col["x_d"]] - rows[:, col["x" + suffix]],
            rows[:, col["y_d"]] - rows[:, col["y" + suffix]],
        )
        orientation = np.array(
            [
                wrap_angle(d - a)
                for d, a in zip(
                    rows[:, col["theta_d"]], rows[:, col["theta" + suffix]], strict=True
                )
            ]
        )
        series = {
            "errors/position": error,
            "errors/orientation": orientation,
            "velocity/v1": rows[:, col["v1"]],
            "velocity/v2": rows[:, col["v2"]],
            "input/u3": rows[:, col["u3"]],
        }
        if self.measured:
            series["velocity/v1_meas"] = rows[:, col["v1_meas"]]
            series["velocity/v2_meas"] = rows[:, col["v2_meas"]]
        if self.plant:
            series["errors/odometry_drift"] = rows[:, col["odometry_drift"]]
        for wheel in WHEELS:
            series[f"wheels/cmd/{wheel.key}"] = rows[:, col[f"wheel_{wheel.key}"]]
            if self.measured:
                series[f"wheels/meas/{wheel.key}"] = rows[:, col[f"wheel_meas_{wheel.key}"]]
            if self.plant:
                for kind in ("slip", "roller", "power"):
                    series[f"plant/{kind}/{wheel.key}"] = rows[:, col[f"{kind}_{wheel.key}"]]
        for entity, values in series.items():
            self.rec.send_columns(
                entity, indexes=[times], columns=rr.Scalars.columns(scalars=values)
            )

    def events(
        self,
        events: Sequence[SwitchEvent],
        stop_reason: str | None = None,
        stop_time: float | None = None,
    ) -> None:
        """Supervisor events (and a stop) as text log entries at their times."""
        rr = self.rr
        for event in events:
            self.rec.set_time("sim_time", duration=event.t_active)
            text = (
                f"{MODE_NAMES[event.from_sigma]} -> {MODE_NAMES[event.to_sigma]}: {event.reason} "
                f"(requested at {event.t_requested:.2f} s)"
            )
            level = "WARN" if event.reason.startswith("fallback") else "INFO"
            self.rec.log("events", rr.TextLog(text, level=level))
        if stop_reason:
            self.rec.set_time("sim_time", duration=stop_time or 0.0)
            self.rec.log("events", rr.TextLog(f"stopped: {stop_reason}", level="ERROR"))

    def close(self) -> None:
        """Send what is buffered and flush the file; idempotent."""
        if self.rec is None:
            return
        if self._rows:
            self._send_paths(self._rows[-1][self.index["t"]])
        self._send_series()
        self._send_robots()
        try:
            self.rec.flush(timeout_sec=30.0)
        except RuntimeError as exc:  # its file writer failed (a full disk): said, not raised
            self.error = f"{self.path}: {exc}"
        self.rec.disconnect()
        self.rec = None  # type: ignore[assignment]

    def close_viewer(self) -> None:
        if self.viewer is not None:
            self.viewer.close()


def record_trace(
    path: Path,
    scenario: config.Scenario,
    columns: Sequence[str],
    rows: np.ndarray,
    events: Sequence[SwitchEvent],
    viewer: str = "none",
    title: str = "mecanum-hil",
    stop: tuple[str | None, float | None] = (None, None),
) -> Telemetry:
    """A finished trace as a recording; returns the (closed) telemetry, its viewer still up."""
    telemetry = Telemetry(path, scenario, columns, viewer, title)
    try:
        for row in rows:
            telemetry.write(row)
        telemetry.events(events, *stop)
    finally:
        telemetry.close()
    return telemetry
