"""Test harness for mission trees: scripted leaves, a manual clock, event-log assertions.

Load any tree or subtree file with some leaves replaced by scripts, tick it on a
:class:`~m4bt.clock.ManualClock`, and assert over what happened::

    from m4bt import testing
    from m4bt.testing import FAILURE, RUNNING, SUCCESS, script, step

    tree = testing.load(
        "trees/default.yaml",
        substitute={
            "*Detector": script(FAILURE),                   # every detector: never fires
            "NoPathTwice": script(FAILURE, FAILURE, SUCCESS, then=FAILURE),
            "ComputeGroundPath": script(step(RUNNING, writes={"path": [[0, 0], [1, 0]]}), SUCCESS),
            ...
        },
        inputs={"/goals": ((1.0, 0.0),)},
    )
    tree.tick_until("TransformToAerial:SUCCESS", max_ticks=50)
    tree.assert_order("NoPathTwice:SUCCESS", "TransformToAerial:SUCCESS", "GroundNavigation:RUNNING")

Patterns (for ``substitute``) are globs matched against a leaf's name, its path and its
behaviour name; the first pattern that matches wins. Event patterns are described at
:func:`event_matches`. Nothing here needs ROS. See ``docs/testing.md``.
"""

from __future__ import annotations

import fnmatch
import json
import re
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from m4bt.behaviours.services import LeafContext, Services
from m4bt.behaviours.worker import InlineExecutor
from m4bt.clock import ManualClock
from m4bt.config import M4Config
from m4bt.executive.events import Event, EventLog
from m4bt.executive.runner import Executive, NodeStats, TreeRunner
from m4bt.tree import DEFAULT_REGISTRY, LeafOverride, LoadedTree, Registry, load_tree
from m4bt.tree.substitution import (
    FAILURE,
    INVALID,
    RUNNING,
    SUCCESS,
    Script,
    ScriptedLeaf,
    StatusLike,
    Step,
    as_status,
    load_substitution_rules,
    script,
    step,
    substitution,
)

__all__ = [
    "FAILURE",
    "INVALID",
    "RUNNING",
    "SUCCESS",
    "InlineExecutor",
    "ManualClock",
    "Script",
    "ScriptedLeaf",
    "Step",
    "TreeHarness",
    "as_status",
    "event_matches",
    "load",
    "load_substitution_rules",
    "node_matches",
    "script",
    "step",
    "substitution",
]


# --------------------------------------------------------------------------- workers


# --------------------------------------------------------------------------- event patterns

_STATUS_PATTERN = re.compile(
    r"^(?P<node>[^:]+):(?:(?P<old>[A-Z*]+)->)?(?P<new>[A-Z*]+)(?:\[(?P<reason>[A-Z_*]+)\])?$"
)


def is_key_pattern(pattern: str) -> bool:
    """Whether ``pattern`` is a blackboard pattern (``/key`` or ``/key=VALUE``), not a node path.

    A node path also starts with ``/``; it is told apart by the ``:STATUS`` before any ``=``.
    """
    return pattern.startswith("/") and ":" not in pattern.partition("=")[0]


def node_matches(path: str, node_pattern: str) -> bool:
    """Whether the node ``path`` matches ``node_pattern``: a glob over the path or the name, or a
    path suffix."""
    return (
        fnmatch.fnmatchcase(path, node_pattern)
        or fnmatch.fnmatchcase(path.rsplit("/", 1)[-1], node_pattern)
        or path.endswith("/" + node_pattern)
    )


def event_matches(event: Event, pattern: str) -> bool:
    """Whether ``event`` matches ``pattern``.

    * ``"NODE:STATUS"``: NODE went to STATUS. NODE is a glob over the node's name or path
      (``"/Mission/Navigate/AerialNeeded/Spin"``), or a path suffix (``"GroundNavigation"``,
      ``"*/AerialNeeded/Spin"``). STATUS is SUCCESS, FAILURE, RUNNING, INVALID, SKIPPED or ``*``.
    * ``"NODE:OLD->NEW"``: that exact transition; ``"NODE:FAILURE[TRANSFORM_TIMEOUT]"``: with
      that reason.
    * ``"/key"``: the blackboard key changed; ``"/key=VALUE"``: changed to a value whose JSON
      form (strings without quotes) is VALUE, e.g. ``"/switch_reason=NO_PATH"``.
    * ``"kind:NAME"`` for other events, e.g. ``"detector_fired:NoPathTwice"``.
    """
    if is_key_pattern(pattern):
        if event.kind != "blackboard":
            return False
        key, has_value, expected = pattern.partition("=")
        if event.key != key:
            return False
        if not has_value:
            return True
        shown = event.value if isinstance(event.value, str) else _compact(event.value)
        return shown == expected
    match = _STATUS_PATTERN.match(pattern)
    if match is not None and event.kind == "status":
        if not node_matches(event.node, match["node"]):
            return False
        for part, actual in (("old", event.old), ("new", event.new), ("reason", event.reason)):
            wanted = match[part]
            if wanted is not None and wanted != "*" and wanted != actual:
                return False
        return True
    kind, _, node = pattern.partition(":")
    return event.kind == kind and (not node or node_matches(event.node, node))


def _compact(value: Any) -> str:
    return json.dumps(value, separators=(",", ":"))


# --------------------------------------------------------------------------- harness


class TreeHarness:
    """A tree ticked on a manual clock, with its event log.

    Each :meth:`tick` ticks the tree once at the clock's current time, then advances the
    clock by ``period_s`` (default: one period of ``executive.tick_rate_hz``).
    """

    def __init__(
        self,
        root: Behaviour,
        *,
        clock: ManualClock,
        config: M4Config | None = None,
        watched_keys: Iterable[str] = (),
        inputs: Mapping[str, Any] | None = None,
        period_s: float | None = None,
        loaded: LoadedTree | None = None,
        events: EventLog | None = None,
        services: Services | None = None,
    ) -> None:
        self.root = root
        self.clock = clock
        self.config = config if config is not None else M4Config()
        self.period_s = period_s if period_s is not None else 1.0 / self.config.executive.tick_rate_hz
        self.loaded = loaded
        self.services = services
        self.inputs = dict(inputs or {})
        self.events = events if events is not None else EventLog(clock)
        self.runner = TreeRunner(root, self.events, watched_keys, inputs)

    # --- ticking -----------------------------------------------------------------

    @property
    def status(self) -> Status:
        return self.root.status

    @property
    def ticks(self) -> int:
        return self.runner.ticks

    def tick(self, count: int = 1) -> Status:
        """Tick ``count`` times (the clock advances after each); the root's status."""
        for _ in range(count):
            self.runner.tick()
            self.clock.advance(self.period_s)
        return self.root.status

    def tick_until(self, until: StatusLike | Callable[[TreeHarness], bool], max_ticks: int = 100) -> int:
        """Tick until ``until`` holds; the number of ticks it took. AssertionError after ``max_ticks``.

        ``until`` is a root status (``SUCCESS``, ``"FAILURE"``), an event pattern
        (``"TransformToAerial:SUCCESS"``, see :func:`event_matches`) or a predicate of the harness.
        """
        check = self._condition(until)
        for count in range(1, max_ticks + 1):
            self.tick()
            if check(self):
                return count
        raise AssertionError(
            f"tick_until({until!r}) did not hold within {max_ticks} ticks; root is {self.root.status.name}\n"
            + self.trace_text(last=25)
        )

    def _condition(self, until: StatusLike | Callable[[TreeHarness], bool]) -> Callable[[TreeHarness], bool]:
        if callable(until) and not isinstance(until, Status):
            return until
        if isinstance(until, str) and (":" in until or until.startswith("/")):
            self.check_pattern(until)
            start = len(self.events.events)
            return lambda harness: any(event_matches(e, until) for e in harness.events.events[start:])
        wanted = as_status(until)
        return lambda harness: harness.root.status == wanted

    def halt(self) -> None:
        """Halt the tree as the executive does when a mission is cancelled."""
        self.runner.halt()

    def executive(self) -> Executive:
        """An :class:`~m4bt.executive.Executive` for this tree on the manual clock.

        ``harness.executive().run()`` runs the tree as a mission (each wait jumps the clock
        to the next tick), recording into the same event log and statistics as :meth:`tick`.
        """
        return Executive(
            self.runner,
            clock=self.clock,
            config=self.config,
            services=self.services,
            wait_until=self.clock.set,
        )

    # --- inspection --------------------------------------------------------------

    def node(self, name: str) -> Behaviour:
        """The node whose path is ``name``, or whose name or path suffix is ``name`` (must be unique)."""
        found = [
            node
            for node in self.root.iterate()
            if self.runner.paths[id(node)] == name or self.runner.paths[id(node)].endswith("/" + name)
        ]
        if len(found) != 1:
            raise KeyError(f"{len(found)} nodes match {name!r}")
        return found[0]

    def blackboard(self, key: str, default: Any = None) -> Any:
        """The value of the absolute blackboard ``key`` (``default`` when unset)."""
        return py_trees.blackboard.Blackboard.storage.get(key, default)

    def node_stats(self) -> dict[str, NodeStats]:
        return self.runner.node_stats()

    def transitions(self) -> list[tuple[int, str, str, str]]:
        """Every status transition as (tick, node path, old, new): the tree's status trace."""
        return [(e.tick, e.node, e.old, e.new) for e in self.events.events if e.kind == "status"]

    def trace_text(self, last: int | None = None) -> str:
        """The event log as text (the ``last`` events only when given)."""
        events = self.events.events if last is None else self.events.events[-last:]
        return "\n".join(str(event) for event in events)

    # --- assertions --------------------------------------------------------------

    def check_pattern(self, pattern: str) -> None:
        """Raise ValueError when ``pattern`` can match no event of this tree.

        A key pattern must name a watched blackboard key; any other pattern must name, in its
        node part, at least one node of the tree. So an assertion never passes vacuously
        because of a typo or a pattern of the wrong form.
        """
        if is_key_pattern(pattern):
            key = pattern.partition("=")[0]
            if key not in self.runner.watched_keys:
                raise ValueError(
                    f"pattern {pattern!r} names blackboard key {key!r}, which the tree does not use "
                    f"(keys: {', '.join(self.runner.watched_keys) or 'none'}); a node path needs ':STATUS'"
                )
            return
        match = _STATUS_PATTERN.match(pattern)
        node = match["node"] if match is not None else pattern.partition(":")[2]
        if not node or node == "*":
            return
        if not any(node_matches(path, node) for path in self.runner.paths.values()):
            raise ValueError(f"pattern {pattern!r} matches no node of the tree (node part {node!r})")

    def find(self, pattern: str) -> list[Event]:
        """Every event matching ``pattern`` (ValueError for a pattern that can match nothing)."""
        self.check_pattern(pattern)
        return [event for event in self.events.events if event_matches(event, pattern)]

    def assert_order(self, *patterns: str) -> list[Event]:
        """Assert that events matching ``patterns`` happened in this order; returns the matches.

        Each pattern is searched after the event that matched the one before it.
        """
        for pattern in patterns:
            self.check_pattern(pattern)
        matched: list[Event] = []
        position = 0
        events = self.events.events
        for pattern in patterns:
            for index in range(position, len(events)):
                if event_matches(events[index], pattern):
                    matched.append(events[index])
                    position = index + 1
                    break
            else:
                after = f" after '{matched[-1]}'" if matched else ""
                raise AssertionError(
                    f"assert_order: no event matches {pattern!r}{after}\n" + self.trace_text(last=30)
                )
        return matched

    def assert_never(self, pattern: str) -> None:
        """Assert that no event matches ``pattern``."""
        found = self.find(pattern)
        if found:
            raise AssertionError(f"assert_never: {pattern!r} matched {len(found)} events, first: {found[0]}")


def load(
    path: str | Path,
    *,
    substitute: Mapping[str, LeafOverride] | str | Path | None = None,
    inputs: Mapping[str, Any] | None = None,
    parameters: Mapping[str, Any] | None = None,
    config: M4Config | None = None,
    services: Services | None = None,
    clock: ManualClock | None = None,
    subtree: str | None = None,
    trees_root: Path | None = None,
    registry: Registry = DEFAULT_REGISTRY,
    period_s: float | None = None,
    executor: Executor | None = None,
) -> TreeHarness:
    """Load a tree (or ``subtree`` of the file) for a test, with leaves substituted by pattern.

    ``inputs`` are the blackboard keys the mission would supply (``{"/goals": ...}``).
    Leaves that are not substituted are built for real with a :class:`LeafContext` of the
    manual clock, ``config``, ``services`` (may be None when no remaining leaf calls one)
    and ``executor`` (default :class:`InlineExecutor`: worker jobs finish at once). A
    substitution pattern that matches no leaf is an error (it is usually a typo). ``substitute``
    may be a rules file (YAML or JSON, :func:`load_substitution_rules`).
    """
    clock = clock if clock is not None else ManualClock()
    config = config if config is not None else M4Config()
    events = EventLog(clock)
    context = LeafContext(
        clock=clock,
        config=config,
        services=services,
        events=events.leaf_sink,
        executor=executor if executor is not None else InlineExecutor(),
    )
    if isinstance(substitute, str | Path):
        substitute = load_substitution_rules(substitute)
    override, used = substitution(substitute or {})
    loaded = load_tree(
        path,
        registry=registry,
        parameters=parameters,
        context=context,
        clock=clock,
        leaf_override=override,
        supplied_keys=list(inputs or {}),
        trees_root=trees_root,
        subtree=subtree,
    )
    unused = set(substitute or {}) - used
    if unused:
        raise ValueError(f"substitution patterns matched no leaf: {sorted(unused)}")
    return TreeHarness(
        loaded.root,
        clock=clock,
        config=config,
        watched_keys=loaded.blackboard_keys,
        inputs=loaded.initial_values(dict(inputs or {})),
        period_s=period_s,
        loaded=loaded,
        events=events,
        services=services,
    )
