"""The controller node: one control period's work between the bus and the law.

The node is the hub of the controller's parts: the drive bank (controller/drive_bank.py: frames
in and out, the configuration and its read-back), start-up (controller/startup.py), the fault
monitor and the wheel watch (controller/monitor.py), the stop (controller/shutdown.py), and the
control period, which is the node's own: latest encoder estimates -> wheel angles and speeds ->
odometry pose; the mode supervisor and the unified law on the reference, joined from where the
robot starts (controller/join.py); the demand kept within the robot's limits
(controller/limiter.py); the dynamic extension (v1, v2) integrated; inverse
kinematics; four Set_Input_Vel frames bounded by ``max_wheel_speed``. Stale encoder data, a
silent drive, a drive error or a wheel that does not follow its commands stops the robot and
records why. Every end of a run, the scenario's end included, goes through that same stop (zero
velocity until the wheels rest, then IDLE, confirmed by the heartbeats). The node never reads a
clock: each step is given its time.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Mapping
from enum import Enum
from typing import Any

import can

from mecanum_hil.controller.columns import CONTROL_COLUMNS
from mecanum_hil.controller.commissioning import Commissioning
from mecanum_hil.controller.compensation import Compensation, held_input_state, predicted_pose
from mecanum_hil.controller.drive_bank import Counters, DriveBank, DriveView, state_name
from mecanum_hil.controller.drive_model import DriveParams
from mecanum_hil.controller.following import LIMITED, Following
from mecanum_hil.controller.form import ModelForm, check_sigma
from mecanum_hil.controller.join import Join, plan
from mecanum_hil.controller.limiter import DemandLimiter
from mecanum_hil.controller.limits import RobotLimits, wheel_ramps
from mecanum_hil.controller.monitor import SlipWatch, WheelWatch, fault
from mecanum_hil.controller.odometry import Odometry
from mecanum_hil.controller.setup import build_law, build_supervisor
from mecanum_hil.controller.shutdown import COMPLETED, SHUTDOWN_KEYS, Shutdown
from mecanum_hil.controller.startup import Phase, Startup
from mecanum_hil.controller.supervisor import ModeController
from mecanum_hil.controller.torque_check import STALE as STALE_TORQUE
from mecanum_hil.controller.torque_check import TorqueCheck
from mecanum_hil.controller.trajectories import (
    Desired,
    Reference,
    Replacement,
    Sample,
    SigmaSchedule,
)
from mecanum_hil.controller.witness import Witness
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import SafetyError, SingularityError, StartupError
from mecanum_hil.mecanum.kinematics import WHEELS, body_to_world, forward, inverse
from mecanum_hil.mecanum.protocol import Codec, Command, WheelScaling

__all__ = [
    "COMPLETED", "RECORD_COLUMNS", "SHUTDOWN_KEYS", "ControllerNode", "Counters", "DriveView",
    "NodeState", "state_name",
]  # fmt: skip

RECORD_COLUMNS: tuple[str, ...] = (
    *CONTROL_COLUMNS,
    *(f"wheel_meas_{w.key}" for w in WHEELS),
    "v1_meas",
    "v2_meas",
    "t_odometry",
)
"""One row per running period: odometry pose, commanded and measured wheel speeds [rad/s], the
body's velocity (v1, v2) [m/s] as the encoders measure it (the forward kinematics of the
measured wheel speeds, beside the extension's commanded v1, v2), and the node time the odometry
pose refers to [s] (its newest encoder sample; older than the row when frames were lost)."""
_ENCODER_ESTIMATES = Command.GET_ENCODER_ESTIMATES
_IQ = Command.GET_IQ
_TORQUE_STATES = frozenset(("commissioning", "running", "paused"))
"""The states whose periods request Get_Iq for the torque check (NodeState values)."""
MAX_REPLACEMENTS_KEPT = 100
"""The references taken while the run goes that summary.json lists (all are counted)."""
log = logging.getLogger(__name__)


class NodeState(Enum):
    STARTING = "starting"
    """Waiting for the four heartbeats, their encoder rates and their versions."""
    ARMING = "arming"
    """Configured the drives, waiting for CLOSED_LOOP_CONTROL and the configuration's read-back."""
    COMMISSIONING = "commissioning"
    """Armed: the slow motion of controller.commissioning, checked against the IMU."""
    RUNNING = "running"
    PAUSED = "paused"
    """Operator STOP: wheels held at zero, reference time frozen, drives armed."""
    STOPPING = "stopping"
    """Zero velocity sent to every drive until the wheels rest, then IDLE: waiting for the
    heartbeats to report IDLE."""
    STOPPED = "stopped"
    """The end: every drive reported IDLE, or the wait for it ran out."""


class ControllerNode:
    """Runs the unified law against four CAN Simple drives."""

    def __init__(
        self,
        scenario: config.Scenario,
        bus: can.BusABC,
        codec: Codec | None = None,
        model: ModelForm | None = None,
    ) -> None:
        self.scenario = scenario
        self.bank = DriveBank(scenario, bus, codec)
        self.bus = bus
        self.codec = self.bank.codec
        self.counters = self.bank.counters
        self.drives = self.bank.drives
        self.wheel_of = self.bank.wheel_of
        robot = scenario.robot
        self.geometry = robot.geometry
        self.scaling = WheelScaling.of(robot)
        self.period = scenario.period
        self._init_law(model)
        self._feedback = self.bank.feedback
        self._max_wheel_speed = robot.max_wheel_speed
        start = scenario.initial_state
        self.odometry = Odometry(self.geometry, (start.x, start.y, start.theta))
        self.v1 = self.v2 = 0.0
        """The dynamic extension [m/s]: from the encoders' first readings on."""
        self.state = NodeState.STARTING
        self.startup = Startup(self.bank)
        self.shutdown = Shutdown(self.bank)
        self.watch = WheelWatch(self.bank)
        self.slips = SlipWatch(self.bank)
        self.running_steps = 0
        """Periods run so far: the reference time is running_steps * period [s]."""
        self._last_sigmas = (0.0, 0.0, 0.0)
        """(requested, active sigma, theta_ref) of the last row, for the stop's row."""
        self._lock = threading.Lock()
        self._mode_override: int | None = None
        self._pause_requested = False
        self._init_drive_models()
        self._init_limits()
        self._init_checks(robot)
        self.warnings: list[str] = []
        """What the checks that warn (rather than stop) said first."""
        self.warned_periods = 0
        """Periods a check that warns found a fault."""
        self.limited_reason: str | None = None
        """Why a run that reached its end could not follow (ended_by 'limited'), or None."""

    def _init_law(self, model: ModelForm | None) -> None:
        """The unified law, the mode supervisor, and the reference they track."""
        scenario = self.scenario
        self.law = build_law(scenario, model)
        self.supervisor = build_supervisor(scenario)
        self.mode = ModeController(self.law, self.supervisor)
        self.reference: Desired = Reference(scenario.trajectory)
        """What the law tracks: the scenario's, until one is given while the run goes."""
        self._replacement: Replacement | None = None
        """The reference given last (replace_reference), taken at the next running period."""
        self.replacements: list[dict[str, Any]] = []
        """The first references taken: reference and node time [s], what, the join planned
        [s]."""
        self.replacements_taken = 0
        self.schedule = SigmaSchedule(scenario.sigma)

    def _init_drive_models(self) -> None:
        """The drive models, and the compensation by them when ``controller.compensation``."""
        scenario = self.scenario
        self.models = build_drive_models(scenario)
        """The drive models fed with the commands sent: what the wheel watch compares the
        encoders with, and, with ``controller.compensation``, what the law is compensated by."""
        self.compensation = self.models if scenario.controller.compensation else None
        self._held: tuple[float, float, float] | None = None
        """The input (u1, u2, u3) held over the last period, None before the first and after a
        pause."""

    def _init_limits(self) -> None:
        """The robot's limits on the demand, the join onto the reference, the following."""
        scenario = self.scenario
        settings = scenario.limits
        self.robot_limits = RobotLimits.of(scenario)
        self.limiter = DemandLimiter(self.robot_limits if settings.enabled else None)
        """The law's demand kept within the robot's limits (controller/limiter.py)."""
        self.join: Join | None = None
        """The way onto the reference from where the robot started or resumed."""
        self._joining = settings.enabled and settings.join
        """Plan a join at the next running period."""
        self.following = Following(scenario)

    def _init_checks(self, robot: config.Robot) -> None:
        """The checks beside the encoders': the IMU witness, commissioning, the torque check."""
        scenario = self.scenario
        self.witness: Witness | None = None
        """The body IMU against the wheels, when the robot has one (controller/witness.py)."""
        if robot.imu is not None:
            self.witness = Witness(scenario, self.geometry)
            assert self.bank.imu is not None
            self.witness.view = self.bank.imu
        self.commissioning = (
            Commissioning(self.geometry, self.period, self.robot_limits)
            if scenario.controller.commissioning
            else None
        )
        """The slow motion before the run that checks the configuration against the IMU."""
        self.torque_check: TorqueCheck | None = None
        """The wheels' torques against the configured robot's (controller/torque_check.py)."""
        self._polling_iq = False
        """Whether each period requests Get_Iq by RTR (the drives send none of their own)."""
        self._now = 0.0
        """The period's time [s], for the torques' freshness."""
        if scenario.controller.torque_check != "off":
            nodes = [robot.node_id(w) for w in WHEELS]
            self.torque_check = TorqueCheck(
                scenario, lambda i: f"drive node {self.bank.label(nodes[i])}"
            )
            self._polling_iq = scenario.drive.iq_period == 0.0

    # -- what the runners and the summary read ---------------------------------------------
    @property
    def stop_reason(self) -> str | None:
        return self.shutdown.stop_reason

    @property
    def stop_time(self) -> float | None:
        return self.shutdown.stop_time

    @property
    def ended_by(self) -> str | None:
        return self.shutdown.ended_by

    @property
    def idle_confirmed(self) -> Mapping[int, float]:
        return self.shutdown.idle_confirmed

    @property
    def last_command_at(self) -> float | None:
        return self.bank.last_command_at

    def shutdown_figures(self) -> dict[str, Any]:
        """How the run ended, on the wire (SHUTDOWN_KEYS)."""
        return self.shutdown.figures()

    def drive_figures(self) -> dict[str, Any]:
        """What the drives' configuration and the watches saw: wheels configured again at
        start-up, each wheel's largest departure from its model [rad/s], and the distance the
        encoders disagree by, which slip made, over the run and the most within one
        ``controller.slip_window`` [m]."""
        return {
            "configuration_retries": dict(self.bank.reconfigured),
            "wheel_watch": self.watch.figures(),
            "encoder_disagreement": self.slips.disagreement,
            "encoder_disagreement_window": self.slips.worst,
        }

    # -- operator interface (thread-safe) -------------------------------------------------
    def request_mode(self, sigma: int) -> None:
        with self._lock:
            self._mode_override = check_sigma(sigma)

    def pause(self) -> None:
        with self._lock:
            self._pause_requested = True

    def replace_reference(self, replacement: Replacement) -> None:
        """Track ``replacement`` from the next running period on (a newer one given before
        then takes its place: a queue of one), joined from where the robot is."""
        with self._lock:
            self._replacement = replacement

    def resume(self) -> None:
        with self._lock:
            self._pause_requested = False

    @property
    def tau(self) -> float:
        """Reference time [s]: advances only while running (frozen while paused)."""
        return self.running_steps * self.period

    @property
    def measured_energy(self) -> float | None:
        """Electrical energy the drives reported drawing over the run, from their first report
        to the end [J] (regeneration counts negative); None when no drive reports its power or
        bus current."""
        return self.bank.energy.total(self.drives.values())

    def status(self) -> dict[str, Any]:
        with self._lock:
            supervisor = self.supervisor.status()
            x, y, theta = self.odometry.pose
            return {
                "state": self.state.value,
                **supervisor,
                "t": round(self.tau, 4),
                "pose": [round(x, 4), round(y, 4), round(theta, 4)],
                "v1": round(self.v1, 4),
                "v2": round(self.v2, 4),
                "stop_reason": self.stop_reason,
            }

    # -- the period ----------------------------------------------------------------------
    @property
    def ended(self) -> bool:
        """Whether the run is over: the stop was sent and its wait is done."""
        return self.state is NodeState.STOPPED

    def step(self, t: float) -> tuple[float, ...] | None:
        """One period at node time t [s]; returns a RECORD_COLUMNS row while running.

        The row of the period that stops the robot holds the zero command.
        """
        bank = self.bank
        bank.drain(t)
        state = self.state
        if self.scenario.controller.encoder_polling and state is not NodeState.STOPPED:
            bank.request(_ENCODER_ESTIMATES, bank.drives, t)
        if self._polling_iq and state.value in _TORQUE_STATES:
            try:
                bank.request(_IQ, bank.drives, t)
            except SafetyError as exc:  # the bus refused it: as a refused command
                return self.safe_stop(str(exc), t)
        if state is NodeState.STOPPING:
            self._stopping(t)
            return None
        if state is NodeState.STOPPED:
            return None
        if state is NodeState.STARTING or state is NodeState.ARMING:
            return self._start_up(t)
        reason = fault(bank, t)
        if reason is not None:
            return self.safe_stop(reason, t)
        if state is NodeState.COMMISSIONING:
            try:
                self._commission(t)
            except SafetyError as exc:
                return self.safe_stop(f"commissioning: {exc}", t)
            return None
        if self.tau >= self.scenario.duration - 1e-9:
            return self._end(t)
        pause, override, replacement = self._operator_requests()
        if pause:
            self._paused(t)
            return None
        self.state = NodeState.RUNNING
        try:
            return self._control(t, override, replacement)
        except SingularityError as exc:
            return self.safe_stop(f"singular command: {exc}", t)
        except SafetyError as exc:
            return self.safe_stop(str(exc), t)

    def _stopping(self, t: float) -> None:
        """One period of the stop (controller/shutdown.py), STOPPED once it is done."""
        self._name_reboot(t)
        if self.shutdown.step(t):
            self.state = NodeState.STOPPED

    def _start_up(self, t: float) -> tuple[float, ...] | None:
        """One period of start-up (controller/startup.py), the odometry and the IMU's offsets
        taken meanwhile; RUNNING (or COMMISSIONING) once the drives are armed and confirmed."""
        try:
            started = self.startup.step(t)
        except StartupError:
            raise
        except SafetyError as exc:  # the bus refused the configuration
            return self.safe_stop(str(exc), t)
        self._track_coasting()
        if self.witness is not None and self._at_rest():
            fl, fr, rr, rl = self.bank.wheel_speeds()
            self.witness.at_rest(t, (fl, fr, rr, rl))
        if started:
            self.state = NodeState.RUNNING
            if self.witness is not None:
                self.witness.start()
            self._check_delay()
            if self.commissioning is not None:
                self.state = NodeState.COMMISSIONING
        elif self.startup.phase is Phase.ARMING:
            self.state = NodeState.ARMING
        return None

    def _operator_requests(self) -> tuple[bool, int | None, Replacement | None]:
        """(pause, mode override, the reference to take: none while paused) as the operator
        left them."""
        with self._lock:
            pause, override = self._pause_requested, self._mode_override
            replacement = None if pause else self._replacement
            self._replacement = None if replacement is not None else self._replacement
        return pause, override, replacement

    def _paused(self, t: float) -> None:
        """A paused period: the wheels held at zero; the pause's first also drops the extension,
        the held input, the limiter's and the torque check's state, and rejoins at the resume."""
        if self.state is NodeState.RUNNING:
            self.v1 = self.v2 = 0.0
            self._held = None
            self.limiter.reset()
            if self.torque_check is not None:
                self.torque_check.reset()
            self._joining = self.scenario.limits.enabled and self.scenario.limits.join
        self.state = NodeState.PAUSED
        self._send_wheels((0.0, 0.0, 0.0, 0.0), t)

    def _control(
        self, t: float, override: int | None, replacement: Replacement | None = None
    ) -> tuple[float, ...]:
        """One running period: the feedback, the law, its demand within the limits, the command
        sent; the period's row."""
        tau, h = self.tau, self.period
        requested = self.schedule(tau) if override is None else override
        (px, py, theta), measured, (v1_meas, v2_meas, w_meas) = self._read_feedback()
        if self._held is None:  # the first period, or the first after a pause
            self._start_motion(tau, (px, py, theta), (v1_meas, v2_meas, w_meas))
        if replacement is not None:
            self._replace(t, tau, replacement, (px, py, theta), w_meas)
        if self.witness is not None:
            self._witnessed(t, measured)
        if self.torque_check is not None:
            self._torqued(t, measured)
        sample = self._joined(self.reference(tau))
        self.slips.intended = self._reference_wheels(sample, theta)
        x, law_time, law_sample, heading = self._law_input(t, tau, (px, py, theta), sample)
        with self._lock:
            decision, (u1, u2, u3) = self.mode.step(law_time, x, requested, law_sample)
        theta_ref = decision.orientation(sample)
        wheels, (u1, u2, u3), clipped = self._apply_limits(x, (u1, u2, u3), heading)
        if clipped:
            self.counters.clipped_commands += 1
        self._send_wheels(wheels, t)
        self._held = (u1, u2, u3)
        self._last_sigmas = (requested, decision.sigma, theta_ref[0])
        join = self.join
        scenario_sample = sample if join is None or tau >= join.end else self.reference(tau)
        error = math.hypot(px - scenario_sample.x[0], py - scenario_sample.y[0])
        self.following.note(tau, clipped or self.limiter.scale < 1.0, error)
        row = (
            tau, requested, decision.sigma, scenario_sample.x[0], scenario_sample.y[0],
            scenario_sample.theta[0], theta_ref[0], px, py, theta, self.v1, self.v2, u1, u2, u3,
            *wheels, *measured, v1_meas, v2_meas, self.bank.odometry_at(t),
        )  # fmt: skip
        self.v1 += u1 * h
        self.v2 += u2 * h
        self.running_steps += 1
        return row

    def _reference_wheels(self, sample: Sample, theta: float) -> tuple[float, float, float, float]:
        """The wheel speeds [rad/s] of the reference's motion at ``sample``, in the body frame of
        heading ``theta`` [rad]."""
        vx, vy = sample.x[1], sample.y[1]
        c, s = math.cos(theta), math.sin(theta)
        return inverse(self.geometry, c * vx + s * vy, c * vy - s * vx, sample.theta[1])

    def _read_feedback(
        self,
    ) -> tuple[
        tuple[float, float, float],
        tuple[float, float, float, float],
        tuple[float, float, float],
    ]:
        """The odometry pose (the gyroscope's heading while the wheels slip), the measured wheel
        speeds [rad/s] in wheel order, and the twist they give (v1, v2 [m/s], w [rad/s])."""
        (fl, a), (fr, b), (rr, c), (rl, d) = self._feedback
        turn = None if self.witness is None else self.witness.turn()
        px, py, theta = self.odometry.update(self.bank.wheel_angles(), turn)
        measured = (fl.velocity * a, fr.velocity * b, rr.velocity * c, rl.velocity * d)
        v1_meas, v2_meas, w_meas = forward(self.geometry, *measured)
        return (px, py, theta), measured, (v1_meas, v2_meas, w_meas)

    def _law_input(
        self, t: float, tau: float, pose: tuple[float, float, float], sample: Sample
    ) -> tuple[list[float], float, Sample, float]:
        """The state the law acts on, its time [s] and reference sample, and the heading the
        command acts from [rad]: with ``controller.compensation``, predicted over the dead time
        and half the held input's period (controller/compensation.py). The wheel watch checks
        either way."""
        x = [pose[0], pose[1], pose[2], self.v1, self.v2]
        compensation = self.compensation
        if compensation is None:
            self._watched(t)
            return x, tau, sample, pose[2]
        h = self.period
        x = self._predicted_state(t, x)
        law_time = tau + compensation.dead_time
        heading = x[2]
        sample_time = law_time
        if self._held is not None:
            x = held_input_state(self.law.model.dynamics, law_time, x, self._held, 0.5 * h)
            sample_time += 0.5 * h
        law_sample = sample
        if sample_time != tau:
            law_sample = self._joined(self.reference(sample_time))
        return x, law_time, law_sample, heading

    def _apply_limits(
        self, x: list[float], u: tuple[float, float, float], heading: float
    ) -> tuple[tuple[float, ...], tuple[float, float, float], bool]:
        """The law's input ``u`` kept within the robot's limits (controller/limiter.py), and the
        wheel speeds [rad/s] it commands within ``max_wheel_speed``: (wheels, input applied,
        whether the command was clipped)."""
        h, limiter = self.period, self.limiter
        u1, u2, u3 = limiter.step(x[3], x[4], u)
        wheels = inverse(self.geometry, self.v1, self.v2, u3)
        peak = max(abs(wheels[0]), abs(wheels[1]), abs(wheels[2]), abs(wheels[3]))
        limit = self._max_wheel_speed
        clipped = peak > limit
        if clipped:
            # Scale the twist, not single wheels, so the robot keeps its direction of motion; the
            # extension states take the scaled values so the law does not wind up.
            scale = limit / peak
            wheels = tuple(w * scale for w in wheels)  # type: ignore[assignment]
            self.v1, self.v2, u3 = self.v1 * scale, self.v2 * scale, u3 * scale
            limiter.yaw_rate = u3  # what was sent: the next period's change counts from it
        compensation = self.compensation
        if compensation is not None:
            compensation.expect_heading(heading + u3 * h)
            yaw_slope = compensation.yaw_acceleration(u3)
            start = inverse(self.geometry, self.v1, self.v2, u3 - 0.5 * h * yaw_slope)
            slopes = inverse(self.geometry, u1, u2, yaw_slope)
            wheels, trimmed = compensation.bounded_command(wheels, start, slopes, limit)
            clipped = clipped or trimmed
        return wheels, (u1, u2, u3), clipped

    def _start_motion(
        self, tau: float, pose: tuple[float, float, float], twist: tuple[float, float, float]
    ) -> None:
        """The extension from the encoders' readings (the robot may be moving: a start from
        motion, or coasting through start-up), and the join planned from there."""
        v1, v2, w = twist
        self.v1, self.v2 = v1, v2
        self.limiter.reset(w)
        if not self._joining:
            return
        self._joining = False
        vx, vy = body_to_world(pose[2], v1, v2)
        share = self.scenario.limits.join_share
        self.join = plan(
            self.reference, tau, pose, (vx, vy, w), self.robot_limits, self.scenario.gains, share
        )
        if self.join is not None:
            self.following.join_planned_end = self.join.end
            log.info(
                "joining the reference from %.3f m off in %.2f s",
                math.hypot(*self.join.position),
                self.join.duration,
            )

    def _replace(
        self,
        t: float,
        tau: float,
        replacement: Replacement,
        pose: tuple[float, float, float],
        yaw_rate: float,
    ) -> None:
        """The reference given while the run goes, from this period on, joined from the robot's
        pose and the extension's velocity (controller/join.py) where the limits plan joins."""
        taken = replacement.start(tau, self.reference, self._joined(self.reference(tau)))
        if taken is None:
            return
        self.reference = taken
        self.join = None  # the last join's offset was the old reference's
        limits = self.scenario.limits
        if limits.enabled and limits.join:
            vx, vy = body_to_world(pose[2], self.v1, self.v2)
            self.join = plan(
                taken, tau, pose, (vx, vy, yaw_rate), self.robot_limits, self.scenario.gains,
                limits.join_share,
            )  # fmt: skip
        if self.join is not None:
            self.following.rejoin(self.join.end)
        describe = getattr(taken, "describe", None)
        entry = {
            "t": tau,
            "t_node": t,
            "reference": describe() if describe is not None else type(taken).__name__,
            "join": None if self.join is None else self.join.duration,
        }
        if len(self.replacements) < MAX_REPLACEMENTS_KEPT:
            self.replacements.append(entry)
        self.replacements_taken += 1

    @property
    def round_trip(self) -> float | None:
        """The bus's round trip start-up measured, the shortest of the drives' [s]."""
        trips = [d.round_trip for d in self.drives.values() if d.round_trip is not None]
        return min(trips) if trips else None

    def _commission(self, t: float) -> None:
        """One period of the commissioning motion (controller/commissioning.py)."""
        program, witness = self.commissioning, self.witness
        assert program is not None
        self._track_coasting()
        fl, fr, rr, rl = self.bank.wheel_speeds()
        gyro = None
        if witness is not None:
            witness.check(t, (fl, fr, rr, rl))  # the segments' ends judge: the motion is slow
            gyro = witness.yaw_rate
        torques = None
        if self.torque_check is not None:
            self._torqued(t, (fl, fr, rr, rl))  # wheels that fight: a reversed motor
            torques = self._torques()
        verdict = program.observe(t, (fl, fr, rr, rl), gyro, torques)
        if verdict is not None:
            raise SafetyError(verdict.removeprefix("commissioning: "))
        if program.done:
            self.state = NodeState.RUNNING
            return
        self._send_wheels(inverse(self.geometry, *program.twist(t)), t)

    def _check_delay(self) -> None:
        """Warn where the bus's round trip, less the period the answer waits for the host's
        next read, exceeds what the compensation assumes (controller.dead_time)."""
        settings, trip = self.scenario.controller, self.round_trip
        if settings.delay_tolerance is None or trip is None:
            return
        excess = trip - self.period - settings.dead_time
        if excess > settings.delay_tolerance:
            reason = (
                f"the bus's round trip is {1000 * trip:.0f} ms, {1000 * excess:.0f} ms more than "
                f"the period and controller.dead_time ({1000 * settings.dead_time:g} ms) give: "
                "the compensation assumes too little delay, the tracking will suffer (mecanum-hil "
                "identify measures it)"
            )
            log.info("%s", reason)  # the command that ran the node says it, at its end
            self.warnings.append(reason)

    def _at_rest(self) -> bool:
        """Whether every wheel's latest encoder speed is under ``controller.rest_speed``."""
        rest = self.scenario.controller.rest_speed
        return all(
            drive.encoder_at is not None and abs(drive.velocity * factor) < rest
            for drive, factor in self._feedback
        )

    def _witnessed(self, t: float, measured: tuple[float, float, float, float]) -> None:
        """The wheels against the IMU: a disagreement stops the robot (or warns, once)."""
        assert self.witness is not None
        reason = self.witness.check(t, measured)
        if reason is None:
            return
        if self.scenario.controller.imu_on_fault == "stop":
            raise SafetyError(reason)
        if not self.warnings:  # the command that ran the node says it, at its end
            log.info("%s", reason)
            self.warnings.append(reason)
        self.warned_periods += 1

    def _torqued(self, t: float, speeds: tuple[float, float, float, float]) -> None:
        """The wheels' torques against the configured robot's: wheels that fight each other
        stop the robot (or warn, once: ``controller.torque_check``)."""
        check = self.torque_check
        assert check is not None
        self._now = t
        reason = check.check(speeds, self._torques())
        if reason is None:
            return
        if check.mode == "stop":
            raise SafetyError(reason)
        if not check.warned:  # the command that ran the node says it, at its end
            check.warned = True
            log.info("%s", reason)
            self.warnings.append(reason)
        self.warned_periods += 1

    def _torques(self) -> tuple[float, float, float, float] | None:
        """The wheels' torques [Nm] from the drives' last Get_Iq, None where one is stale."""
        check, t = self.torque_check, self._now
        assert check is not None
        currents = []
        for drive, _ in self._feedback:
            if drive.iq_at is None or t - drive.iq_at > max(STALE_TORQUE, 2.5 * self.period):
                return None
            currents.append(drive.iq)
        return check.torques((currents[0], currents[1], currents[2], currents[3]))

    def _track_coasting(self) -> None:
        """The odometry from the drives' first encoder readings on: a robot that starts moving
        rolls through start-up, its drives IDLE."""
        if all(drive.encoder_at is not None for drive, _ in self._feedback):
            self.odometry.update(self.bank.wheel_angles())

    def _joined(self, sample: Sample) -> Sample:
        return sample if self.join is None else self.join.apply(sample)

    def _end(self, t: float) -> tuple[float, ...] | None:
        """The scenario's end: the normal stop, 'limited' when the robot could not follow."""
        verdict = self.following.verdict()
        row = self.safe_stop(None, t)
        if verdict is not None:  # the command that ran the node says it once, at its end
            log.info("%s", verdict)
            self.shutdown.ended_by = LIMITED
            self.limited_reason = verdict
        return row

    def _predicted_state(self, t: float, x: list[float]) -> list[float]:
        """The state the command will act on (controller/compensation.py)."""
        compensation = self.compensation
        assert compensation is not None
        shifts, offsets = self._watched(t)
        px, py, theta = predicted_pose(self.geometry, (x[0], x[1], x[2]), shifts)
        d1, d2, _ = forward(self.geometry, *offsets)
        self.v1, self.v2 = compensation.align(theta, self.v1, self.v2)
        return [px, py, theta, self.v1 + d1, self.v2 + d2]

    def _watched(self, t: float) -> tuple[list[float], list[float]]:
        """The drive models' prediction over the dead time (wheel-angle increments [rad]) and
        the encoders' departures from them [rad/s], which the wheel watch checks."""
        models, feedback = self.models, self._feedback
        speeds = [drive.velocity * factor for drive, factor in feedback]
        if self.running_steps == 0:
            models.reset(t, speeds)
        models.advance_to(t)
        sampled_at = [t if drive.encoder_at is None else drive.encoder_at for drive, _ in feedback]
        shifts, offsets = models.predict(t, speeds, sampled_at)
        reason = self.watch.check(speeds, offsets)
        if reason is None:
            reason = self.slips.check(speeds)
            wheel = self.watch.departing() if reason is not None else None
            if reason is not None and wheel is not None:  # the slip's likely cause first
                count = self.watch.counts[wheel]
                reason = f"{self.watch.reason(wheel, f'for {count} periods')}; {reason}"
        if reason is not None:
            raise SafetyError(reason)
        return shifts, offsets

    # -- the stop --------------------------------------------------------------------------
    def _name_reboot(self, t: float) -> None:
        """A drive seen restarting during a stop names the stop: its silence while it restarted
        (stale encoder data, no heartbeat) began the stop before it came back."""
        shutdown, bank = self.shutdown, self.bank
        first = shutdown.stop_reason
        if first is None or "rebooted" in first:
            return
        for node, drive in bank.drives.items():
            if drive.rebooted_at is not None:
                stop_time = shutdown.stop_time or t
                line = (
                    f"{bank.reboot_reason(node)} (seen {drive.rebooted_at - stop_time:.2f} s into "
                    f"the stop for {first})"
                )
                log.info("safety stop renamed at t=%.3f: %s", t, line)
                shutdown.stop_reason = shutdown.ended_by = line
                return

    def safe_stop(
        self, reason: str | None, t: float, announce: bool = True
    ) -> tuple[float, ...] | None:
        """Zero the wheels until they rest, then set every drive IDLE, then wait for each to
        report IDLE.

        ``reason`` None is the scenario's normal end; otherwise the first reason is kept in
        ``stop_reason``. Returns the trace row of the zero command when rows were being made.
        ``announce``: log the reason (not when the caller reports it itself, an error raised on).
        """
        if self.state in (NodeState.STOPPING, NodeState.STOPPED):
            return None
        self.shutdown.begin(reason, t, announce)
        self.v1 = self.v2 = 0.0
        if self.shutdown.done:  # nothing commanded by this node: nothing to stop
            self.state = NodeState.STOPPED
            return None
        self.state = NodeState.STOPPING
        return self._stop_row(t) if self.running_steps > 0 else None

    def _stop_row(self, t: float) -> tuple[float, ...]:
        """The trace row of the stop: the last pose and references, every command zero."""
        tau = self.tau
        sample = self.reference(tau)
        px, py, theta = self.odometry.update(self.bank.wheel_angles())
        requested, sigma, theta_ref = self._last_sigmas
        measured = self.bank.wheel_speeds()
        v1_meas, v2_meas, _ = forward(self.geometry, *measured)
        return (
            tau, requested, sigma, sample.x[0], sample.y[0], sample.theta[0], theta_ref,
            px, py, theta, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            *measured, v1_meas, v2_meas, self.bank.odometry_at(t),
        )  # fmt: skip

    def _send_wheels(self, wheels: tuple[float, ...] | list[float], t: float) -> None:
        self.bank.send_wheels(wheels, t)
        if self.models.started:
            self.models.sent(t, wheels)


def build_drive_models(scenario: config.Scenario) -> Compensation:
    """The four drive models of ``controller.*`` (lag, dead time, ramp), fed with the commands
    sent."""
    settings = scenario.controller
    params = [
        DriveParams(settings.drive_lag, settings.dead_time, ramp) for ramp in wheel_ramps(scenario)
    ]
    return Compensation(params, scenario.period)
