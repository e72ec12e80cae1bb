"""The sideways/forward ratio and the modes' saving over the parameters' ranges.

Each figure is computed at the nominal parameters and again with one parameter at each end of
its range (mecanum/robot_parameters.py), the others nominal: each parameter's sensitivity. The
range given is the figure at the two corners the sensitivities point to, run: every parameter
at the end of its range that lowers the figure, then every one at the end that raises it (the
corners of the box of ranges, the figure taken as monotonic in each parameter). The parameters
that decide a figure are those whose effects are the largest. The saving, two long runs a
case, is run at each range's high end only and its effect at the low end taken on the same
line (``one_sided``: linear in the parameter).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.robot_parameters import Range, ranges

BOTH: dict[str, float | None] = {"forward": 0.0, "sideways": 90.0}


@dataclass(frozen=True)
class Effect:
    """What one key at each end of its range makes of a figure."""

    key: str
    at_low: float
    at_high: float


@dataclass(frozen=True)
class Spread:
    """A figure at the nominal parameters and its range over theirs."""

    name: str
    nominal: float
    effects: tuple[Effect, ...]
    low: float
    """At the corner of the ranges that lowers it most."""
    high: float
    """At the corner that raises it most."""

    def deciding(self, count: int = 3) -> list[tuple[str, float]]:
        """The keys that move the figure most, with how far (high end minus low end)."""
        moved = [(e.key, e.at_high - e.at_low) for e in self.effects]
        return sorted(moved, key=lambda kv: -abs(kv[1]))[:count]

    def text(self, digits: int = 2, scale: float = 1.0, unit: str = "") -> str:
        def f(x: float) -> str:
            return f"{x * scale:.{digits}f}"

        deciding = ", ".join(
            f"`{k}` {'+' if d >= 0 else '-'}{abs(d) * scale:.{digits}f}" for k, d in self.deciding()
        )
        return f"{f(self.nominal)}{unit} ({f(self.low)} to {f(self.high)}{unit}; {deciding})"


def with_value(scenario: config.Scenario, key: str, value: float) -> config.Scenario:
    """``scenario`` with the dotted ``key`` set to ``value``."""
    return config.override(scenario, {key: value}, "ranges")


def variants(
    base: config.Scenario, keys: Sequence[Range], one_sided: bool = False
) -> list[tuple[str, str, config.Scenario]]:
    """(key, end, scenario) for the nominal run and each key at each end of its range (at its
    high end only, ``one_sided``)."""
    out: list[tuple[str, str, config.Scenario]] = [("", "nominal", base)]
    for r in keys:
        if not one_sided:
            out.append((r.key, "low", with_value(base, r.key, r.low)))
        out.append((r.key, "high", with_value(base, r.key, r.high)))
    return out


def _nominal(scenario: config.Scenario, key: str) -> float:
    section, name = key.split(".")
    return float(getattr(getattr(scenario, section), name))


def _ratio_job(job: tuple[config.Scenario, float]) -> float:
    from mecanum_hil.deploy.tools.energy import energy_table, ratios

    scenario, speed = job
    rows = energy_table(scenario, [speed], BOTH)
    if any(row.stop_reason for row in rows):
        return math.nan
    return ratios(rows)[speed]


def _saving_job(scenario: config.Scenario) -> float:
    from mecanum_hil.deploy.tools.saving import saving

    return saving(scenario).share


def _spreads(
    name: Callable[[Any], str],
    cases: Sequence[Any],
    job: Callable[[Any], float],
    base: config.Scenario,
    with_case: Callable[[config.Scenario, Any], Any],
    workers: int,
    one_sided: bool = False,
) -> list[Spread]:
    keys = [r for r in ranges() if r.energy]
    runs = variants(base, keys, one_sided)
    jobs = [with_case(varied, case) for case in cases for _, _, varied in runs]
    values = _map(job, jobs, workers)
    corners = []
    all_effects = []
    for c, case in enumerate(cases):
        mine = values[c * len(runs) : (c + 1) * len(runs)]
        effects = []
        for k, r in enumerate(keys):
            if one_sided:
                high = mine[1 + k]
                nominal = _nominal(base, r.key)
                slope = (high - mine[0]) / (r.high - nominal)
                low = mine[0] + slope * (r.low - nominal)
            else:
                low, high = mine[1 + 2 * k], mine[2 + 2 * k]
            effects.append(Effect(r.key, low, high))
        all_effects.append((mine[0], tuple(effects)))
        for lowest in (True, False):
            corner = base
            for r, e in zip(keys, effects, strict=True):
                corner = with_value(corner, r.key, _end(r, e, lowest))
            corners.append(with_case(corner, case))
    corner_values = _map(job, corners, workers)
    return [
        Spread(name(case), nominal, effects, corner_values[2 * c], corner_values[2 * c + 1])
        for c, (case, (nominal, effects)) in enumerate(zip(cases, all_effects, strict=True))
    ]


def _map(job: Callable[[Any], float], jobs: Sequence[Any], workers: int) -> list[float]:
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            return list(pool.map(job, jobs))
    return [job(j) for j in jobs]


def _end(r: Range, e: Effect, lowest: bool) -> float:
    """The end of ``r`` at which the figure is lowest (highest: ``lowest`` False)."""
    pick = min if lowest else max
    return pick(((e.at_low, r.low), (e.at_high, r.high)))[1]


def ratio_spreads(base: config.Scenario, speeds: Sequence[float], workers: int = 1) -> list[Spread]:
    """The sideways/forward ratio at each speed [m/s], over the parameters' ranges."""
    return _spreads(
        lambda speed: f"{speed:g} m/s",
        speeds,
        _ratio_job,
        base,
        lambda scenario, speed: (scenario, speed),
        workers,
    )


def saving_spread(scenario: config.Scenario, workers: int = 1) -> Spread:
    """The modes' saving on ``scenario`` (deploy/tools/saving.py) over the parameters' ranges."""
    return _spreads(
        lambda _: "saving",
        [None],
        _saving_job,
        scenario,
        lambda case, _: case,
        workers,
        one_sided=True,
    )[0]
