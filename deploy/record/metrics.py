"""The figures of summary.json, computed from a trace."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from mecanum_hil.controller.supervisor import SwitchEvent
from mecanum_hil.deploy.record.columns import TRACE_COLUMNS
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import WHEELS


def _col(trace: np.ndarray, name: str, columns: Sequence[str] = TRACE_COLUMNS) -> np.ndarray:
    return trace[:, list(columns).index(name)]


def energy(
    scenario: config.Scenario, trace: np.ndarray, columns: Sequence[str] = TRACE_COLUMNS
) -> float:
    """Integral of the power proxy P = F (|v1| + c_t |v2|) + T |u3| [J] (config.Energy)."""
    spec = scenario.energy
    power = spec.sagittal_force * (
        np.abs(_col(trace, "v1", columns))
        + spec.transversal_factor * np.abs(_col(trace, "v2", columns))
    ) + spec.yaw_torque * np.abs(_col(trace, "u3", columns))
    return float(np.trapezoid(power, _col(trace, "t", columns)))


def position_errors(
    trace: np.ndarray, columns: Sequence[str] = TRACE_COLUMNS, suffix: str = ""
) -> np.ndarray:
    """|p_d - p| [m] per row; ``suffix`` picks another pose (``_true`` in HIL traces)."""
    return np.hypot(
        _col(trace, "x_d", columns) - _col(trace, "x" + suffix, columns),
        _col(trace, "y_d", columns) - _col(trace, "y" + suffix, columns),
    )


def max_v2_jump(trace: np.ndarray, columns: Sequence[str] = TRACE_COLUMNS) -> float:
    """The largest change of v2 between the rows around any change of the active sigma [m/s]."""
    sigma, v2 = _col(trace, "sigma", columns), _col(trace, "v2", columns)
    switches = np.flatnonzero(np.diff(sigma) != 0) + 1
    if switches.size == 0:
        return 0.0
    return float(np.max(np.abs(v2[switches] - v2[switches - 1])))


RUN_SUMMARY_KEYS: tuple[str, ...] = (
    "controller", "mode", "duration", "settle_time", "rms_position_error", "max_position_error",
    "peak_wheel_speed", "peak_yaw_rate", "max_v2_jump", "energy", "energy_measured",
    "energy_account", "odometry_drift", "peak_slip", "switches",
    "frames_tx", "frames_rx", "bus_load", "clipped_commands", "shaped_commands",
    "limited_commands", "limited_share", "min_scale", "join", "join_end", "rms_after_join",
    "limited", "imu", "warnings", "warned_periods", "round_trip", "send_retries",
    "bad_frames", "foreign_frames", "drive_refusals",
    "faults", "wall_time", "realtime_factor", "deadline_misses", "jitter_ms",
    "realtime_priority", "scheduler_slice", "memory_locked", "recording_lost",
    "stop_reason", "stop_time", "configuration_retries", "wheel_watch", "encoder_disagreement",
    "encoder_disagreement_window",
    "ended_by", "stop_commanded_at", "idle_commanded_at", "idle_confirmed", "all_idle",
    "idle_latency", "speed_at_end", "left_rolling", "rolling_reason", "brake", "error",
    "pids", "operator_refused", "process_died", "ros",
)  # fmt: skip
"""The keys of every HIL run's summary.json, whatever the runner: one that does not apply to a
runner (jitter in lockstep, faults without a faults section) is null, never absent."""


def complete_run_summary(summary: dict[str, Any]) -> dict[str, Any]:
    """``summary`` with every key of RUN_SUMMARY_KEYS, in that order, then any others."""
    complete = {key: summary.get(key) for key in RUN_SUMMARY_KEYS}
    complete.update((key, value) for key, value in summary.items() if key not in complete)
    return complete


def realtime_factor(simulated: float, wall_time: float) -> float | None:
    """Simulated over wall time; None when no wall time was measured."""
    return simulated / wall_time if wall_time > 0 else None


def summarize(
    scenario: config.Scenario,
    trace: np.ndarray,
    events: Sequence[SwitchEvent],
    dexterous_trace: np.ndarray | None = None,
    columns: Sequence[str] = TRACE_COLUMNS,
    pose_suffix: str = "",
) -> dict[str, Any]:
    """The summary keys common to ``simulate`` and ``run``."""
    if trace.size == 0:  # stopped before its first row: every figure is unknown, none is zero
        empty: dict[str, Any] = {
            "duration": 0.0, "settle_time": scenario.settle_time, "peak_wheel_speed": None,
            "peak_yaw_rate": None, "max_v2_jump": None, "rms_position_error": None,
            "max_position_error": None, "switches": [e.as_dict() for e in events], "energy": 0.0,
        }  # fmt: skip
        if dexterous_trace is not None:
            empty["energy_dexterous_only"] = None
        return empty
    t = _col(trace, "t", columns)
    settled = t >= scenario.settle_time
    errors = position_errors(trace, columns, pose_suffix)[settled]
    wheels = np.column_stack([_col(trace, f"wheel_{w.key}", columns) for w in WHEELS])
    summary: dict[str, Any] = {
        "duration": float(t[-1]),
        "settle_time": scenario.settle_time,
        "peak_wheel_speed": float(np.max(np.abs(wheels))),
        "peak_yaw_rate": float(np.max(np.abs(_col(trace, "u3", columns)))),
        "max_v2_jump": max_v2_jump(trace, columns),
        # None when the run ended before settle_time (a stop): no settled figure exists.
        "rms_position_error": float(np.sqrt(np.mean(errors**2))) if errors.size else None,
        "max_position_error": float(np.max(errors)) if errors.size else None,
        "switches": [event.as_dict() for event in events],
        "energy": energy(scenario, trace, columns),
    }
    if dexterous_trace is not None:
        summary["energy_dexterous_only"] = energy(scenario, dexterous_trace, columns)
    if "odometry_drift" in columns:
        drift = _col(trace, "odometry_drift", columns)
        summary["odometry_drift"] = {"final": float(drift[-1]), "max": float(np.max(drift))}
        slips = np.column_stack([_col(trace, f"slip_{w.key}", columns) for w in WHEELS])
        summary["peak_slip"] = float(np.max(np.abs(slips)))
    return summary
