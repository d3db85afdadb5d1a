"""m4bt's configuration as ROS 2 parameters: the mission file gives the values, ROS may override them.

Every field of the chosen :class:`~m4bt.config.M4Config` sections becomes a read-at-start
parameter named ``section.field`` (``controller.max_speed_mps``, ``drive.port``), declared
with the value that the mission file (or the default) gives. Values passed to the node
(``--ros-args -p controller.max_speed_mps:=0.3`` or ``--params-file FILE``) override them
and are checked like a mission's ``config:`` overrides, so a wrong name or type is a clear
:class:`~m4bt.config.ConfigError`. Tuples are ROS arrays. A tuple of tuples (a polygon, such as
``planner.geofence_polygon_m``), which no ROS parameter type holds, is a string in the list form
that Nav2 uses for its footprint: ``-p "planner.geofence_polygon_m:='[[0, 0], [4, 0], [4, 3]]'"``.
Parameters are read once at start-up: changing one later has no effect.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from collections.abc import Iterable
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from m4bt.config import ConfigError, M4Config, apply_overrides

_READ_AT_START = ParameterDescriptor(
    dynamic_typing=True,
    read_only=True,
    description="m4bt configuration, read at start-up (see m4bt/config.py)",
)


def config_parameter_names(config: M4Config, sections: Iterable[str]) -> list[str]:
    """``section.field`` (``section.group.field`` for a nested group) of every field of ``sections``."""
    names = []
    for section in sections:
        values = getattr(config, section, None)
        if values is None or not dataclasses.is_dataclass(values):
            raise ConfigError(f"unknown configuration section '{section}'")
        names += [name for name, _ in _fields(values, section)]
    return names


def declare_config_parameters(node: Node, config: M4Config, sections: Iterable[str]) -> M4Config:
    """Declare ``sections`` of ``config`` as parameters of ``node``; return ``config`` with the node's values.

    Raises :class:`ConfigError` for a value of the wrong type (the message names the
    parameter). Parameters given to the node for a field of another section, or for no
    field at all, are not declared and so are ignored by rclpy, as for any node. A field
    whose value is None (no ROS parameter type holds it) is not declared.
    """
    overrides: dict[str, Any] = {}
    for name in config_parameter_names(config, sections):
        default = _value_at(config, name)
        if _holds_tuples(config, name):
            text = node.declare_parameter(name, json.dumps(_as_lists(default)), _READ_AT_START).value
            value = _parsed_list(name, text)
            default = _as_lists(default)
        else:
            value = node.declare_parameter(name, default, _READ_AT_START).value
            value = list(value) if isinstance(value, list | tuple) or hasattr(value, "tolist") else value
        if value != (list(default) if isinstance(default, tuple) else default):
            *groups, field_name = name.split(".")
            target = overrides
            for group in groups:
                target = target.setdefault(group, {})
            target[field_name] = value
    return apply_overrides(config, overrides) if overrides else config


def _fields(values: Any, prefix: str) -> list[tuple[str, Any]]:
    """``(dotted name, value)`` of every leaf field below the dataclass ``values``."""
    leaves = []
    for item in dataclasses.fields(values):
        value = getattr(values, item.name)
        name = f"{prefix}.{item.name}"
        if dataclasses.is_dataclass(value):
            leaves += _fields(value, name)
        elif value is not None:
            leaves.append((name, value))
    return leaves


def _value_at(config: M4Config, dotted: str) -> Any:
    value: Any = config
    for part in dotted.split("."):
        value = getattr(value, part)
    return value


def _holds_tuples(config: M4Config, dotted: str) -> bool:
    """Whether field ``dotted`` is a tuple of tuples (a polygon, a list of polygons)."""
    *groups, field_name = dotted.split(".")
    section: Any = config
    for group in groups:
        section = getattr(section, group)
    hint = typing.get_type_hints(type(section))[field_name]
    items = typing.get_args(hint)
    return typing.get_origin(hint) is tuple and bool(items) and typing.get_origin(items[0]) is tuple


def _as_lists(value: Any) -> Any:
    """Nested tuples as nested lists (JSON's form)."""
    return [_as_lists(item) for item in value] if isinstance(value, tuple | list) else value


def _parsed_list(name: str, text: Any) -> Any:
    """The nested list that the string parameter ``name`` holds (JSON: numbers and lists only)."""
    expected = f"'{name}': expected a string holding a list such as '[[x, y], ...]', found {text!r}"
    try:
        value = json.loads(text) if isinstance(text, str) else None
    except json.JSONDecodeError as error:
        raise ConfigError(f"{expected} ({error.msg})") from None
    if not isinstance(value, list):
        raise ConfigError(expected)
    return value
