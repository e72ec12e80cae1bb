"""ODrive's documented CAN bring-up, by a host written from ODrive's 0.6.10 DBC with cantools
alone, against ``mecanum-hil firmware-sim`` in its own process over python-can-remote on
127.0.0.1: clear errors, calibrate, position reset, controller mode, closed loop, velocity
setpoints, encoder and Get_* readings, torque and position control, IDLE, watchdog trip and
re-arm. The host never imports the project's codec or simulator."""

import math
import subprocess
import sys
import threading
import time

import can
import pytest
import yaml

from tests import reference_host
from tests.conftest import ROOT, scenario_data

WAIT = 60.0
"""Longest wait for an answer [s]: a bound against a hung process, not a speed figure."""
START = 180.0
"""Longest wait for the process's first heartbeat [s] (its imports, on a loaded machine)."""
WATCHDOG = 2.0
"""[s] long enough that a loaded machine's stalls do not trip it; the test trips it on purpose."""
KT, VISCOUS, COULOMB = 0.083, 1e-4, 0.01


class Host:
    """Sends and requests by message name; keeps every frame it receives, by (node, name)."""

    def __init__(self, url):
        self.bus = can.Bus(interface="remote", channel=url)
        self.frames = []
        self.changed = threading.Condition()
        self.notifier = can.Notifier(self.bus, [self._received])
        self.keepalive = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._feed, daemon=True)
        self._thread.start()

    def _received(self, message):
        if message.is_remote_frame or message.is_extended_id:
            return
        frame = reference_host.decode(message)
        with self.changed:
            self.frames.append(frame)
            self.changed.notify_all()

    def _feed(self):
        # Like a host polling position at 20 Hz: any frame to the axis feeds its watchdog.
        while not self._stop.wait(0.05):
            if self.keepalive.is_set():
                self.request(0, "Get_Encoder_Estimates")

    def close(self):
        self._stop.set()
        self._thread.join()
        self.notifier.stop()
        self.bus.shutdown()

    def send(self, node, name, data=None, **signals):
        self.bus.send(reference_host.command(node, name, data, **signals))

    def request(self, node, name, dlc=8):
        self.bus.send(reference_host.request(node, name, dlc))

    def wait(self, node, name, condition=lambda s: True, limit=WAIT):
        """The first frame from now on that satisfies ``condition``."""
        deadline = time.monotonic() + limit
        with self.changed:
            seen = len(self.frames)
            while True:
                for frame_node, frame_name, signals in self.frames[seen:]:
                    if frame_node == node and frame_name == name and condition(signals):
                        return signals
                seen = len(self.frames)
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"no {name} from node {node} as expected")
                self.changed.wait(left)

    def ask(self, node, name, dlc=8):
        with self.changed:
            start = len(self.frames)
        self.request(node, name, dlc)
        deadline = time.monotonic() + WAIT
        while time.monotonic() < deadline:
            with self.changed:
                for frame_node, frame_name, signals in self.frames[start:]:
                    if frame_node == node and frame_name == name:
                        return signals
                self.changed.wait(0.5)
        raise AssertionError(f"{name} request to node {node} unanswered")


def beat(state, result=None, errors=None):
    def condition(s):
        return (
            s["Axis_State"] == state
            and (result is None or s["Procedure_Result"] == result)
            and (errors is None or s["Axis_Error"] == errors)
        )

    return condition


@pytest.fixture
def drives(tmp_path):
    from can_remote.server import RemoteServer

    from mecanum_hil.deploy.bus.buses import unique_channel

    reference_host.database()  # skips here, before any process starts, without the reference
    server = RemoteServer(host="127.0.0.1", port=0, interface="virtual", channel=unique_channel())
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    url = f"ws://127.0.0.1:{server.server_port}/"
    data = scenario_data(
        drive={
            "calibrated": False, "calibration_time": 0.3, "watchdog_timeout": WATCHDOG,
            "torque_constant": KT, "viscous_friction": VISCOUS, "coulomb_friction": COULOMB,
        },
        plant={"on_blocks": True},  # a bring-up on the bench: axis 0 turns alone
    )  # fmt: skip
    path = tmp_path / "drives.yaml"
    path.write_text(yaml.safe_dump(data))
    command = [sys.executable, "-m", "mecanum_hil", "firmware-sim", str(path), "--no-noise",
               "--interface", "remote", "--channel", url]  # fmt: skip
    # Our own interpreter and module, arguments built here: no shell, no outside input.
    process = subprocess.Popen(command, cwd=ROOT, stderr=subprocess.PIPE, text=True)
    host = Host(url)
    yield host
    host.close()
    process.terminate()
    _, errors = process.communicate(timeout=30)
    server.shutdown()
    server.server_close()
    assert process.returncode in (0, 143), errors


def test_odrive_bring_up_against_the_firmware_sim_process(drives):
    host = drives
    for node in range(4):
        assert host.wait(node, "Heartbeat", limit=START)["Trajectory_Done_Flag"] == 1
    version = host.ask(0, "Get_Version")
    assert (version["Fw_Version_Major"], version["Fw_Version_Minor"]) == (0, 6)

    host.keepalive.set()
    host.send(0, "Clear_Errors", Identify=0)
    host.send(0, "Set_Axis_State", Axis_Requested_State=8)  # not calibrated yet: refused
    host.wait(0, "Heartbeat", beat(1, result=14))  # NOT_CALIBRATED
    host.send(0, "Set_Axis_State", Axis_Requested_State=3)  # FULL_CALIBRATION_SEQUENCE
    host.wait(0, "Heartbeat", beat(3, result=1))  # BUSY
    host.wait(0, "Heartbeat", beat(1, result=0))  # done: IDLE, SUCCESS

    host.send(0, "Set_Absolute_Position", Position=5.0)
    host.wait(0, "Get_Encoder_Estimates", lambda s: abs(s["Pos_Estimate"] - 5.0) < 1e-3)
    host.send(0, "Set_Controller_Mode", Control_Mode=2, Input_Mode=2)  # VELOCITY, VEL_RAMP
    host.send(0, "Set_Limits", Velocity_Limit=10.0, Current_Limit=10.0)
    host.send(0, "Set_Axis_State", data=(8).to_bytes(4, "little"))  # as ODrive's ROS 2 driver
    host.wait(0, "Heartbeat", beat(8, errors=0))

    host.send(0, "Set_Input_Vel", Input_Vel=2.0, Input_Torque_FF=0.0)
    host.wait(0, "Get_Encoder_Estimates", lambda s: abs(s["Vel_Estimate"] - 2.0) < 1e-3)
    host.wait(0, "Get_Encoder_Estimates", lambda s: s["Pos_Estimate"] > 6.0)
    omega = 2.0 * 2 * math.pi
    friction = VISCOUS * omega + COULOMB * math.tanh(omega / 0.5)  # at constant speed
    torques = host.ask(0, "Get_Torques", dlc=0)
    assert torques["Torque_Estimate"] == pytest.approx(friction, rel=1e-3)
    iq = host.ask(0, "Get_Iq", dlc=8)
    assert iq["Iq_Measured"] * KT == pytest.approx(friction, rel=1e-3)
    powers = host.ask(0, "Get_Powers", dlc=2)
    assert powers["Mechanical_Power"] == pytest.approx(friction * omega, rel=1e-3)
    assert powers["Electrical_Power"] > powers["Mechanical_Power"]  # copper losses
    bus = host.ask(0, "Get_Bus_Voltage_Current")
    assert bus["Bus_Voltage"] == pytest.approx(24.0)
    assert bus["Bus_Voltage"] * bus["Bus_Current"] == pytest.approx(
        powers["Electrical_Power"], rel=1e-3
    )
    assert host.ask(0, "Get_Temperature")["Motor_Temperature"] >= 25.0
    assert host.ask(0, "Get_Error") == {"Active_Errors": 0, "Disarm_Reason": 0}

    host.send(0, "Set_Controller_Mode", Control_Mode=1, Input_Mode=1)  # TORQUE, PASSTHROUGH
    host.send(0, "Set_Input_Torque", Input_Torque=0.05)
    host.wait(0, "Get_Encoder_Estimates", lambda s: s["Vel_Estimate"] > 4.0)
    host.send(0, "Set_Input_Torque", Input_Torque=-0.05)
    host.wait(0, "Get_Encoder_Estimates", lambda s: s["Vel_Estimate"] < 1.0)

    host.send(0, "Set_Controller_Mode", Control_Mode=3, Input_Mode=5)  # POSITION, TRAP_TRAJ
    host.send(0, "Set_Traj_Vel_Limit", Traj_Vel_Limit=3.0)
    host.send(0, "Set_Traj_Accel_Limits", Traj_Accel_Limit=6.0, Traj_Decel_Limit=6.0)
    start = host.ask(0, "Get_Encoder_Estimates")["Pos_Estimate"]
    target = round(start) + 4.0
    host.send(0, "Set_Input_Pos", Input_Pos=target, Vel_FF=0.0, Torque_FF=0.0)
    host.wait(0, "Heartbeat", lambda s: s["Trajectory_Done_Flag"] == 0)
    host.wait(0, "Heartbeat", lambda s: s["Trajectory_Done_Flag"] == 1)
    host.wait(0, "Get_Encoder_Estimates", lambda s: abs(s["Pos_Estimate"] - target) < 2e-3)

    host.send(0, "Set_Axis_State", data=(1).to_bytes(4, "little"))  # IDLE
    host.wait(0, "Heartbeat", beat(1, errors=0))

    host.send(0, "Set_Controller_Mode", Control_Mode=2, Input_Mode=2)
    host.send(0, "Set_Axis_State", Axis_Requested_State=8)
    host.wait(0, "Heartbeat", beat(8))
    host.keepalive.clear()  # the host falls silent: the watchdog disarms the axis
    tripped = host.wait(0, "Heartbeat", beat(1))
    assert tripped["Axis_Error"] & 0x01000000  # WATCHDOG_TIMER_EXPIRED
    assert host.ask(0, "Get_Error")["Disarm_Reason"] == 0x01000000
    host.keepalive.set()
    host.send(0, "Clear_Errors", data=b"")  # as a 0.5-era host
    host.send(0, "Set_Axis_State", Axis_Requested_State=8)
    host.wait(0, "Heartbeat", beat(8, errors=0))
    host.send(0, "Set_Axis_State", Axis_Requested_State=1)
    host.wait(0, "Heartbeat", beat(1, errors=0))
