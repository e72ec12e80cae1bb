"""References given while the run goes (controller/replacement.py): a timed path, a teleop twist,
taken by the node at a period boundary and joined from where the robot is."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from mecanum_hil.controller.replacement import (
    PathRequest,
    TimedPath,
    Twist,
    TwistRequest,
    path_refusal,
)
from mecanum_hil.controller.trajectories import Sample
from mecanum_hil.deploy.record.columns import HIL_COLUMNS
from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import ConfigError
from tests.conftest import scenario_data

TIMES = [0.0, 1.5, 3.0, 4.5]
POSES = [(0.0, 0.0, 0.0), (0.6, 0.3, 0.2), (1.2, 0.3, 0.4), (1.5, 0.0, 0.4)]


def test_a_path_is_the_clamped_spline_through_its_poses_at_their_times() -> None:
    path = TimedPath([10.0 + t for t in TIMES], POSES, start=2.0)  # stamps: relative times
    spline = CubicSpline(TIMES, np.array(POSES), bc_type="clamped")
    for s in np.linspace(0.01, 4.49, 97):
        sample = path(2.0 + s)
        assert [sample.x[0], sample.y[0], sample.theta[0]] == pytest.approx(spline(s), abs=1e-12)
        assert [sample.x[1], sample.y[1], sample.theta[1]] == pytest.approx(spline(s, 1), abs=1e-12)
        assert [sample.x[2], sample.y[2]] == pytest.approx(spline(s, 2)[:2], abs=1e-12)
    before, after = path(1.0), path(9.0)
    assert (before.x, before.y, before.theta) == ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0))
    assert (after.x[0], after.y[0], after.theta) == (1.5, 0.0, (0.4, 0.0)) and after.speed == 0
    assert path.end == 6.5


def test_a_path_yaw_is_unwrapped_across_pi() -> None:
    path = TimedPath([0.0, 1.0, 2.0], [(0, 0, 3.0), (1, 0, -3.0), (2, 0, -2.9)])
    assert path(1.0 - 1e-9).theta[0] == pytest.approx(2 * math.pi - 3.0, abs=1e-6)
    assert max(abs(path(s).theta[1]) for s in np.linspace(0.01, 1.99, 50)) < 1.0


@pytest.mark.parametrize(
    ("times", "poses", "reason"),
    [
        ([0.0], [(0, 0, 0)], "a path needs at least 2 poses, this one has 1"),
        (
            [0.0, 1.0, 1.0],
            [(0, 0, 0)] * 3,
            "the stamps must increase (by 1 ms at least): pose 2 is +0.000000 s after pose 1",
        ),
        (
            [0.0, 2.0, 1.0],
            [(0, 0, 0)] * 3,
            "the stamps must increase (by 1 ms at least): pose 2 is -1.000000 s after pose 1",
        ),
        ([0.0, 1.0], [(0, 0, 0), (math.nan, 0, 0)], "a path's stamps and poses must be finite"),
    ],
)
def test_a_path_that_cannot_be_followed_is_refused_in_one_line(
    times: list[float], poses: list[tuple[float, float, float]], reason: str
) -> None:
    assert path_refusal(times, poses) == reason
    with pytest.raises(ConfigError, match="^" + re.escape(reason)):
        TimedPath(times, poses)


def test_a_body_twist_moves_the_reference_along_an_arc_then_holds() -> None:
    here = (1.0, 2.0, 0.5)
    twist = Twist(here, (0.4, 0.1, 0.3), "body", start=5.0, hold=7.0)
    # The position's derivatives are the velocity and acceleration it gives (finite differences).
    h = 1e-5
    for t in (5.2, 6.0, 6.9):
        a, b, c = twist(t - h), twist(t), twist(t + h)
        assert b.x[1] == pytest.approx((c.x[0] - a.x[0]) / (2 * h), abs=1e-6)
        assert b.y[1] == pytest.approx((c.y[0] - a.y[0]) / (2 * h), abs=1e-6)
        assert b.x[2] == pytest.approx((c.x[1] - a.x[1]) / (2 * h), abs=1e-5)
        theta = 0.5 + 0.3 * (t - 5.0)  # the body's x along the reference's heading
        assert (b.x[1], b.y[1]) == pytest.approx(
            (0.4 * math.cos(theta) - 0.1 * math.sin(theta),
             0.4 * math.sin(theta) + 0.1 * math.cos(theta)), abs=1e-12,
        )  # fmt: skip
    held, later = twist(7.0), twist(30.0)
    assert (held.x[0], held.y[0], held.theta[0]) == (later.x[0], later.y[0], later.theta[0])
    assert later.speed == 0 and later.theta[1] == 0 and later.theta[0] == pytest.approx(1.1)
    world = Twist(here, (0.4, 0.1, 0.0), "world", start=5.0, hold=7.0)(6.0)
    assert (world.x[0], world.y[0]) == pytest.approx((1.4, 2.1))


def test_the_same_twist_renewed_extends_its_hold_without_a_new_start() -> None:
    request = TwistRequest((0.3, 0.0, 0.0), "world", timeout=0.5)
    here = Sample(1.0, (2.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.2, 0.0))
    first = request.start(1.0, lambda t: here, here)
    assert isinstance(first, Twist) and first.hold == 1.5
    assert request.start(1.3, first, first(1.3)) is None and first.hold == 1.8
    other = TwistRequest((0.0, 0.3, 0.0), "world", timeout=0.5).start(1.4, first, first(1.4))
    assert isinstance(other, Twist) and other.origin[0] == pytest.approx(2.0 + 0.3 * 0.4)
    stale = request.start(2.0, first, first(2.0))  # held already: a new start from there
    assert isinstance(stale, Twist) and stale.start == 2.0


def _run(duration: float) -> InProcessRun:
    data = scenario_data(duration=duration, settle_time=1.0, sigma={"initial": 1, "switches": []})
    data["initial_state"]["v1"] = 0.0
    return InProcessRun(config.validate(data), None, operator=False)


def _step_to(run: InProcessRun, tau: float) -> None:
    while run.controller.tau < tau - 1e-9 and not run.finished:
        run.step()


def test_a_path_given_while_the_run_goes_is_tracked_from_the_next_period_joined() -> None:
    run = _run(9.0)
    col = {name: i for i, name in enumerate(HIL_COLUMNS)}
    try:
        _step_to(run, 2.0)
        x, y, _ = run.controller.odometry.pose
        poses = [(x + px, y + py, yaw) for px, py, yaw in POSES]
        path = TimedPath(TIMES, poses)
        run.controller.replace_reference(PathRequest(path))
        count = len(run.rows)
        run.run()
        rows = np.array(run.rows[count:])
        taken = run.controller.replacements
    finally:
        run.close()
    assert [entry["t"] for entry in taken] == [pytest.approx(2.0)]
    # The trace's reference columns are the spline's from the period it was taken at.
    start = taken[0]["t"]
    for row in rows[:-1]:
        sample = path.at(start)(row[col["t"]])
        assert (row[col["x_d"]], row[col["y_d"]], row[col["theta_d"]]) == pytest.approx(
            (sample.x[0], sample.y[0], sample.theta[0]), abs=1e-12
        )
    # The robot ends near the last pose; the reference was joined, no jump in the command.
    last = rows[-1]
    assert math.hypot(last[col["x"]] - poses[-1][0], last[col["y"]] - poses[-1][1]) < 0.03
    assert np.abs(np.diff(rows[:, col["v1"]])).max() < 0.05


def test_a_twist_moves_the_reference_and_holds_after_its_timeout() -> None:
    run = _run(8.0)
    col = {name: i for i, name in enumerate(HIL_COLUMNS)}
    try:
        _step_to(run, 1.0)
        request = TwistRequest((0.0, 0.2, 0.0), "world", timeout=0.5)
        for _ in range(10):  # renewed every 0.1 s for 1 s, then not
            run.controller.replace_reference(request)
            _step_to(run, run.controller.tau + 0.1)
        run.run()
        rows = np.array(run.rows)
        taken, twist = run.controller.replacements, run.controller.reference
    finally:
        run.close()
    assert len(taken) == 1 and isinstance(twist, Twist)  # renewed: one start, its hold extended
    # Held from the last renewal (0.9 s after the first) plus the timeout: 1.4 s of 0.2 m/s,
    # from where the reference was when the first came.
    assert (twist.start, twist.hold) == pytest.approx((1.0, 2.4), abs=1e-9)
    tau = rows[:, col["t"]]
    moving = rows[(tau >= 1.0) & (tau < 2.4)]
    assert moving[:, col["y_d"]] == pytest.approx(twist.origin[1] + 0.2 * (moving[:, 0] - 1.0))
    held = rows[tau >= 2.4]
    assert held[:, col["y_d"]] == pytest.approx(twist.origin[1] + 0.28, abs=1e-9)
    assert held[:, col["x_d"]] == pytest.approx(twist.origin[0], abs=1e-9)
    assert held[-1, col["y"]] == pytest.approx(twist.origin[1] + 0.28, abs=0.03)
