"""Fault injection on python-can's virtual bus, and what the stack does under it."""

import json

import can
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mecanum_hil.deploy.bus.buses import TappedBus, open_bus, unique_channel
from mecanum_hil.deploy.bus.faults import FaultyBus
from mecanum_hil.deploy.cli import main
from mecanum_hil.deploy.record.metrics import RUN_SUMMARY_KEYS
from mecanum_hil.deploy.record.outputs import RunDirectory
from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.mecanum import config
from tests.conftest import LOADED_MACHINE, scenario_data


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def pair(**faults):
    channel = unique_channel("faults")
    clock = Clock()
    sender = FaultyBus(open_bus("virtual", channel), config.Faults(seed=1, **faults), clock)
    receiver = open_bus("virtual", channel)
    return sender, receiver, clock


def frame(i):
    return can.Message(arbitration_id=0x029, data=bytes([i % 256] * 8), is_extended_id=False)


def drain(bus):
    frames = []
    while (message := bus.recv(timeout=0.0)) is not None:
        frames.append(message)
    return frames


@pytest.fixture
def buses(request):
    made = []

    def make(**faults):
        made.append(pair(**faults))
        return made[-1]

    yield make
    for sender, receiver, _ in made:
        sender.shutdown()
        receiver.shutdown()


def test_drop_rate_is_what_was_asked(buses):
    sender, receiver, _ = buses(drop_rate=0.2)
    for i in range(5000):
        sender.send(frame(i))
    received = len(drain(receiver))
    assert received + sender.counts["dropped"] == 5000
    assert 0.18 < sender.counts["dropped"] / 5000 < 0.22


def test_burst_loses_everything_inside_its_window(buses):
    sender, receiver, clock = buses(burst={"every": 1.0, "length": 0.25})
    delivered_at = []
    for k in range(400):
        clock.t = k * 0.01
        sender.send(frame(k))
        if drain(receiver):
            delivered_at.append(clock.t)
    phases = np.array(delivered_at) % 1.0
    assert len(delivered_at) == 300 and phases.min() >= 0.25 - 1e-9


def test_delay_holds_a_frame_until_its_time(buses):
    sender, receiver, clock = buses(delay=0.004)
    sender.send(frame(1))
    assert drain(receiver) == []
    clock.t = 0.003
    assert sender.recv(timeout=0.0) is None and drain(receiver) == []
    clock.t = 0.004
    sender.recv(timeout=0.0)
    assert len(drain(receiver)) == 1


def test_duplicates_reorders_and_corruption(buses):
    sender, receiver, _ = buses(duplicate_rate=1.0)
    sender.send(frame(7))
    assert [bytes(m.data) for m in drain(receiver)] == [bytes([7] * 8)] * 2
    sender, receiver, _ = buses(reorder_rate=1.0)
    sender.send(frame(1))
    sender.send(frame(2))
    assert [m.data[0] for m in drain(receiver)] == [2, 1]
    sender, receiver, _ = buses(corrupt_rate=1.0)
    sender.send(frame(0))
    (received,) = drain(receiver)
    assert sum(b != 0 for b in received.data) == 1


def test_send_errors_and_bus_off_raise_like_python_can(buses):
    sender, _, clock = buses(send_error_rate=1.0)
    with pytest.raises(can.CanOperationError):
        sender.send(frame(0))
    sender, _, clock = buses(bus_off_at=1.0)
    sender.send(frame(0))
    clock.t = 1.0
    with pytest.raises(can.CanOperationError, match="bus-off"):
        sender.send(frame(0))


def hil(faults, duration=20.0, **extra):
    data = scenario_data(
        duration=duration,
        settle_time=10.0,
        sigma={"initial": 0, "switches": [[8.0, 1], [14.0, 0]]},
        **extra,
    )
    data["faults"] = {"seed": 3, **faults}
    run = InProcessRun(config.validate(data), None, noise=False, operator=False)
    return run, run.run()


def test_tracking_holds_at_ten_percent_loss():
    _, nominal = hil({})
    _, lossy = hil({"drop_rate": 0.1})
    assert lossy["stop_reason"] is None and lossy["duration"] >= 19.98
    assert lossy["rms_position_error"] < 1.5 * nominal["rms_position_error"] + 1e-3
    assert lossy["faults"]["bus"]["to_host"]["dropped"] > 0
    # Lost encoder frames carried to the newest sample: 1.8 mm at most (23 mm without the carry).
    assert lossy["odometry_drift"]["max"] < 5e-3
    # The kinematic plant's floor holds the wheels to one twist: the encoders never disagree.
    assert lossy["encoder_disagreement"] < 1e-6  # [m]: float32 speeds on the wire


def test_silent_firmware_stops_the_robot_within_the_staleness_bound():
    run, summary = hil({"firmware_stop_at": 12.0})
    scenario = run.scenario
    bound_ms = 1000 * scenario.controller.stale_periods * scenario.period
    assert "stale encoder data" in summary["stop_reason"]
    assert 0 < summary["faults"]["stop_after_firmware_ms"] <= bound_ms + 1000 * scenario.period


def test_silent_controller_is_stopped_by_the_drive_watchdogs():
    run, summary = hil({"controller_stop_at": 12.0})
    figures = summary["faults"]
    timeout_ms = 1000 * run.scenario.drive.watchdog_timeout
    assert (
        timeout_ms
        <= figures["disarm_after_last_command_ms"]
        <= timeout_ms + 1000 * run.scenario.period + 2.0
    )
    assert figures["wheels_stopped_at"] is not None
    assert max(abs(w) for w in run.firmware.wheel_speeds()) < 0.1


def test_corrupted_frames_are_counted_and_ignored():
    _, summary = hil({"corrupt_rate": 0.02})
    assert summary["stop_reason"] is None
    assert summary["bad_frames"].get("implausible", 0) > 0


def test_rare_send_errors_are_retried_and_bus_off_stops_the_robot():
    _, summary = hil({"send_error_rate": 0.01})
    assert summary["stop_reason"] is None and summary["send_retries"] > 0
    _, summary = hil({"bus_off_at": 10.0})
    assert summary["stop_reason"].startswith("bus send failed 3 times")


@pytest.fixture(scope="module")
def running_pair():
    """One lockstep run brought to the running state, shared by the examples below."""
    scenario = config.validate(
        scenario_data(duration=1000.0, settle_time=1.0, sigma={"initial": 0, "switches": []})
    )
    run = InProcessRun(scenario, None, noise=False, operator=False)
    while run.controller.tau < 1.0:
        run.step()
    intruder = open_bus("virtual", run.channel)
    yield run, intruder
    intruder.shutdown()
    run.close()


frames = st.tuples(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8), st.booleans())


@settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(batch=st.lists(frames, min_size=1, max_size=6))
def test_any_frames_on_the_bus_are_handled_without_an_exception(running_pair, batch):
    run, intruder = running_pair
    for can_id, data, remote in batch:
        message = can.Message(
            arbitration_id=can_id, data=None if remote else data, is_remote_frame=remote,
            dlc=len(data), is_extended_id=False,
        )  # fmt: skip
        intruder.send(message)
    run.step()  # both nodes drain the bus: nothing may escape
    reason = run.controller.stop_reason
    assert reason is None or reason.startswith(("drive node", "stale encoder data"))


def test_faults_act_in_both_processes_of_a_processes_run(tmp_path):
    data = scenario_data(
        duration=4.0,
        settle_time=1.0,
        sigma={"initial": 0, "switches": []},
        operator={"port": 0},
        **LOADED_MACHINE,
        faults={"seed": 1, "drop_rate": 0.05},
    )
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(data))
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--processes"]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    bus = summary["faults"]["bus"]
    assert bus["to_drives"]["dropped"] > 0 and bus["to_host"]["dropped"] > 0
    assert summary["all_idle"] and summary["stop_reason"] is None
    # The same keys as a lockstep run's summary, in the same order.
    assert list(summary)[: len(RUN_SUMMARY_KEYS)] == list(RUN_SUMMARY_KEYS)


@pytest.mark.parametrize("wrapper", ["tap", "faults"])
def test_filters_set_on_a_wrapper_apply_to_what_it_receives(wrapper):
    channel = unique_channel()
    sender, inner = open_bus("virtual", channel), open_bus("virtual", channel)
    tapped = []
    if wrapper == "tap":
        bus = TappedBus(inner, on_send=tapped.append, on_recv=tapped.append)
    else:
        bus = FaultyBus(inner, config.Faults(seed=0), lambda: 0.0)
    try:
        bus.set_filters([{"can_id": 0x009, "can_mask": 0x01F, "extended": False}])
        for can_id in (0x001, 0x009, 0x029, 0x021):
            sender.send(can.Message(arbitration_id=can_id, data=bytes(8), is_extended_id=False))
        received = []
        while (message := bus.recv(timeout=0.05)) is not None:
            received.append(message.arbitration_id)
        assert received == [0x009, 0x029]
        # Set on the bus beneath (the kernel, on SocketCAN): what they reject never arrives,
        # not even at the bus log's tap.
        assert inner.filters == [{"can_id": 0x009, "can_mask": 0x01F, "extended": False}]
        if wrapper == "tap":
            assert [m.arbitration_id for m in tapped] == [0x009, 0x029]
    finally:
        sender.shutdown()
        bus.shutdown()


def test_the_bus_log_holds_what_crossed_the_wire_never_a_dropped_frame(tmp_path):
    # The session's chain: interface, then the bus log's tap, then the faults in front of the
    # node, so a frame the faults dropped was sent by the node but never reached can.log.
    data = scenario_data(
        duration=3.0,
        settle_time=1.0,
        sigma={"initial": 0, "switches": []},
        faults={"seed": 3, "drop_rate": 0.1},
    )
    out = RunDirectory(tmp_path / "run")
    out.begin()
    summary = InProcessRun(config.validate(data), out, noise=False, operator=False).run()
    bus = summary["faults"]["bus"]
    dropped = bus["to_drives"]["dropped"] + bus["to_host"]["dropped"]
    assert dropped > 100
    lines = (tmp_path / "run" / "can.log").read_text().splitlines()
    assert len(lines) == summary["frames_tx"] - dropped
