"""The sweep file schema, its grid of combinations, and their validation.

A sweep file names a scenario, a runner and the keys to vary; the grid is the product of the
values of every key, in the file's key order (the last key varies fastest). Each combination is
the scenario with its values set and is validated by the scenario schema before anything runs.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

import numpy as np
from pydantic import BaseModel, Field, ValidationError, field_validator, model_validator

from mecanum_hil.mecanum import catalog, config
from mecanum_hil.mecanum.config import Real, Section, StrictInt, _field
from mecanum_hil.mecanum.errors import ConfigError

MAX_COMBINATIONS = 100_000
"""A larger grid is refused: it is almost always a typo in a range."""

KEY_PATTERN = re.compile(r"^[a-z_][a-z0-9_]*(\.[a-z_][a-z0-9_]*)*$")

FORM_HINTS = {
    "range": "[start, stop] or [start, stop, step] (integers)",
    "linspace": "[first, last, count] (count an integer >= 2)",
}
VALUE_HINT = "a value is a number, a string, true/false, null, or a list of those"

Scalar = bool | int | float | str | None
Value = Scalar | list[Scalar]
"""A value a varied key takes: a YAML scalar, or a list of them (a pair of gains)."""


class IntegerRange(Section):
    """`{range: [a, b]}`: the integers a, a+1, ..., b-1 (b excluded, as Python's range)."""

    range: tuple[StrictInt, StrictInt] | tuple[StrictInt, StrictInt, StrictInt] = _field(
        description="[start, stop] or [start, stop, step]: start included, stop excluded; "
        "step (default 1) must not be 0."
    )

    @field_validator("range")
    @classmethod
    def _not_empty(cls, value: tuple[int, ...]) -> tuple[int, ...]:
        step = value[2] if len(value) == 3 else 1
        if step == 0:
            raise ValueError("step must not be 0")
        if not range(value[0], value[1], step):
            raise ValueError(f"range {list(value)} is empty (stop is excluded)")
        return value

    def values(self) -> list[Value]:
        return list(range(*self.range))


class Linspace(Section):
    """`{linspace: [a, b, n]}`: n evenly spaced numbers from a to b, both included."""

    linspace: tuple[Real, Real, Annotated[StrictInt, Field(ge=2, le=MAX_COMBINATIONS)]] = _field(
        description="[first, last, count], count >= 2; first and last are both included."
    )

    def values(self) -> list[Value]:
        first, last, count = self.linspace
        return [float(v) for v in np.linspace(first, last, count)]


Values = (
    Annotated[list[Value], Field(min_length=1, max_length=MAX_COMBINATIONS)]
    | IntegerRange
    | Linspace
)


class Sweep(Section):
    """A campaign: one scenario, one runner, the product of the varied keys' values."""

    scenario: str = _field(
        description="The scenario file, relative to the sweep file, or a built-in scenario's "
        "name (`circle`; `mecanum-hil list`).",
        min_length=1,
    )
    runner: Literal["simulate", "run"] = _field(
        description="simulate: the offline closed loop (scipy); run: the lockstep HIL run over "
        "a virtual CAN bus (firmware simulator, faults)."
    )
    vary: dict[str, Values] = _field(
        description="Dotted scenario key (`gains.orientation`, `noise.seed`, "
        "`faults.drop_rate`) -> a list of values, `{range: [a, b]}` or `{linspace: [a, b, n]}`.",
        min_length=1,
    )
    controller: Literal["unified", "naive"] = _field(
        "unified", "The law of the simulate runner (naive: the paper's baseline)."
    )
    noise: bool = _field(True, "false: every run ignores the scenario's noise (as --no-noise).")

    @field_validator("vary", mode="before")
    @classmethod
    def _forms(cls, vary: Any) -> Any:
        """Each value in the form its shape names, so an error names that form's problem."""
        if not isinstance(vary, dict):
            return vary
        forms: dict[str, type[Section]] = {"range": IntegerRange, "linspace": Linspace}
        parsed: dict[Any, Any] = {}
        for key, spec in vary.items():
            if isinstance(spec, dict) and len(spec) == 1 and next(iter(spec)) in forms:
                form = next(iter(spec))
                try:
                    parsed[key] = forms[form].model_validate(spec)
                except ValidationError as exc:
                    error = exc.errors()[0]
                    text = error["msg"].removeprefix("Value error, ")
                    if error["type"] != "value_error":
                        text = f"{text}; expected {FORM_HINTS[form]}"
                    raise ValueError(f"{key}: {form} = {spec[form]!r}: {text}") from None
            elif isinstance(spec, list):
                parsed[key] = spec
            else:
                raise ValueError(
                    f"{key} = {spec!r}: expected a list of values, {{range: [a, b]}} or "
                    "{linspace: [a, b, n]}"
                )
        return parsed

    @field_validator("vary")
    @classmethod
    def _keys(cls, vary: dict[str, Any]) -> dict[str, Any]:
        for key in vary:
            if not KEY_PATTERN.match(key):
                raise ValueError(f"{key!r} is not a dotted key (section.key)")
            if not _in_schema(config.Scenario, key.split(".")):
                raise ValueError(f"{key}: no such key in the scenario schema")
        return vary

    @model_validator(mode="after")
    def _size(self) -> Sweep:
        if self.controller == "naive" and self.runner != "simulate":
            raise ValueError("controller naive exists only with runner simulate")
        if math.prod(len(values_of(v)) for v in self.vary.values()) > MAX_COMBINATIONS:
            raise ValueError(f"the grid has more than {MAX_COMBINATIONS} combinations")
        return self


def values_of(spec: list[Value] | IntegerRange | Linspace) -> list[Value]:
    return spec.values() if isinstance(spec, (IntegerRange, Linspace)) else list(spec)


def _sections(annotation: Any) -> list[type[BaseModel]]:
    """The sections a field may hold (several for a tagged union, none for a plain value)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [model for arg in get_args(annotation) for model in _sections(arg)]


def _in_schema(model: type[BaseModel], parts: list[str]) -> bool:
    info = model.model_fields.get(parts[0])
    if info is None:
        return False
    if len(parts) == 1:
        return True
    return any(_in_schema(section, parts[1:]) for section in _sections(info.annotation))


def is_seed(key: str) -> bool:
    """Seeds are repetitions, not a parameter: the figures show the spread over them."""
    return key.rsplit(".", 1)[-1] == "seed"


@dataclass(frozen=True)
class Combination:
    """One run of the grid: its index, the varied values, and the resolved scenario (plain)."""

    index: int
    values: dict[str, Value]
    scenario: dict[str, Any]

    def label(self) -> str:
        return ", ".join(f"{key}={value!r}" for key, value in self.values.items())


@dataclass(frozen=True)
class Plan:
    """A validated campaign, ready to run."""

    source: str
    scenario_path: Path
    runner: str
    controller: str
    noise: bool
    keys: tuple[str, ...]
    combinations: tuple[Combination, ...]


def set_key(data: dict[str, Any], key: str, value: Value) -> None:
    """Set a dotted key in parsed scenario data, creating an absent section."""
    node = data
    parts = key.split(".")
    for depth, part in enumerate(parts[:-1]):
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        if not isinstance(child, dict):
            raise ConfigError(f"{'.'.join(parts[: depth + 1])} is not a section")
        node = child
    node[parts[-1]] = copy.deepcopy(value)


def plan(sweep: Sweep, scenario_path: Path, base: dict[str, Any], source: str) -> Plan:
    """Every combination of the grid, each validated; the first bad one raises ConfigError."""
    keys = tuple(sweep.vary)
    combinations = []
    grid = itertools.product(*(values_of(sweep.vary[key]) for key in keys))
    for index, values in enumerate(grid):
        data = copy.deepcopy(base)
        combination = dict(zip(keys, values, strict=True))
        label = ", ".join(f"{key}={value!r}" for key, value in combination.items())
        try:
            for key, value in combination.items():
                set_key(data, key, value)
            scenario = config.validate(data, scenario_path.name)
        except ConfigError as exc:
            raise ConfigError(f"{source}: combination {index} ({label}): {exc}") from None
        resolved = scenario.model_dump(mode="json")
        combinations.append(Combination(index, combination, resolved))
    runner, controller, noise = sweep.runner, sweep.controller, sweep.noise
    return Plan(source, scenario_path, runner, controller, noise, keys, tuple(combinations))


def validate(data: Any, source: str = "sweep") -> Sweep:
    """Validate parsed YAML into a :class:`Sweep`, or raise a one-line ConfigError."""
    return config.validate_model(Sweep, data, source, _describe)


def _describe(error: Any) -> str:
    loc = [str(part) for part in error["loc"]]
    if loc[:1] == ["vary"] and len(loc) > 2:  # inside a list of values
        return f"vary: {loc[1]} = {error['input']!r}: {VALUE_HINT}"
    path = ".".join(loc) if loc else "(top level)"
    if loc[:1] == ["vary"] and len(loc) == 2:
        path = f"vary: {loc[1]}"
    message = error["msg"].removeprefix("Value error, ")
    if error["type"] == "missing":
        return f"{path}: required key is missing"
    if error["type"] == "extra_forbidden":
        return f"{path}: unknown key"
    if isinstance(error["input"], dict):  # a check across keys: the message names them
        return f"{path}: {message}" if loc else message
    return f"{path} = {error['input']!r}: {message}"


def load(path: str | Path) -> Plan:
    """Read a sweep file and its scenario, and validate every combination."""
    path = Path(path)
    sweep = validate(config.read_yaml(path), path.name)
    try:
        scenario_path = catalog.resolve(sweep.scenario, "scenario", base=path.parent).resolve()
    except ConfigError as exc:
        raise ConfigError(f"{path.name}: scenario: {exc}") from None
    base = config.read_yaml(scenario_path)
    if not isinstance(base, dict):
        raise ConfigError(f"{scenario_path.name}: expected a mapping of keys at the top level")
    return plan(sweep, scenario_path, base, path.name)


def shortened(campaign: Plan, seconds: float) -> Plan:
    """``campaign`` with every run ending after ``seconds`` [s], as :func:`config.shortened`
    cuts one; a combination it cannot cut raises ConfigError naming it."""
    combinations = []
    for combination in campaign.combinations:
        try:
            scenario = config.validate(combination.scenario, campaign.scenario_path.name)
            short = config.shortened(scenario, seconds).model_dump(mode="json")
        except ConfigError as exc:
            raise ConfigError(
                f"{campaign.source}: combination {combination.index} ({combination.label()}): {exc}"
            ) from None
        combinations.append(Combination(combination.index, combination.values, short))
    return dataclasses.replace(campaign, combinations=tuple(combinations))
