"""Registry of behaviour names: the only way a tree file can name code.

A leaf class declares its parameters (type, unit, default, required) and its ports
(the blackboard keys it reads and writes) with :func:`register_behaviour`. The loader
checks a tree file against these declarations and builds each leaf as::

    spec.cls(name=node_name, params=resolved_params, ports=resolved_keys, context=context)

where ``resolved_params`` holds every declared parameter (defaults filled in),
``resolved_keys`` maps every declared port name to an absolute blackboard key (after
subtree remapping and namespacing), and ``context`` is the leaf context that the
executive or the test harness passes to the loader untouched.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, TypeVar


class _Required:
    """Marker for a parameter without a default."""

    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()


@dataclass(frozen=True)
class ParamSpec:
    """A typed leaf parameter. ``type`` is one of int, float, str, bool, list, dict."""

    type: type
    default: Any = REQUIRED
    unit: str = ""
    doc: str = ""
    choices: tuple[Any, ...] = ()

    @property
    def required(self) -> bool:
        return self.default is REQUIRED


@dataclass(frozen=True)
class PortSpec:
    """A blackboard key that a leaf reads or writes; ``key`` is its default name.

    ``type`` (optional) is the Python type of the value: a reader and a writer of one key that
    declare types that do not agree (neither a subclass of the other; int and float agree) is a
    load error. A ``required`` port has no default: the tree must map it.
    """

    key: str
    doc: str = ""
    type: type | None = None
    required: bool = False


@dataclass(frozen=True)
class BehaviourSpec:
    """Everything the loader and the schema generator know about one behaviour name."""

    name: str
    cls: Callable[..., Any]
    params: Mapping[str, ParamSpec] = field(default_factory=dict)
    reads: Mapping[str, PortSpec] = field(default_factory=dict)
    writes: Mapping[str, PortSpec] = field(default_factory=dict)
    doc: str = ""
    is_condition: bool = False


class UnknownBehaviourError(KeyError):
    """A behaviour name that no registered behaviour has; carries close matches."""

    def __init__(self, name: str, suggestions: list[str]) -> None:
        super().__init__(name)
        self.name = name
        self.suggestions = suggestions

    def __str__(self) -> str:
        hint = f" (did you mean {' or '.join(self.suggestions)}?)" if self.suggestions else ""
        return f"unknown behaviour '{self.name}'{hint}"


class Registry:
    """Maps behaviour names to their specs."""

    def __init__(self) -> None:
        self._specs: dict[str, BehaviourSpec] = {}

    def add(self, spec: BehaviourSpec) -> None:
        """Register ``spec``; a second behaviour of the same name is an error."""
        if spec.name in self._specs and self._specs[spec.name].cls is not spec.cls:
            raise ValueError(f"behaviour '{spec.name}' is already registered")
        self._specs[spec.name] = spec

    def get(self, name: str) -> BehaviourSpec:
        """The spec of ``name``; raises :class:`UnknownBehaviourError` with suggestions."""
        try:
            return self._specs[name]
        except KeyError:
            raise UnknownBehaviourError(name, self.suggest(name)) from None

    def suggest(self, name: str, count: int = 3) -> list[str]:
        """Registered names close to ``name``, best first."""
        return difflib.get_close_matches(name, self._specs, n=count, cutoff=0.6)

    def __contains__(self, name: object) -> bool:
        return name in self._specs

    def __iter__(self) -> Iterator[BehaviourSpec]:
        return iter(sorted(self._specs.values(), key=lambda spec: spec.name))


DEFAULT_REGISTRY = Registry()
"""The registry that ``m4bt.behaviours`` and mission plugins register into."""

_T = TypeVar("_T", bound=type)


def register_behaviour(
    name: str | None = None,
    *,
    params: Mapping[str, ParamSpec] | None = None,
    reads: Mapping[str, PortSpec] | None = None,
    writes: Mapping[str, PortSpec] | None = None,
    is_condition: bool = False,
    registry: Registry = DEFAULT_REGISTRY,
) -> Callable[[_T], _T]:
    """Class decorator: register the class under ``name`` (default: the class name)."""

    def decorate(cls: _T) -> _T:
        registry.add(
            BehaviourSpec(
                name=name or cls.__name__,
                cls=cls,
                params=dict(params or {}),
                reads=dict(reads or {}),
                writes=dict(writes or {}),
                doc=(getattr(cls, "__doc__", None) or "").strip().split("\n\n")[0],
                is_condition=is_condition,
            )
        )
        return cls

    return decorate
