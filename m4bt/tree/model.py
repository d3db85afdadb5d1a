"""What the loader builds and hands out: the loaded tree, its nodes, and leaf requests."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from py_trees.behaviour import Behaviour

from m4bt.tree.errors import Location
from m4bt.tree.registry import BehaviourSpec


@dataclass(frozen=True)
class LeafRequest:
    """What the loader is about to build for one leaf; given to a ``leaf_override``."""

    node_path: str
    node_name: str
    spec: BehaviourSpec
    params: dict[str, Any]
    ports: dict[str, str]


LeafOverride = Callable[[LeafRequest], Behaviour | None]


@dataclass
class NodeInfo:
    """Where one node of the built tree came from and how it was configured."""

    path: str
    name: str
    kind: str
    """The node kind: ``sequence``, ``retry``, ... or ``behaviour`` for a leaf."""
    type_name: str
    """The behaviour name for a leaf, else the kind."""
    file: str
    line: int
    column: int
    behaviour: Behaviour
    params: dict[str, Any] = field(default_factory=dict)
    """Resolved leaf parameters, or the control node's arguments."""
    ports: dict[str, str] = field(default_factory=dict)
    """Leaf port name -> absolute blackboard key."""
    subtree: str | None = None
    """The subtree this node is the root of (as the instance named it), if any."""
    conditions: dict[str, str] = field(default_factory=dict)
    """Its pre- and post-condition scripts (``_skipIf``, ``_onSuccess``, ...) as written."""

    @property
    def location(self) -> Location:
        return Location(self.file, self.line, self.column)


@dataclass
class LoadedTree:
    """A built tree and what the loader learnt about it."""

    root: Behaviour
    file: Path
    nodes: dict[str, NodeInfo]
    """Node path (``/Mission/Navigate/Plan``) -> its info, in depth-first order."""
    blackboard_keys: set[str]
    """Every absolute blackboard key that a leaf reads or writes."""
    parameters: dict[str, Any]
    """The resolved parameters of the loaded tree (defaults with overrides applied)."""
    reads: dict[str, list[str]] = field(default_factory=dict)
    """Absolute key -> paths of the leaves that read it."""
    writes: dict[str, list[str]] = field(default_factory=dict)
    """Absolute key -> paths of the leaves that write it."""
    plugins: list[str] = field(default_factory=list)
    """Plugin modules that the files named (and that were imported)."""
    inputs: dict[str, str] = field(default_factory=dict)
    """Absolute key -> description of the keys that the loaded file declares as ``inputs``."""
    literals: dict[str, Any] = field(default_factory=dict)
    """Key -> value of the literals written on input ports (``ports: {tolerance_m: 0.3}``); the
    runner writes them before the first tick (``TreeRunner(initial_values=...)``)."""

    def initial_values(self, supplied: dict[str, Any] | None = None) -> dict[str, Any]:
        """What to write to the blackboard before the first tick: the literals and ``supplied``."""
        return {**self.literals, **(supplied or {})}

    _paths: dict[int, str] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._paths = {id(info.behaviour): path for path, info in self.nodes.items()}

    def path_of(self, behaviour: Behaviour) -> str:
        """The node path of ``behaviour`` (a node of this tree); KeyError for any other."""
        try:
            return self._paths[id(behaviour)]
        except KeyError:
            raise KeyError(f"{behaviour.name} is not a node of this tree") from None
