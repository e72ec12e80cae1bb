"""Start-up: from four silent drives to four drives armed, configured as asked, and confirmed.

1. Wait for every drive's heartbeat (``controller.startup_timeout``; a missing drive is named).
   A host command on the bus before this host has sent one is another host's: it does not join.
2. Judge each drive's encoder rate on the shortest of ENCODER_GAPS gaps (one gap alone may be a
   stall of the host): one slower than ``controller.stale_periods`` periods fails before any
   drive is armed, naming the rate to set (skipped when polling by RTR).
3. Ask each drive its version (Get_Version) and check it against the endpoint table the
   configuration is read back with (``controller.confirm_configuration``): another build's
   endpoint IDs would read other endpoints.
4. Configure (Clear_Errors, Set_Limits, Set_Controller_Mode, zero velocity, CLOSED_LOOP_CONTROL)
   and read the configuration back by SDO; a drive not armed, or that reads back anything but
   what it was sent (a frame was lost: CAN Simple acknowledges nothing), is configured again
   every CONFIGURE_RETRY. Done when every drive reports closed loop, has confirmed, and has sent
   an encoder estimate; StartupError naming the drives and what they said otherwise.
"""

from __future__ import annotations

import logging
from enum import Enum

from mecanum_hil.controller.drive_bank import (
    DriveBank,
    DriveView,
    endpoint_table,
    interface_name,
    state_name,
)
from mecanum_hil.mecanum.errors import StartupError
from mecanum_hil.mecanum.protocol import AxisError, AxisState, Command, error_names

log = logging.getLogger(__name__)

CONFIGURE_RETRY = 0.25
"""Seconds after which start-up configures again the drives not yet armed and confirmed."""
ENCODER_GAPS = 5
"""Gaps between encoder frames start-up sees before it judges a drive's rate by the shortest."""
VERSION_RETRY = 0.25
"""Seconds after which Get_Version is asked again of drives that have not answered."""


class Phase(Enum):
    WAITING = "waiting"
    """For the heartbeats, the encoder rates and the versions."""
    ARMING = "arming"
    """Configured: waiting for closed loop and the read-back."""
    DONE = "done"


class Startup:
    """Brings a drive bank up; ``step(t)`` each period until it returns True."""

    def __init__(self, bank: DriveBank) -> None:
        self.bank = bank
        settings = bank.scenario.controller
        self.timeout = settings.startup_timeout
        self.confirm = settings.confirm_configuration
        self.phase = Phase.WAITING
        self.started_at: float | None = None
        self.phase_since = 0.0
        self.configured_at = 0.0
        self._asked_version_at: float | None = None

    def step(self, t: float) -> bool:
        """One period at time t [s]; True once every drive is armed and confirmed."""
        if self.started_at is None:
            self.started_at = self.phase_since = t
        if self.phase is Phase.WAITING:
            self._waiting(t)
        elif self.phase is Phase.ARMING:
            self._arming(t)
        return self.phase is Phase.DONE

    def _waiting(self, t: float) -> None:
        bank = self.bank
        drives = bank.drives
        if bank.other_host:
            # Two hosts commanding one robot fight over every wheel: this one does not join.
            seen = ", ".join(
                f"{command.name} to {bank.label(node)}"
                for node, command in sorted(bank.other_host.items())
            )
            raise StartupError(
                f"another host commands the drives on {interface_name(bank.bus)} ({seen}): "
                "stop it before starting this controller"
            )
        missing = [n for n, d in drives.items() if d.heartbeat_at is None]
        elapsed = t - self.phase_since
        if missing:
            if elapsed > self.timeout:
                names = ", ".join(bank.label(n) for n in missing)
                raise StartupError(f"no heartbeat from node ID(s) {names} within {self.timeout} s")
            return
        unmeasured = self._check_encoder_rates()
        if unmeasured:
            if elapsed > self.timeout:
                self._check_encoder_rates(gaps=1)  # out of time: judge on what was seen
                names = ", ".join(bank.label(n) for n in unmeasured)
                raise StartupError(
                    f"no cyclic Get_Encoder_Estimates from node ID(s) {names} within "
                    f"{self.timeout} s: set the drive's encoder_msg_rate_ms, or "
                    "controller.encoder_polling: true"
                )
            return
        if self.confirm and not self._versions_checked(t, elapsed):
            return
        bank.configure(t, list(drives))
        self.configured_at = t
        self.phase, self.phase_since = Phase.ARMING, t

    def _versions_checked(self, t: float, elapsed: float) -> bool:
        """Whether every drive's version matches the endpoint table; StartupError otherwise."""
        bank = self.bank
        if bank.table is None:
            bank.use(endpoint_table(bank.scenario))
        table = bank.table
        assert table is not None
        unanswered = [n for n, d in bank.drives.items() if d.version is None]
        if unanswered:
            if elapsed > self.timeout:
                names = ", ".join(bank.label(n) for n in unanswered)
                raise StartupError(
                    f"no Get_Version answer from node ID(s) {names} within {self.timeout} s (a "
                    "bus too busy for its traffic, or firmware that does not answer it; "
                    "controller.confirm_configuration: false starts without the check)"
                )
            asked = self._asked_version_at
            if asked is None or t - asked >= VERSION_RETRY:
                bank.awaiting_version.update(unanswered)
                bank.request(Command.GET_VERSION, unanswered, t)
                self._asked_version_at = t
            return False
        wanted = (table.fw_version, table.hw_version)
        for node, drive in bank.drives.items():
            if drive.version != wanted:
                fw, hw = drive.version or ((0, 0, 0), (0, 0, 0))
                raise StartupError(
                    f"node {bank.label(node)} runs firmware {'.'.join(map(str, fw))} on "
                    f"hardware {'.'.join(map(str, hw))}; the endpoints the configuration is "
                    f"read back with are those of {table.describe()}: give controller.endpoints "
                    "(ODrive's flat_endpoints.json of that firmware), or "
                    "controller.confirm_configuration: false"
                )
        return True

    def _check_encoder_rates(self, gaps: int = ENCODER_GAPS) -> list[int]:
        """The drives whose encoder period is not measured yet (on ``gaps`` gaps); StartupError
        for one too slow for ``controller.stale_periods`` (skipped when polling by RTR)."""
        bank = self.bank
        settings = bank.scenario.controller
        if settings.encoder_polling:
            return []
        periods = settings.stale_periods
        allowed = periods * bank.period
        for node, drive in bank.drives.items():
            period = drive.encoder_period
            if drive.encoder_gaps >= gaps and period is not None and period > allowed + 1e-9:
                # Half the allowed age leaves room for a lost frame.
                advice = max(1, int(1000 * allowed / 2))
                raise StartupError(
                    f"node {bank.label(node)} sends Get_Encoder_Estimates every "
                    f"{1000 * period:.0f} ms; controller.stale_periods = {periods} allows "
                    f"{1000 * allowed:.0f} ms: set encoder_msg_rate_ms = {advice} on the "
                    "drive, or controller.encoder_polling: true"
                )
        return [n for n, d in bank.drives.items() if d.encoder_gaps < gaps]

    def _ready(self, drive: DriveView) -> bool:
        return (
            drive.state == AxisState.CLOSED_LOOP_CONTROL
            and not drive.errors
            and drive.heartbeat_at is not None
            and drive.heartbeat_at > self.phase_since
            and (drive.confirmed or not self.confirm)
        )

    def _arming(self, t: float) -> None:
        bank = self.bank
        bank.send_wheels((0.0, 0.0, 0.0, 0.0), t)
        ready = {n: self._ready(d) for n, d in bank.drives.items()}
        fresh = all(d.encoder_at is not None for d in bank.drives.values())
        if all(ready.values()) and fresh:
            self.phase = Phase.DONE
            bank.recording_encoder_gaps = False
            return
        waiting = [n for n, ok in ready.items() if not ok]
        if t - self.phase_since > self.timeout:
            raise StartupError(self._not_ready(waiting))
        if t - self.configured_at >= CONFIGURE_RETRY:
            # A configuration frame may have been lost (the drive is not armed, or it read back
            # another configuration): configure it again; an answer may have been lost: ask again.
            again = []
            for node in waiting:
                drive = bank.drives[node]
                mismatched = bank.mismatches(drive)
                armed = drive.state == AxisState.CLOSED_LOOP_CONTROL and not drive.errors
                if mismatched:
                    log.warning(
                        "node %s read back %s: configuring it again",
                        bank.label(node),
                        "; ".join(mismatched),
                    )
                if mismatched or not armed:
                    again.append(node)
                    bank.reconfigured[bank.wheel_of[node].key] += 1
                else:
                    bank.read_back(node, t)
            bank.configure(t, again)
            self.configured_at = t

    def _not_ready(self, waiting: list[int]) -> str:
        """One line: which drives did not get ready within the timeout, and how each stands
        (drives that stand alike named together)."""
        bank = self.bank
        if not waiting:
            return f"no encoder data from every drive within {self.timeout} s of arming"
        groups: dict[str, list[str]] = {}
        for node in waiting:
            groups.setdefault(self._why_not(node), []).append(bank.label(node))
        stands = "; ".join(f"{', '.join(nodes)} {why}" for why, nodes in groups.items())
        return f"node ID(s) not ready within {self.timeout} s of arming: {stands}"

    def _why_not(self, node: int) -> str:
        drive = self.bank.drives[node]
        armed = drive.state == AxisState.CLOSED_LOOP_CONTROL and not drive.errors
        if not armed:
            errors = error_names(drive.errors)
            state = state_name(drive.state)
            why = f"in {state}, errors {errors}: did not enter CLOSED_LOOP_CONTROL"
            if drive.state == AxisState.IDLE and not drive.errors:
                # A drive that heard the request arms or reports why not: this one never heard it.
                why += " (no request reached it: a bus too busy for its traffic?)"
            elif drive.errors == AxisError.WATCHDOG_TIMER_EXPIRED:
                why += " (no frame reached it within its watchdog: a bus too busy for its traffic?)"
            return why
        mismatched = self.bank.mismatches(drive) if self.confirm else []
        if mismatched:
            return f"armed, but reads back {'; '.join(mismatched)}"
        if self.confirm and not drive.confirmed:
            return (
                "armed, but no SDO answer confirmed the configuration (a bus too busy for its "
                "traffic; controller.confirm_configuration: false starts without the read-back)"
            )
        return "armed, but no heartbeat since"
