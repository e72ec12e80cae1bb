"""identify against the simulated drives with known parameters (lockstep, virtual bus)."""

import can
import pytest
import yaml

from mecanum_hil.controller.drive_model import DriveParams
from mecanum_hil.deploy.bus.buses import TappedBus
from mecanum_hil.deploy.bus.buslog import BusLog
from mecanum_hil.deploy.tools.identification import (
    FIT_EVALUATIONS,
    DriveEstimate,
    excitation,
    excitation_length,
    fit_drive,
    simulate,
)
from mecanum_hil.deploy.tools.identify import (
    Identification,
    format_estimates,
    identify,
    write_controller,
)
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.kinematics import WHEELS
from mecanum_hil.mecanum.protocol import AxisState, Codec, Command
from tests.conftest import CONFIG, scenario_data

LAGS = (0.015, 0.02, 0.025, 0.03)  # [s]
RAMPS = (80.0, 100.0, 120.0, 150.0)  # [rev/s^2]
DEAD_TIME = 0.02  # a 19 ms bus delay to the drives, released on the 4 ms lockstep grid


def test_identify_recovers_each_drive_and_leaves_them_idle(tmp_path):
    # On blocks, as identification is done: on the floor the wheels of drives tuned apart
    # would share one motion, and each drive's own lag would not show.
    data = scenario_data(
        faults={"delay": 0.019, "direction": "to_drives"}, plant={"on_blocks": True}
    )
    scenario = config.validate(data)
    log_path = tmp_path / "can.log"
    bus_log = BusLog(log_path)

    def tap(bus):
        return TappedBus(bus, on_send=lambda m: bus_log.record(m, rx=False))

    def known_drives(firmware):
        for wheel, lag, ramp in zip(WHEELS, LAGS, RAMPS, strict=True):
            axis = firmware.axes[scenario.robot.node_id(wheel)]
            axis.configure(time_constant=lag, vel_ramp_rate=ramp)

    result = identify(scenario, tap=tap, firmware_setup=known_drives)
    bus_log.close()
    for wheel, lag, ramp in zip(WHEELS, LAGS, RAMPS, strict=True):
        estimate = result.estimates[wheel]
        assert estimate.lag == pytest.approx(lag, rel=0.1), wheel
        assert estimate.ramp == pytest.approx(ramp, rel=0.1), wheel
        assert estimate.dead_time == pytest.approx(DEAD_TIME, rel=0.1), wheel
    assert result.confirmed_idle
    # on the wire: each drive's last velocity command is zero, its last state request IDLE
    codec = Codec()
    last_velocity, last_state = {}, {}
    for message in can.LogReader(log_path):
        frame = codec.decode(message)
        if frame.command is Command.SET_INPUT_VEL:
            last_velocity[frame.node] = frame.signals["Input_Vel"]
        elif frame.command is Command.SET_AXIS_STATE:
            last_state[frame.node] = frame.signals["Axis_Requested_State"]
    assert last_velocity == {n: 0.0 for n in range(4)}
    assert last_state == {n: AxisState.IDLE for n in range(4)}
    values = result.controller_values()
    assert values["drive_lag"] == pytest.approx(sum(LAGS) / 4, rel=0.1)
    assert values["ramp_rate"] == pytest.approx(min(RAMPS), rel=0.1)


def test_write_keeps_every_other_line(tmp_path):
    path = tmp_path / "circle.yaml"
    original = (CONFIG / "circle.yaml").read_text()
    path.write_text(original)
    write_controller(path, {"drive_lag": 0.021, "dead_time": 0.004, "ramp_rate": 90.0})
    lines = path.read_text().splitlines()
    changed = [a for a, b in zip(original.splitlines(), lines, strict=True) if a != b]
    assert changed == [line for line in original.splitlines() if line.startswith("controller:")]
    settings = config.load(path).controller
    assert (settings.rate_hz, settings.drive_lag, settings.dead_time) == (100, 0.021, 0.004)
    assert settings.ramp_rate == 90.0
    block = tmp_path / "block.yaml"
    data = yaml.safe_load(original)
    data["controller"] = {"rate_hz": 50, "stale_periods": 4}
    block.write_text(yaml.safe_dump(data, default_flow_style=False) + "# end\n")
    write_controller(block, {"drive_lag": 0.03, "dead_time": 0.0, "ramp_rate": None})
    settings = config.load(block).controller
    assert (settings.rate_hz, settings.stale_periods, settings.drive_lag) == (50, 4, 0.03)
    assert settings.ramp_rate is None and block.read_text().endswith("# end\n")


def _experiment(params, arrival_delay=0.0):
    """The excitation sent every 4 ms; the speeds of a drive of ``params`` every 10 ms,
    arriving ``arrival_delay`` [s] late."""
    length = excitation_length()
    commands = [(k * 0.004, excitation(k * 0.004, 10.0)) for k in range(int(length / 0.004))]
    times = [0.01 * k for k in range(int(length / 0.01))]
    speeds = simulate(params, commands, times)
    return commands, [(t + arrival_delay, float(v)) for t, v in zip(times, speeds, strict=True)]


def test_the_fit_recovers_a_known_drive_and_says_when_it_ran_out_of_steps():
    known = DriveParams(lag=0.012, dead_time=0.002, ramp=60.0)
    commands, samples = _experiment(known)
    estimate = fit_drive(commands, samples)
    assert estimate.converged and estimate.evaluations < FIT_EVALUATIONS
    assert estimate.lag == pytest.approx(0.012, rel=0.05)
    assert estimate.dead_time == pytest.approx(0.002, abs=5e-4)
    assert estimate.ramp == pytest.approx(60.0, rel=0.02)
    # Late arrivals read as dead time, and still converge.
    late = fit_drive(*_experiment(known, arrival_delay=0.05))
    assert late.converged and late.dead_time == pytest.approx(0.052, abs=3e-3)
    cut = fit_drive(commands, samples, max_steps=2)
    assert not cut.converged and cut.evaluations == 2


def test_an_unconverged_fit_is_named_and_its_values_not_offered():
    converged = DriveEstimate(lag=0.012, dead_time=0.0, ramp=60.0, residual=0.01)
    stuck = DriveEstimate(0.2, 0.3, None, 1.5, evaluations=FIT_EVALUATIONS, converged=False)
    estimates = dict.fromkeys(WHEELS, converged) | {WHEELS[2]: stuck}
    result = Identification(estimates, confirmed_idle=True, stop_reason=None)
    assert result.unconverged == [WHEELS[2]]
    table = format_estimates(result, config.validate(scenario_data()))
    assert "(did not converge)" in table.splitlines()[3]
    assert f"WARNING: the fit of rr did not converge in {FIT_EVALUATIONS} steps" in table
