"""The electrical energy the drives report drawing: their Get_Powers (or bus voltage times
current), integrated by trapezoids over the run [J]."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Protocol

from mecanum_hil.mecanum.protocol import Command

_POWERS = Command.GET_POWERS


class PowerReader(Protocol):
    """What the meter keeps in a drive's view."""

    power_at: float | None
    power: float
    energy: float
    power_source: Command | None


class EnergyMeter:
    """Integrates each drive's reported power, from its first report on."""

    def measure(
        self, drive: PowerReader, command: Command, signals: Mapping[str, float], t: float
    ) -> bool:
        """Take a Get_Powers or Get_Bus_Voltage_Current at time t [s]; False when the drive
        already reports its power the other way (the first one it sent is the one counted)."""
        if drive.power_source is None:
            drive.power_source = command
        elif drive.power_source is not command:
            return False
        if command is _POWERS:
            power = signals["Electrical_Power"]
        else:
            power = signals["Bus_Voltage"] * signals["Bus_Current"]
        if drive.power_at is not None and t > drive.power_at:
            drive.energy += 0.5 * (drive.power + power) * (t - drive.power_at)
        drive.power_at, drive.power = t, power
        return True

    @staticmethod
    def total(drives: Iterable[PowerReader]) -> float | None:
        """Energy the drives reported drawing [J] (regeneration counts negative); None when no
        drive reports its power."""
        reporting = [d for d in drives if d.power_source is not None]
        return sum(d.energy for d in reporting) if reporting else None
