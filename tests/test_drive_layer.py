"""The drive layer against lost and foreign frames: the configuration read back by SDO before a
drive is commanded, the wheel watch while it runs, and the firmware build the read-back needs."""

from __future__ import annotations

import json

import can
import pytest

from mecanum_hil.controller.node import NodeState
from mecanum_hil.deploy.bus.buses import open_bus
from mecanum_hil.deploy.record.outputs import RunDirectory
from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.mecanum import config, endpoints
from mecanum_hil.mecanum.errors import ConfigError, StartupError
from mecanum_hil.mecanum.protocol import Codec, Command
from tests.conftest import scenario_data
from tests.wire import assert_stopped_on_the_wire

CODEC = Codec()
CONTROL_MODE = endpoints.FIRMWARE_0_6_10[endpoints.CONTROL_MODE].id


def scenario(duration=4.0, **sections):
    """A short run without the torque check: a drive that stops following fights the others'
    torques too, and the check that names the drive is the one these tests are about."""
    sections["controller"] = {"torque_check": "off", **sections.get("controller", {})}
    data = scenario_data(duration=duration, settle_time=1.0, sigma={"initial": 1, "switches": []})
    for key, value in sections.items():
        data[key] = {**data.get(key, {}), **value} if isinstance(value, dict) else value
    return config.validate(data)


class LosesFirst(can.BusABC):
    """The controller's end of a real virtual bus that loses the first frame ``lost(message)``
    picks (a frame a real bus loses too: CAN Simple acknowledges none)."""

    def __init__(self, inner: can.BusABC, lost) -> None:
        self.inner, self.lost, self.dropped = inner, lost, []
        super().__init__(channel="loses-first")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self.dropped and self.lost(msg):
            self.dropped.append(msg)
            return
        self.inner.send(msg)

    def _recv_internal(self, timeout):
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


def is_mode_to(node):
    mode_id = (node << 5) | Command.SET_CONTROLLER_MODE
    return lambda msg: msg.arbitration_id == mode_id


def run_until(run, condition, limit=3_000):
    for _ in range(limit):
        if condition():
            return
        run.step()
    raise AssertionError("condition not reached")


def sdo_answers(log, node):
    """(time, Endpoint_ID, Value) of node's TxSdo frames in a can.log, decoded with the DBC."""
    answers = []
    for message in can.LogReader(log):
        if message.arbitration_id == (node << 5) | Command.TXSDO and not message.is_remote_frame:
            frame = CODEC.decode(message)
            answers.append(
                (message.timestamp, frame.signals["Endpoint_ID"], frame.signals["Value"])
            )
    return answers


def test_a_lost_set_controller_mode_is_read_back_and_sent_again(tmp_path):
    out = RunDirectory(tmp_path)
    out.begin()
    run = InProcessRun(scenario(), out, noise=False, operator=False)
    lossy = LosesFirst(run.controller.bank.bus, is_mode_to(1))
    run.controller.bank.bus = lossy
    summary = run.run()
    assert len(lossy.dropped) == 1  # the drive armed in its default position control
    assert summary["stop_reason"] is None and summary["all_idle"] is True
    assert summary["configuration_retries"] == {"fr": 1}
    # Every wheel followed once confirmed: the start's ramps, which the floor holds to one twist,
    # depart by about 1 rad/s; a wheel left in position control departs by its whole speed.
    assert max(summary["wheel_watch"].values()) < 2.0
    modes = [
        v for _, endpoint, v in sdo_answers(tmp_path / "can.log", 1) if endpoint == CONTROL_MODE
    ]
    assert modes[0] == 3 and modes[-1] == 2  # POSITION_CONTROL read back, then VELOCITY_CONTROL
    assert_stopped_on_the_wire(tmp_path / "can.log")


def test_a_drive_switched_to_position_control_mid_run_stops_the_robot_naming_it(tmp_path):
    out = RunDirectory(tmp_path)
    out.begin()
    run = InProcessRun(scenario(duration=8.0), out, noise=False, operator=False)
    other_host = open_bus("virtual", run.channel)
    try:
        run_until(run, lambda: run.controller.tau >= 2.0)
        signals = {"Control_Mode": 3, "Input_Mode": 1}  # position control, holding the wheel
        other_host.send(CODEC.encode(Command.SET_CONTROLLER_MODE, 2, signals))
        summary = run.run()
    finally:
        other_host.shutdown()
    reason = summary["stop_reason"]
    assert reason.startswith("drive node 2 (rr) does not follow its commands")
    assert 2.0 < summary["stop_time"] < 2.0 + 0.5  # within the watch's 25 periods, and a lag
    assert summary["all_idle"] is True
    assert_stopped_on_the_wire(tmp_path / "can.log")


def test_with_the_wheel_watch_off_the_slip_guard_stops_a_robot_dragging_a_held_wheel(tmp_path):
    out = RunDirectory(tmp_path)
    out.begin()
    data = scenario(
        duration=8.0, plant={"model": "dynamic"}, controller={"watch_speed_error": None}
    )
    run = InProcessRun(data, out, noise=False, operator=False)
    other_host = open_bus("virtual", run.channel)
    try:
        run_until(run, lambda: run.controller.tau >= 2.0)
        assert run.controller.slips.disagreement < 1e-3  # rollers that grip: the wheels agree
        signals = {"Control_Mode": 3, "Input_Mode": 1}
        other_host.send(CODEC.encode(Command.SET_CONTROLLER_MODE, 2, signals))
        summary = run.run()
    finally:
        other_host.shutdown()
    assert summary["stop_reason"].startswith("the wheels slipped: the encoders disagree by")
    assert summary["encoder_disagreement_window"] > data.controller.slip_limit
    assert summary["encoder_disagreement"] >= summary["encoder_disagreement_window"]
    assert summary["peak_slip"] > 0.1  # the held wheel's rollers dragged over the floor [m/s]
    assert summary["all_idle"] is True
    assert_stopped_on_the_wire(tmp_path / "can.log")


def _slip_watch_fed(rate: float, seconds: float):
    """A slip guard over a real drive bank whose four drives sampled together every period, the
    encoders disagreeing at ``rate`` [m/s] with one rigid twist for ``seconds``; what it said."""
    from mecanum_hil.controller.drive_bank import DriveBank
    from mecanum_hil.controller.monitor import SlipWatch
    from mecanum_hil.deploy.bus.buses import unique_channel

    data = scenario()
    bus = open_bus("virtual", unique_channel())
    try:
        bank = DriveBank(data, bus)
        watch = SlipWatch(bank)
        r = data.robot.wheel_radius
        speeds = [20.0 + rate / r, 20.0 + rate / r, 20.0 - rate / r, 20.0 - rate / r]
        for step in range(round(seconds / data.period)):
            for drive, _ in bank.feedback:
                drive.encoder_at = step * data.period
            reason = watch.check(speeds)
            if reason is not None:
                return watch, reason, step * data.period
        return watch, None, None
    finally:
        bus.shutdown()


def test_the_slip_guard_takes_a_burst_for_slip_not_wheels_that_differ_a_little():
    # 1 % on one wheel at 1 m/s: 2.5 mm/s, steadily. Over a minute that is 150 mm, far beyond the
    # limit, but never 10 mm within a second.
    watch, reason, _ = _slip_watch_fed(0.0025, 60.0)
    assert reason is None
    assert watch.disagreement == pytest.approx(0.15, rel=0.01)
    assert watch.worst == pytest.approx(0.0025, rel=0.02)
    # A wheel dragged at 30 mm/s against the others: stopped once 10 mm slipped within the second.
    watch, reason, at = _slip_watch_fed(0.03, 5.0)
    assert reason.startswith("the wheels slipped: the encoders disagree by 10 mm within 1 s")
    assert at == pytest.approx(0.01 / 0.03, abs=0.02)


def test_another_firmware_build_is_refused_before_any_drive_is_armed(monkeypatch):
    import mecanum_hil.firmware_sim.handlers as handlers

    monkeypatch.setattr(handlers, "FIRMWARE_VERSION", (0, 6, 9, 0))  # drives of another build
    monkeypatch.setattr(handlers, "HARDWARE_VERSION", (4, 4, 58))
    run = InProcessRun(scenario(), None, noise=False, operator=False)
    try:
        with pytest.raises(StartupError) as caught:
            run_until(run, lambda: False)
        message = str(caught.value)
        assert "runs firmware 0.6.9 on hardware 4.4.58" in message
        assert "controller.endpoints" in message and "confirm_configuration: false" in message
        assert run.controller.state is NodeState.STARTING
        assert all(axis.state == 1 for axis in run.firmware.axes.values())  # none armed
    finally:
        run.close()


def test_without_the_read_back_the_run_starts_and_the_watch_still_catches_the_lost_mode():
    run = InProcessRun(
        scenario(duration=6.0, controller={"confirm_configuration": False}),
        None, noise=False, operator=False,
    )  # fmt: skip
    lossy = LosesFirst(run.controller.bank.bus, is_mode_to(3))
    run.controller.bank.bus = lossy
    summary = run.run()
    assert len(lossy.dropped) == 1 and summary["configuration_retries"] == {}
    assert summary["stop_reason"].startswith("drive node 3 (rl) does not follow its commands")


def test_an_endpoint_table_is_read_from_odrives_flat_endpoints_json(tmp_path):
    table = endpoints.FIRMWARE_0_6_10
    published = {
        "fw_version": "0.6.10",
        "hw_version": "6.2.0",
        "endpoints": {
            **{path: {"id": e.id, "type": e.type} for path, e in table.endpoints.items()},
            "axis0.controller.move_incremental": {"id": 413, "type": "function", "inputs": []},
        },
    }
    path = tmp_path / "flat_endpoints.json"
    path.write_text(json.dumps(published))
    loaded = endpoints.load(path)
    assert loaded == table
    summary = InProcessRun(
        scenario(duration=2.0, controller={"endpoints": str(path)}), None, noise=False,
        operator=False,
    ).run()  # fmt: skip
    assert summary["stop_reason"] is None
    del published["endpoints"][endpoints.CONTROL_MODE]
    path.write_text(json.dumps(published))
    with pytest.raises(ConfigError, match=r"no endpoint axis0\.controller\.config\.control_mode"):
        endpoints.load(path)
    path.write_text("{not json")
    with pytest.raises(ConfigError, match=r"not an ODrive flat_endpoints\.json"):
        endpoints.load(path)


@pytest.mark.parametrize(
    "kind, value", [("float", 12.5), ("float", -0.001), ("uint8", 2), ("bool", 1), ("int32", -7)]
)
def test_endpoint_values_round_trip_through_the_value_field(kind, value):
    endpoint = endpoints.Endpoint(1, kind)
    raw = endpoints.encode(endpoint, value)
    assert 0 <= raw < 1 << 32
    assert endpoints.decode(endpoint, raw) == pytest.approx(value, rel=1e-7)
