"""Where a node of a tree is built: its source file, its parameters and its key namespace.

A subtree instance gets a :class:`Scope` of its own: relative keys resolve in the instance's
namespace unless the instance remaps them (see ``docs/trees.md``, "Subtrees").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from m4bt.tree.yaml_source import YamlMap


@dataclass
class SourceFile:
    """One parsed tree file."""

    path: Path
    """Resolved path."""
    data: YamlMap
    parameter_defaults: dict[str, Any]
    subtrees: YamlMap
    inputs: dict[str, str]
    """Absolute key -> description: the keys that the file expects the mission to supply."""
    parameter_values: dict[str, Any] = field(default_factory=dict)
    """The file's parameters as its nodes see them: defaults, with the mission's overrides
    for the file that was loaded."""

    def __post_init__(self) -> None:
        self.parameter_values = dict(self.parameter_defaults)

    @property
    def display(self) -> str:
        return self.data.loc.file


@dataclass
class Scope:
    """What names mean where a node is built: parameters and blackboard namespace."""

    file: SourceFile
    parameters: dict[str, Any]
    namespace: str
    """Absolute namespace of keys that are not remapped: '' at the root, else the instance path."""
    remaps: dict[str, str] = field(default_factory=dict)
    """First segment of a relative key -> the absolute key it stands for."""
    used_keys: set[str] = field(default_factory=set)
    """First segments of the relative keys resolved in this scope."""
    chain: tuple[str, ...] = ()
    """The subtree instantiations that led here, for cycle detection."""

    def resolve_key(self, reference: str) -> str:
        if reference.startswith("/"):
            return reference
        first, _, rest = reference.partition("/")
        self.used_keys.add(first)
        if first in self.remaps:
            return self.remaps[first] + (f"/{rest}" if rest else "")
        return f"{self.namespace}/{reference}"
