"""The scenario file reference, generated from the schema (docs/scenario-reference.md holds it)."""

from __future__ import annotations

from typing import Any, get_args, get_origin

from pydantic import BaseModel
from pydantic.fields import FieldInfo

from mecanum_hil.mecanum import config, sweep

SECTIONS = (
    ("", config.Scenario),
    ("robot", config.Robot),
    ("robot.imu", config.Imu),
    ("initial_state", config.InitialState),
    ("trajectory", config.Trajectory),
    ("trajectory.position (type: circle)", config.CirclePath),
    ("trajectory.position (type: line)", config.LinePath),
    ("trajectory.position (type: spline)", config.SplinePath),
    ("trajectory.orientation (type: constant)", config.ConstantOrientation),
    ("trajectory.orientation (type: linear)", config.LinearOrientation),
    ("gains", config.Gains),
    ("sigma", config.SigmaSchedule),
    ("noise", config.Noise),
    ("controller", config.ControllerSettings),
    ("supervisor", config.Supervisor),
    ("limits", config.Limits),
    ("energy", config.Energy),
    ("identification", config.Identification),
    ("drive", config.Drive),
    ("plant", config.Plant),
    ("bus", config.Bus),
    ("operator", config.Operator),
    ("recording", config.Recording),
    ("ros", config.Ros),
    ("faults", config.Faults),
    ("faults.burst", config.Burst),
    ("faults.reboot", config.Reboot),
    ("faults.encoder_freeze", config.EncoderFreeze),
    ("faults.plant", config.PlantFaults),
    ("faults.foreign", config.ForeignDevice),
    ("faults.patch", config.FrictionPatch),
    ("faults.push", config.Push),
)


SWEEP_SECTIONS = (
    ("", sweep.Sweep),
    ("vary values: range", sweep.IntegerRange),
    ("vary values: linspace", sweep.Linspace),
)


def _bounds(info: FieldInfo) -> str:
    parts = []
    for item in info.metadata:
        for name, symbol in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
            value = getattr(item, name, None)
            if value is not None:
                parts.append(f"{symbol} {value}")
        if getattr(item, "min_length", None):
            parts.append(f"at least {item.min_length} items")
    return ", ".join(parts)


def _default(info: FieldInfo) -> str:
    if info.is_required():
        return "required"
    value = info.default
    if isinstance(value, BaseModel):
        return "(section)"
    return f"`{value!r}`" if value is not None else "absent"


def _type_name(annotation: Any) -> str:
    origin = get_origin(annotation)
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return "section"
    if origin is None:
        return getattr(annotation, "__name__", str(annotation))
    args = [a for a in get_args(annotation) if a is not type(None)]
    name = getattr(origin, "__name__", str(origin))
    if name == "Annotated":
        return _type_name(args[0])
    if name in ("Union", "UnionType"):
        names = dict.fromkeys(_type_name(a) for a in args)  # one "section" for a tagged union
        return " or ".join(names)
    if name == "Literal":
        return " / ".join(repr(a) for a in get_args(annotation))
    return f"{name}[{', '.join(_type_name(a) for a in args)}]"


def markdown_reference(sections: tuple[tuple[str, type[BaseModel]], ...] = SECTIONS) -> str:
    """One table per section: key, type, default, bounds, meaning."""
    lines: list[str] = []
    for title, model in sections:
        lines.append(
            f"**{title or 'top level'}** ({(model.__doc__ or '').strip().splitlines()[0]})"
        )
        lines.append("")
        lines.append("| key | type | default | bounds | meaning |")
        lines.append("|---|---|---|---|---|")
        for name, info in model.model_fields.items():
            description = (info.description or "").replace("|", "\\|")
            lines.append(
                f"| `{name}` | {_type_name(info.annotation).replace('|', 'or')} | {_default(info)} "
                f"| {_bounds(info)} | {description} |"
            )
        lines.append("")
    return "\n".join(lines)
