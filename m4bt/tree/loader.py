"""Build a py_trees tree from a YAML tree file, checking everything at load time.

The format is described in ``docs/trees.md``. :func:`load_tree` returns a
:class:`LoadedTree` or raises :class:`~m4bt.tree.errors.TreeLoadError` listing every
problem of the file (and of the files it includes) with file, line, column and node path.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from py_trees.behaviour import Behaviour

from m4bt.clock import Clock, WallClock
from m4bt.tree.build_errors import sorted_unique
from m4bt.tree.builder import Builder
from m4bt.tree.decorators import Placeholder
from m4bt.tree.errors import TreeError, TreeLoadError
from m4bt.tree.model import LeafOverride, LeafRequest, LoadedTree, NodeInfo
from m4bt.tree.plugins import import_plugins
from m4bt.tree.registry import DEFAULT_REGISTRY, Registry

__all__ = [
    "LeafOverride",
    "LeafRequest",
    "LoadedTree",
    "NodeInfo",
    "import_plugins",
    "load_tree",
    "placeholder_leaf",
    "validate_file",
]


def placeholder_leaf(request: LeafRequest) -> Behaviour:
    """A ``leaf_override`` that builds every leaf as a :class:`Placeholder` of the same name."""
    return Placeholder(name=request.node_name)


def load_tree(
    path: str | Path,
    *,
    registry: Registry = DEFAULT_REGISTRY,
    parameters: Mapping[str, Any] | None = None,
    context: Any = None,
    clock: Clock | None = None,
    leaf_override: LeafOverride | None = None,
    supplied_keys: Iterable[str] = (),
    trees_root: Path | None = None,
    subtree: str | None = None,
    check_reads: bool = True,
) -> LoadedTree:
    """Load, check and build the tree file ``path``; raises :class:`TreeLoadError` on any problem.

    ``parameters`` override the tree's parameters (of the named ``subtree`` when given).
    ``context`` goes untouched to every leaf: ``spec.cls(name=, params=, ports=, context=)``.
    ``clock`` drives the time-based decorators (default: :class:`~m4bt.clock.WallClock`).
    ``leaf_override`` may return a replacement for any leaf (None: build it normally).
    ``supplied_keys`` are blackboard keys that the mission provides, for the check that
    every key read is written. ``trees_root`` is the folder that includes may not leave
    (default: the folder of ``path``). ``subtree`` loads that subtree of the file as the root.
    ``check_reads=False`` skips the check that every key read is written (for drawing).
    """
    if registry is DEFAULT_REGISTRY:
        importlib.import_module("m4bt.behaviours")  # registers the built-in behaviours
    builder = Builder(
        registry=registry,
        context=context,
        clock=clock if clock is not None else WallClock(),
        leaf_override=leaf_override,
        trees_root=Path(trees_root if trees_root is not None else Path(path).parent),
    )
    tree = builder.build(Path(path), dict(parameters or {}), supplied_keys if check_reads else None, subtree)
    if builder.errors or tree is None:
        raise TreeLoadError(sorted_unique(builder.errors))
    return tree


def validate_file(
    path: str | Path,
    *,
    registry: Registry = DEFAULT_REGISTRY,
    parameters: Mapping[str, Any] | None = None,
    context: Any = None,
    clock: Clock | None = None,
    leaf_override: LeafOverride | None = None,
    supplied_keys: Iterable[str] = (),
    trees_root: Path | None = None,
    subtree: str | None = None,
    check_reads: bool = True,
) -> list[TreeError]:
    """Every problem of the tree file ``path`` (empty when it loads).

    Takes :func:`load_tree`'s arguments. Leaves are built as placeholders unless a
    ``leaf_override`` is given, so validation needs no services.
    """
    try:
        load_tree(
            path,
            registry=registry,
            parameters=parameters,
            context=context,
            clock=clock,
            leaf_override=leaf_override if leaf_override is not None else placeholder_leaf,
            supplied_keys=supplied_keys,
            trees_root=trees_root,
            subtree=subtree,
            check_reads=check_reads,
        )
    except TreeLoadError as error:
        return error.errors
    return []
