"""ROS 2 for the stack (``--ros``): the controller's state on topics, sigma, STOP, RESUME and a
path from ROS 2 (docs/ros2.md).

The control loop never touches DDS: each period it puts one small typed record
(:data:`deploy.ros.records.RECORD_DTYPE`) into a bounded ring in shared memory, as it does for the
recorder (deploy/record/recorder.py), and a process of its own (:mod:`deploy.ros.node`) runs
the ROS 2 node, its executor and its publishers. What the node takes (a sigma request, STOP,
RESUME, a path) comes back over a pipe as operator lines, executed by the controller's
process through the operator channel's own rules (:mod:`deploy.operator`).
"""

from __future__ import annotations

import importlib.util

from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import ConfigError

INSTALL = "pip install 'mecanum-hil[ros]'"
MODULES = (
    "rclpy", "std_msgs", "std_srvs", "geometry_msgs", "nav_msgs", "sensor_msgs",
    "diagnostic_msgs", "rosgraph_msgs", "rmw_fastrtps_cpp",
)  # fmt: skip
"""What ``--ros`` imports (the wheels of the ``ros`` extra)."""


def missing() -> list[str]:
    """The modules of :data:`MODULES` that cannot be found (none: the extra is installed)."""
    absent = []
    for name in MODULES:
        try:
            found = importlib.util.find_spec(name) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            absent.append(name)
    return absent


def require() -> None:
    """A ConfigError (one line, exit 2) unless ROS 2's wheels are installed."""
    absent = missing()
    if absent:
        raise ConfigError(
            f"--ros needs ROS 2's Python wheels ({', '.join(absent)} not found): {INSTALL}"
        )


def with_drive_reports(scenario: config.Scenario) -> config.Scenario:
    """The scenario whose simulated drives send what ``--ros`` publishes: Get_Iq (the joints'
    effort) at the encoders' rate, Get_Temperature (the drives' diagnostics) at the diagnostics
    rate; a period the scenario sets already is kept. Get_Bus_Voltage_Current is left as the
    scenario has it: a drive's first power report is the one its energy is counted from, and
    a slow one would take the place of Get_Powers."""
    drive = scenario.drive
    periods = {
        "drive.iq_period": drive.iq_period or drive.encoder_period or scenario.period,
        "drive.temperature_period": drive.temperature_period
        or 1.0 / scenario.ros.diagnostics_rate_hz,
    }
    return config.override(scenario, periods, "--ros")
