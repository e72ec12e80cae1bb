"""The simulated drive against a host written from ODrive's published 0.6.10 DBC (cantools).

Lockstep on python-can's virtual bus: the host encodes and decodes with the reference DBC, never
with the project's codec, so what the simulator says on the wire is checked against ODrive's
own message definitions.
"""

import math
import struct

import pytest

from mecanum_hil.deploy.bus.buses import open_bus, unique_channel
from mecanum_hil.firmware_sim.electrical import COULOMB_SMOOTHING
from mecanum_hil.firmware_sim.node import FirmwareNode
from mecanum_hil.mecanum import config
from tests import reference_host
from tests.conftest import scenario_data

GETS = (
    "Get_Version", "Get_Error", "Get_Encoder_Estimates", "Get_Iq", "Get_Temperature",
    "Get_Bus_Voltage_Current", "Get_Torques", "Get_Powers", "Address",
)  # fmt: skip
WATCHDOG = 0x01000000


class Host:
    """A CAN Simple host from the reference DBC, stepping one FirmwareNode in lockstep: drives
    on the bench by default (the robot on blocks), so that one axis commanded alone turns alone
    and its physics is the single inertia's."""

    def __init__(self, plant=None, **drive):
        reference_host.database()  # skips before any bus opens, without the reference
        data = scenario_data(drive=drive)
        data["plant"].update({"on_blocks": True, **(plant or {})})
        self.scenario = config.validate(data)
        channel = unique_channel()
        self.drive_bus = open_bus("virtual", channel)
        self.bus = open_bus("virtual", channel)
        self.drives = FirmwareNode(self.scenario, self.drive_bus, noise=False)
        self.t = 0.0
        self.frames = []  # (t, node, name, signals)

    def close(self):
        self.bus.shutdown()
        self.drive_bus.shutdown()

    def send(self, node, name, data=None, **signals):
        self.bus.send(reference_host.command(node, name, data, **signals))

    def request(self, node, name, dlc=8):
        self.bus.send(reference_host.request(node, name, dlc))

    def run(self, seconds):
        dt = self.scenario.physics_step
        for _ in range(round(seconds / dt)):
            self.t += dt
            self.drives.step(self.t)
            while (message := self.bus.recv(timeout=0.0)) is not None:
                self.frames.append((self.t, *reference_host.decode(message)))

    def last(self, name, node=0):
        return [f for f in self.frames if f[2] == name and f[1] == node][-1][3]

    def arm(self, node=0, control_mode=2, input_mode=2):
        self.send(node, "Clear_Errors", Identify=0)
        self.send(node, "Set_Controller_Mode", Control_Mode=control_mode, Input_Mode=input_mode)
        self.send(node, "Set_Axis_State", Axis_Requested_State=8)
        self.run(0.2)
        assert self.last("Heartbeat", node)["Axis_State"] == 8


@pytest.fixture
def host():
    h = Host(watchdog_timeout=None)
    yield h
    h.close()


@pytest.mark.parametrize("name", GETS)
def test_every_get_is_answered_to_an_rtr_of_any_length_and_to_an_empty_frame(name):
    host = Host(encoder_period=0.0)  # nothing cyclic but the heartbeat
    try:
        host.run(0.01)
        for dlc in (0, 3, 8):
            host.request(2, name, dlc)
            host.run(0.004)
        host.send(2, name, data=b"")
        host.run(0.004)
        replies = [f for f in host.frames if f[2] == name and f[1] == 2]
        assert len(replies) == 4
    finally:
        host.close()


def test_version_address_and_error_replies_say_what_the_firmware_says(host):
    host.run(0.15)
    host.request(0x3F, "Address")  # discovery: every drive answers with its node ID and serial
    host.request(1, "Get_Version")
    host.request(1, "Get_Error")
    host.run(0.01)
    addresses = {f[3]["Node_ID"]: f[3]["Serial_Number"] for f in host.frames if f[2] == "Address"}
    assert sorted(addresses) == [0, 1, 2, 3] and len(set(addresses.values())) == 4
    version = host.last("Get_Version", 1)
    assert (version["Fw_Version_Major"], version["Fw_Version_Minor"]) == (0, 6)
    assert version["Protocol_Version"] == 2
    assert host.last("Get_Error", 1) == {"Active_Errors": 0, "Disarm_Reason": 0}
    heartbeat = host.last("Heartbeat", 1)
    assert heartbeat["Trajectory_Done_Flag"] == 1 and heartbeat["Axis_State"] == 1


def test_set_axis_state_of_4_bytes_and_clear_errors_of_none_are_obeyed(host):
    host.send(0, "Estop", data=b"")
    host.run(0.2)
    assert host.last("Heartbeat")["Axis_Error"] & 0x02000000  # ESTOP_REQUESTED
    host.send(0, "Clear_Errors", data=b"")  # a 0.5-era host
    host.send(0, "Set_Controller_Mode", Control_Mode=2, Input_Mode=1)
    host.send(0, "Set_Axis_State", data=(8).to_bytes(4, "little"))  # ODrive's ROS 2 driver
    host.run(0.2)
    assert host.last("Heartbeat") == {
        "Axis_Error": 0, "Axis_State": 8, "Procedure_Result": 0, "Trajectory_Done_Flag": 1,
    }  # fmt: skip
    host.send(0, "Set_Axis_State", data=(1).to_bytes(4, "little"))
    host.run(0.2)
    assert host.last("Heartbeat")["Axis_State"] == 1
    host.send(0, "Set_Axis_State", data=(8).to_bytes(4, "little") + b"\x00")  # 5 bytes: refused
    host.run(0.2)
    assert host.last("Heartbeat")["Axis_State"] == 1
    assert host.drives.bad_frames["wrong_length"] == 1


def test_every_frame_to_an_axis_feeds_its_watchdog_even_undecodable_ones():
    host = Host(watchdog_timeout=0.1)
    try:
        for node in (0, 1):
            host.send(node, "Set_Controller_Mode", Control_Mode=2, Input_Mode=2)
            host.send(node, "Set_Axis_State", Axis_Requested_State=8)
        host.run(0.05)
        for _ in range(10):  # 0.5 s of frames nobody can decode, to node 0 only
            host.send(0, "Set_Input_Vel", data=bytes(3))
            host.send(5, "Set_Input_Vel", Input_Vel=0.0, Input_Torque_FF=0.0)  # another node
            host.run(0.05)
        assert host.last("Heartbeat", 0)["Axis_State"] == 8
        assert host.last("Heartbeat", 1)["Axis_State"] == 1
        assert host.last("Heartbeat", 1)["Axis_Error"] & WATCHDOG
        assert host.drives.bad_frames["wrong_length"] == 10
    finally:
        host.close()


def test_a_null_watchdog_timeout_never_trips(host):
    host.arm(0)
    host.run(2.0)
    assert host.last("Heartbeat")["Axis_State"] == 8


def test_calibration_runs_for_its_time_and_closed_loop_waits_for_it():
    host = Host(calibrated=False, calibration_time=0.3, watchdog_timeout=None)
    try:
        host.send(0, "Set_Axis_State", Axis_Requested_State=8)
        host.run(0.15)
        assert host.last("Heartbeat")["Axis_State"] == 1
        assert host.last("Heartbeat")["Procedure_Result"] == 14  # NOT_CALIBRATED
        host.send(0, "Set_Axis_State", Axis_Requested_State=3)  # FULL_CALIBRATION_SEQUENCE
        host.run(0.15)
        assert host.last("Heartbeat")["Axis_State"] == 3
        assert host.last("Heartbeat")["Procedure_Result"] == 1  # BUSY
        host.run(0.3)
        assert host.last("Heartbeat")["Axis_State"] == 1
        assert host.last("Heartbeat")["Procedure_Result"] == 0  # SUCCESS
        host.send(0, "Set_Axis_State", Axis_Requested_State=5)  # SENSORLESS_CONTROL
        host.run(0.15)
        assert host.last("Heartbeat")["Procedure_Result"] == 13  # INVALID_STATE
        host.arm(0)
    finally:
        host.close()


def test_torque_control_accelerates_the_inertia_against_viscous_friction():
    # Without Coulomb friction: omega(t) = tau / b (1 - exp(-b t / J)), motor side [rad/s],
    # J the inertia the motor drives (kinematic plant on blocks: rotor and wheel).
    viscous, torque = 1e-4, 0.004
    host = Host(
        watchdog_timeout=None, coulomb_friction=0.0, viscous_friction=viscous,
        encoder_period=0.002,
    )  # fmt: skip
    inertia = host.drives.plant.motor_inertia
    try:
        host.arm(0, control_mode=1, input_mode=1)
        host.send(0, "Set_Input_Torque", Input_Torque=torque)
        start = host.t  # the next step applies it from here
        host.run(1.0)
        checked = 0
        for t, node, name, signals in host.frames:
            if name == "Get_Encoder_Estimates" and node == 0 and t > start:
                elapsed = t - start
                omega = torque / viscous * (1 - math.exp(-viscous * elapsed / inertia))
                assert signals["Vel_Estimate"] * 2 * math.pi == pytest.approx(omega, rel=1e-3)
                checked += 1
        assert checked == 500
    finally:
        host.close()


def test_trapezoidal_move_arrives_and_reports_trajectory_done(host):
    host.arm(0, control_mode=3, input_mode=5)
    host.send(0, "Set_Traj_Vel_Limit", Traj_Vel_Limit=2.0)
    host.send(0, "Set_Traj_Accel_Limits", Traj_Accel_Limit=4.0, Traj_Decel_Limit=4.0)
    host.send(0, "Set_Input_Pos", Input_Pos=3.0, Vel_FF=0.0, Torque_FF=0.0)
    host.run(0.3)
    assert host.last("Heartbeat")["Trajectory_Done_Flag"] == 0
    # 0.5 s up to 2 rev/s, 1 s cruising, 0.5 s down: 2 s for 3 rev.
    host.run(0.7)
    assert host.last("Get_Encoder_Estimates")["Vel_Estimate"] == pytest.approx(2.0, abs=0.1)
    host.run(1.5)
    assert host.last("Heartbeat")["Trajectory_Done_Flag"] == 1
    assert host.last("Get_Encoder_Estimates")["Pos_Estimate"] == pytest.approx(3.0, abs=0.005)
    host.send(0, "Set_Absolute_Position", Position=10.0)
    host.run(0.5)  # the setpoint moves with the estimate: the wheel stays put
    assert host.last("Get_Encoder_Estimates")["Pos_Estimate"] == pytest.approx(10.0, abs=0.005)


def test_reboot_restarts_the_axis_idle_at_position_zero_after_a_pause(host):
    host.arm(0)
    host.send(0, "Set_Input_Vel", Input_Vel=2.0, Input_Torque_FF=0.0)
    host.run(0.5)
    host.send(0, "Reboot", Action=0)
    host.run(0.05)
    assert host.last("Heartbeat")["Axis_State"] == 8  # Reboot needs IDLE: refused
    host.send(0, "Set_Axis_State", Axis_Requested_State=1)
    host.run(0.5)
    host.send(0, "Reboot", Action=0)
    rebooted_at = host.t
    host.run(1.0)
    beats = [t for t, node, name, _ in host.frames if name == "Heartbeat" and node == 0]
    gap = min(t for t in beats if t > rebooted_at) - max(t for t in beats if t <= rebooted_at)
    assert gap >= host.scenario.drive.reboot_time
    assert host.last("Heartbeat")["Axis_State"] == 1
    assert abs(host.last("Get_Encoder_Estimates")["Pos_Estimate"]) < 0.5


@pytest.mark.parametrize(
    ("key", "name", "period"),
    [("iq_period", "Get_Iq", 0.02), ("powers_period", "Get_Powers", 0.05),
     ("heartbeat_period", "Heartbeat", 0.0), ("temperature_period", "Get_Temperature", 0.1)],
)  # fmt: skip
def test_each_cyclic_message_has_its_own_period(key, name, period):
    host = Host(**{key: period})
    try:
        host.run(1.0)
        count = sum(1 for f in host.frames if f[2] == name and f[1] == 0)
        assert count == (0 if period == 0 else round(1.0 / period))
    finally:
        host.close()


def test_currents_and_powers_balance_the_wheels_motion():
    """Electrical energy = kinetic energy gained + friction losses + copper losses, from the
    wire alone (Vel_Estimate, Iq_Measured, Get_Bus_Voltage_Current) and the configured model,
    within 1 %; Get_Powers is that power through the firmware's 20 rad/s filter."""
    drive = dict(
        watchdog_timeout=None, encoder_period=0.002, iq_period=0.002, powers_period=0.002,
        bus_voltage_period=0.002,
    )  # fmt: skip
    host = Host(**drive)
    d = host.scenario.drive
    try:
        host.arm(0)
        host.frames.clear()
        for speed in (8.0, -5.0, 0.0):
            host.send(0, "Set_Input_Vel", Input_Vel=speed, Input_Torque_FF=0.0)
            host.run(0.4)
        rows = {}
        for t, node, _name, signals in host.frames:
            if node == 0:
                rows.setdefault(round(t / 0.002), {}).update(signals)
        ticks = sorted(rows)
        dt = 0.002
        electrical = friction = copper = 0.0
        filtered, gain = rows[ticks[0]]["Electrical_Power"], 1 - math.exp(-20.0 * dt)
        for k in ticks[1:]:
            row, before = rows[k], rows[k - 1]
            omega = math.pi * (row["Vel_Estimate"] + before["Vel_Estimate"])  # mid-step [rad/s]
            coulomb = d.coulomb_friction * math.tanh(omega / COULOMB_SMOOTHING)
            friction += (d.viscous_friction * omega + coulomb) * omega * dt
            copper += 1.5 * d.phase_resistance * row["Iq_Measured"] ** 2 * dt
            power = row["Bus_Voltage"] * row["Bus_Current"]
            electrical += power * dt
            filtered += gain * (power - filtered)
            assert row["Electrical_Power"] == pytest.approx(filtered, rel=1e-4, abs=1e-5)
        omega_0 = 2 * math.pi * rows[ticks[0]]["Vel_Estimate"]
        omega_1 = 2 * math.pi * rows[ticks[-1]]["Vel_Estimate"]
        kinetic = 0.5 * host.drives.plant.motor_inertia * (omega_1**2 - omega_0**2)
        drawn = sum(abs(rows[k]["Bus_Voltage"] * rows[k]["Bus_Current"]) for k in ticks) * dt
        assert electrical == pytest.approx(kinetic + friction + copper, abs=0.01 * drawn)
        assert friction > 0 and copper > 0
    finally:
        host.close()


def test_drive_messages_the_simulator_counts_and_ignores(host):
    host.send(0, "RxSdo", Opcode=0, Endpoint_ID=123, Reserved=0, Value=0)  # not served
    host.send(0, "TxSdo", Reserved0=0, Endpoint_ID=123, Reserved1=0, Value=0)
    host.send(0, "Enter_DFU_Mode", data=b"")
    host.run(0.01)
    assert host.drives.refused == {"sdo_unknown_endpoint": 1, "dfu": 1}
    assert host.drives.bad_frames == {"unexpected_direction": 1}
    assert not [f for f in host.frames if f[2] == "TxSdo"]


def sdo_read(host, node, endpoint_id):
    host.send(node, "RxSdo", Opcode=0, Endpoint_ID=endpoint_id, Reserved=0, Value=0)
    host.run(0.002)
    answers = [f for f in host.frames if f[2] == "TxSdo" and f[1] == node]
    assert answers and answers[-1][3]["Endpoint_ID"] == endpoint_id
    return answers[-1][3]["Value"]


def as_float(raw):
    return struct.unpack("<f", struct.pack("<I", raw))[0]


def test_sdo_reads_and_writes_the_endpoints_of_the_0_6_10_table(host):
    # IDs of ODrive's flat_endpoints.json, firmware 0.6.10 on hardware 6.2.0 (the build the drive
    # reports in Get_Version)
    control_mode, vel_limit, vel_gain = 382, 388, 385
    assert sdo_read(host, 0, control_mode) == 3  # the firmware's default: position control
    host.send(0, "Set_Controller_Mode", Control_Mode=2, Input_Mode=2)
    host.send(0, "Set_Limits", Velocity_Limit=12.5, Current_Limit=7.0)
    host.run(0.002)
    assert sdo_read(host, 0, control_mode) == 2
    assert as_float(sdo_read(host, 0, vel_limit)) == 12.5
    assert as_float(sdo_read(host, 0, 271)) == 7.0  # axis0.config.motor.current_soft_max
    value = struct.unpack("<I", struct.pack("<f", 0.25))[0]
    host.send(0, "RxSdo", Opcode=1, Endpoint_ID=vel_gain, Reserved=0, Value=value)  # a write
    host.run(0.002)
    assert host.drives.axes[0].control.settings.vel_gain == 0.25
    assert as_float(sdo_read(host, 0, vel_gain)) == 0.25
    assert sdo_read(host, 1, control_mode) == 3  # another drive: its own endpoints
    host.send(0, "RxSdo", Opcode=1, Endpoint_ID=180, Reserved=0, Value=8)  # current_state
    host.send(0, "RxSdo", Opcode=1, Endpoint_ID=control_mode, Reserved=0, Value=9)
    host.run(0.002)
    assert host.drives.refused["sdo_read_only"] == 1
    assert host.drives.bad_frames["invalid_value"] == 1
    assert sdo_read(host, 0, control_mode) == 2


def test_gains_and_trajectory_inertia_change_what_the_axis_does(host):
    # Velocity gain: the loop's lag becomes J' / Vel_Gain, J' = 2 pi J [Nm/(rev/s^2)].
    inertia = 2 * math.pi * host.drives.plant.motor_inertia
    gain = inertia / 0.005
    host.send(0, "Set_Vel_Gains", Vel_Gain=gain, Vel_Integrator_Gain=0.0)
    host.arm(0, control_mode=2, input_mode=1)
    host.send(0, "Set_Input_Vel", Input_Vel=1.0, Input_Torque_FF=0.0)
    start = host.t
    host.run(0.02)  # the cyclic estimates, sent after each step of motion
    t, velocity = next(
        (t, signals["Vel_Estimate"])
        for t, node, name, signals in host.frames
        if t > start and node == 0 and name == "Get_Encoder_Estimates"
    )
    assert velocity == pytest.approx(1 - math.exp(-(t - start) / 0.005), rel=1e-3)
    # No position gain: position control does not move toward a new position.
    host.send(0, "Set_Pos_Gain", Pos_Gain=0.0)
    host.send(0, "Set_Controller_Mode", Control_Mode=3, Input_Mode=1)
    held = host.drives.axes[0].position
    host.send(0, "Set_Input_Pos", Input_Pos=held + 1.0, Vel_FF=0.0, Torque_FF=0.0)
    host.run(0.5)
    assert host.last("Get_Encoder_Estimates")["Pos_Estimate"] == pytest.approx(held, abs=0.01)
    # The trajectory's inertia is the torque feed-forward of TRAP_TRAJ (torque control).
    host.send(0, "Set_Traj_Inertia", Traj_Inertia=0.01)
    host.send(0, "Set_Traj_Accel_Limits", Traj_Accel_Limit=4.0, Traj_Decel_Limit=4.0)
    host.send(0, "Set_Controller_Mode", Control_Mode=1, Input_Mode=5)
    host.send(0, "Set_Input_Pos", Input_Pos=held + 5.0, Vel_FF=0.0, Torque_FF=0.0)
    host.run(0.1)
    host.request(0, "Get_Torques")
    host.run(0.004)
    assert host.last("Get_Torques")["Torque_Target"] == pytest.approx(0.04, rel=1e-6)
