"""The columns of every trace a run writes: offline, a controller's own, and a HIL run's."""

from __future__ import annotations

from controller.columns import CONTROL_COLUMNS
from controller.node import RECORD_COLUMNS

NOISE_COLUMNS = ("n1", "n2", "n3")
"""The actuation noise added to u (units of u; zero without noise)."""
TRACE_COLUMNS: tuple[str, ...] = (*CONTROL_COLUMNS, *NOISE_COLUMNS)
"""An offline run (simulate): SI units and radians; the pose is the true one."""
TRUTH_COLUMNS = ("x_true", "y_true", "theta_true")
NODE_COLUMNS: tuple[str, ...] = (*RECORD_COLUMNS, "t_node")
"""A controller's own trace: its record and the node time [s] of each row."""
PLANT_COLUMNS: tuple[str, ...] = (*TRUTH_COLUMNS, *NOISE_COLUMNS)
"""What the simulated drives' plant adds to a HIL row: the true pose and the noise."""
HIL_COLUMNS: tuple[str, ...] = (*NODE_COLUMNS, *PLANT_COLUMNS)
"""A HIL run's trace.csv: the controller's row (odometry pose), then the plant's."""
