"""The columns of every trace a run writes: offline, a controller's own, and a HIL run's."""

from __future__ import annotations

import math

import numpy as np

from mecanum_hil.controller.columns import CONTROL_COLUMNS
from mecanum_hil.controller.node import RECORD_COLUMNS
from mecanum_hil.firmware_sim.node import PLANT_COLUMNS

NOISE_COLUMNS = ("n1", "n2", "n3")
"""The actuation noise added to u (units of u; zero without noise)."""
TRACE_COLUMNS: tuple[str, ...] = (*CONTROL_COLUMNS, *NOISE_COLUMNS)
"""An offline run (simulate): SI units and radians; the pose is the true one."""
NODE_COLUMNS: tuple[str, ...] = (*RECORD_COLUMNS, "t_node")
"""A controller's own trace: its record and the node time [s] of each row."""
HIL_COLUMNS: tuple[str, ...] = (*NODE_COLUMNS, *PLANT_COLUMNS, "odometry_drift")
"""A HIL run's trace.csv: the controller's row (odometry pose), then the plant's at the row's
time, then the odometry's distance from the true pose at the instant it refers to
(``t_odometry``) [m]: what slip has cost the encoders, not how old their newest frame is."""
_X, _Y, _T_ODOMETRY = (NODE_COLUMNS.index(c) for c in ("x", "y", "t_odometry"))


def hil_row(
    node_row: tuple[float, ...], plant_row: tuple[float, ...], true_xy: tuple[float, float]
) -> tuple[float, ...]:
    """A HIL_COLUMNS row from a NODE_COLUMNS row, the plant's row at its time, and the true
    position [m] at its ``t_odometry``."""
    drift = math.hypot(node_row[_X] - true_xy[0], node_row[_Y] - true_xy[1])
    return (*node_row, *plant_row, drift)


def hil_rows(node_rows: np.ndarray, plant: np.ndarray) -> np.ndarray:
    """HIL_COLUMNS rows from NODE_COLUMNS rows and the plant's trace (time, then
    PLANT_COLUMNS), interpolated at the rows' node times and, for the drift, at their
    ``t_odometry``."""
    t_node, t_odometry = node_rows[:, len(RECORD_COLUMNS)], node_rows[:, _T_ODOMETRY]
    times = plant[:, 0]
    columns = [np.interp(t_node, times, plant[:, i + 1]) for i in range(plant.shape[1] - 1)]
    x_true, y_true = (np.interp(t_odometry, times, plant[:, i]) for i in (1, 2))
    drift = np.hypot(node_rows[:, _X] - x_true, node_rows[:, _Y] - y_true)
    return np.column_stack([node_rows, *columns, drift])
