"""The mission executive: build a mission from its file, tick its tree, report how it ended.

A mission file (``missions/*.yaml``) names a tree file, the tree's parameters, overrides of
:class:`~m4bt.config.M4Config`, the goals, plugin modules, a time limit and a backend. The
:class:`Executive` ticks the tree at ``executive.tick_rate_hz`` on an injectable clock and
stops on a terminal status, on the mission time limit, or on :meth:`Executive.cancel`
(SIGINT in ``m4bt run``). Stopping halts the tree, so every running leaf's ``terminate()``
runs and the robot is stopped. The run is recorded in an :class:`EventLog` (``events.jsonl``):
every status transition and every change of a blackboard key that the tree declares.

Backends (the simulator, a robot over ROS) plug in through :data:`BACKENDS`: a mission's
``backend: sim`` names a ``module:function`` factory there, imported only when a mission
runs on it. A backend whose module does not exist yet is reported as not available.
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import enum
import importlib
import json
import math
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import IO, Any, Protocol

import numpy as np
import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from m4bt.behaviours.services import LeafContext, Services
from m4bt.behaviours.signals import Point2D
from m4bt.clock import Clock
from m4bt.config import ConfigProblem, M4Config, apply_overrides, override_problems
from m4bt.exits import EXIT_INTERRUPTED, bad_input_errors
from m4bt.tree import (
    LeafOverride,
    LoadedTree,
    Location,
    TreeError,
    TreeLoadError,
    YamlList,
    YamlMap,
    import_plugins,
    load_tree,
    load_yaml_file,
    validate_file,
)
from m4bt.tree.names import bounded_repr
from m4bt.tree.yaml_source import display_path
from m4bt.types import ZERO_TWIST, ReasonCode

# --------------------------------------------------------------------------- results


class MissionOutcome(enum.Enum):
    """How a mission ended."""

    SUCCEEDED = "SUCCEEDED"
    FAILED = "FAILED"
    CANCELED = "CANCELED"


@dataclass
class NodeStats:
    """How often one node was ticked, and what it returned (status name -> count)."""

    ticks: int = 0
    statuses: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class MissionResult:
    """The end of a mission: outcome, reason code, duration in clock seconds, per-node statistics."""

    outcome: MissionOutcome
    reason: ReasonCode
    duration_s: float
    node_stats: dict[str, NodeStats]
    ticks: int = 0

    def to_json(self) -> dict[str, Any]:
        return {
            "outcome": self.outcome.value,
            "reason": self.reason.value,
            "duration_s": self.duration_s,
            "ticks": self.ticks,
            "node_stats": {path: dataclasses.asdict(stats) for path, stats in self.node_stats.items()},
        }


# --------------------------------------------------------------------------- events

_ARRAY_INLINE_LIMIT = 1024
"""Arrays with at most this many elements go to the event log in full; larger ones as a summary."""


def to_json(value: Any) -> Any:
    """``value`` as plain JSON data: dataclasses as objects, enums by value, arrays as lists.

    Non-finite floats become the strings "nan", "inf" and "-inf" (strict JSON has no such
    numbers). An array of more than 1024 elements is summarised as its shape, dtype, min and max.
    """
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else str(value)
    if isinstance(value, enum.Enum):
        return to_json(value.value)
    if isinstance(value, np.ndarray):
        if value.size > _ARRAY_INLINE_LIMIT:
            finite = value[np.isfinite(value)] if np.issubdtype(value.dtype, np.floating) else value
            summary: dict[str, Any] = {"shape": list(value.shape), "dtype": str(value.dtype)}
            if finite.size:
                summary |= {"min": to_json(finite.min().item()), "max": to_json(finite.max().item())}
            return summary
        return to_json(value.tolist())
    if isinstance(value, np.generic):
        return to_json(value.item())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_json(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(key): to_json(item) for key, item in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        return [to_json(item) for item in value]
    return repr(value)


@dataclass(frozen=True)
class Event:
    """One line of the event log.

    ``kind`` is ``status`` (``node`` went ``old`` -> ``new``, with the leaf's ``reason``),
    ``blackboard`` (``key`` changed to ``value``, as JSON data), ``mission_start``,
    ``mission_end`` or a leaf's own event (``dropped_scan``, ``detector_fired``, ...) with
    its ``detail``.
    """

    time_s: float
    tick: int
    kind: str
    node: str = ""
    old: str = ""
    new: str = ""
    reason: str = ""
    key: str = ""
    value: Any = None
    detail: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        line: dict[str, Any] = {"t": self.time_s, "tick": self.tick, "kind": self.kind}
        if self.kind == "status":
            line |= {"node": self.node, "from": self.old, "to": self.new, "reason": self.reason}
        elif self.kind == "blackboard":
            line |= {"key": self.key, "value": self.value}
        else:
            if self.node:
                line["node"] = self.node
            line |= self.detail
        return line

    def __str__(self) -> str:
        if self.kind == "status":
            reason = f" [{self.reason}]" if self.reason and self.reason != ReasonCode.NONE.value else ""
            return f"tick {self.tick} t={self.time_s:.2f}: {self.node} {self.old} -> {self.new}{reason}"
        if self.kind == "blackboard":
            return f"tick {self.tick} t={self.time_s:.2f}: {self.key} = {json.dumps(self.value)[:120]}"
        return (
            f"tick {self.tick} t={self.time_s:.2f}: {self.kind} {self.node} {json.dumps(self.detail)[:120]}"
        )


class EventLog:
    """The events of one run, in memory and (when given a file) as JSON Lines.

    ``leaf_sink`` is the :data:`~m4bt.behaviours.services.EventSink` to give the leaves.
    """

    def __init__(self, clock: Clock, stream: IO[str] | None = None) -> None:
        self.clock = clock
        self.events: list[Event] = []
        self.tick = 0
        self._stream = stream

    @classmethod
    def to_file(cls, clock: Clock, path: Path) -> EventLog:
        """A log that also writes ``path`` (its folder is created)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        return cls(clock, path.open("w", encoding="utf-8"))

    def append(self, event: Event) -> None:
        self.events.append(event)
        if self._stream is not None:
            self._stream.write(json.dumps(event.to_json()) + "\n")

    def record(self, kind: str, **fields: Any) -> None:
        """Append an event of ``kind`` at the current clock time and tick."""
        self.append(Event(self.clock.now(), self.tick, kind, **fields))

    def leaf_sink(self, kind: str, fields: dict[str, Any]) -> None:
        details = dict(fields)
        node = str(details.pop("node", ""))
        self.record(kind, node=node, detail={key: to_json(value) for key, value in details.items()})

    def close(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._stream = None


# --------------------------------------------------------------------------- ticking


def node_paths(root: Behaviour) -> dict[int, str]:
    """``id(node)`` -> ``/Root/Child/...`` path of every node below and including ``root``."""
    paths: dict[int, str] = {}
    pending: list[tuple[Behaviour, str]] = [(root, "")]
    while pending:
        node, parent_path = pending.pop()
        path = f"{parent_path}/{node.name}"
        paths[id(node)] = path
        pending.extend((child, path) for child in reversed(node.children))
    return paths


class TreeRunner:
    """Ticks a tree one tick at a time and records what happened.

    Each tick records, in the order they happen, the status transitions of every node
    (when it finishes its tick, and when it is stopped: the runner wraps each node's
    ``stop``), then the changes of the ``watched_keys`` of the blackboard; it also counts
    each node's ticks and results. ``initial_values`` are written to the blackboard before
    the first tick. A tree has at most one runner. Used by the :class:`Executive` and by
    :mod:`m4bt.testing`.
    """

    def __init__(
        self,
        root: Behaviour,
        events: EventLog,
        watched_keys: Iterable[str] = (),
        initial_values: Mapping[str, Any] | None = None,
    ) -> None:
        if getattr(root, "_m4bt_runner", False):
            raise ValueError(f"tree '{root.name}' already has a TreeRunner; use that one")
        root._m4bt_runner = True  # type: ignore[attr-defined]
        self.root = root
        self.events = events
        self.paths = node_paths(root)
        self._nodes = list(root.iterate())
        self._last_status = {id(node): node.status for node in self._nodes}
        for node in self._nodes:
            self._record_stops_of(node)
        self._stats = {id(node): NodeStats() for node in self._nodes}
        self.watched_keys = sorted(set(watched_keys) | set(initial_values or {}))
        self._initial_values = dict(initial_values or {})
        self._last_values: dict[str, tuple[Any, str]] = {}
        self.ticks = 0
        self._started = False

    def start(self) -> None:
        """Clear the watched keys and write the initial values (done by the first tick)."""
        storage = py_trees.blackboard.Blackboard.storage
        for key in self.watched_keys:
            storage.pop(key, None)
        for key, value in self._initial_values.items():
            py_trees.blackboard.Blackboard.set(key, value)
        self._started = True
        self._record_key_changes()

    def tick(self) -> Status:
        """Tick the tree once; returns the root's status."""
        if not self._started:
            self.start()
        self.ticks += 1
        self.events.tick = self.ticks
        for node in self.root.tick():
            stats = self._stats[id(node)]
            stats.ticks += 1
            name = node.status.name
            stats.statuses[name] = stats.statuses.get(name, 0) + 1
            self._record_transition(node)
        self._record_halted()
        self._record_key_changes()
        return self.root.status

    def halt(self) -> None:
        """Stop the tree: every running node is stopped (its ``terminate()`` runs)."""
        self.root.stop(Status.INVALID)
        self._record_halted()
        self._record_key_changes()

    def _record_stops_of(self, node: Behaviour) -> None:
        stop = node.stop

        def recording_stop(new_status: Status = Status.INVALID) -> None:
            stop(new_status)
            self._record_transition(node)

        setattr(node, "stop", recording_stop)  # noqa: B010  (an instance attribute shadows the method)

    def node_stats(self) -> dict[str, NodeStats]:
        return {self.paths[id(node)]: self._stats[id(node)] for node in self._nodes}

    def _record_transition(self, node: Behaviour) -> None:
        old = self._last_status[id(node)]
        if node.status == old:
            return
        self._last_status[id(node)] = node.status
        reason = getattr(node, "reason", ReasonCode.NONE)
        self.events.record(
            "status",
            node=self.paths[id(node)],
            old=old.name,
            new=node.status.name,
            reason=reason.value if isinstance(reason, ReasonCode) else str(reason),
        )

    def _record_halted(self) -> None:
        for node in self._nodes:
            if node.status != self._last_status[id(node)]:
                self._record_transition(node)

    def _record_key_changes(self) -> None:
        storage = py_trees.blackboard.Blackboard.storage
        for key in self.watched_keys:
            value = storage.get(key, _UNSET)
            last = self._last_values.get(key)
            if last is not None and last[0] is value:
                continue
            data = None if value is _UNSET else to_json(value)
            text = json.dumps(data, sort_keys=True)
            if last is None and value is _UNSET:
                self._last_values[key] = (value, text)
                continue
            if last is None or last[1] != text:
                self.events.record("blackboard", key=key, value=data)
            self._last_values[key] = (value, text)


_UNSET = object()


def failure_reason(node: Behaviour) -> ReasonCode:
    """Why ``node`` failed: the reason of the last failed leaf on its failure path (NONE if none says)."""
    reason = getattr(node, "reason", ReasonCode.NONE)
    if node.status == Status.FAILURE and isinstance(reason, ReasonCode) and reason != ReasonCode.NONE:
        return reason
    for child in reversed(node.children):
        if child.status == Status.FAILURE:
            child_reason = failure_reason(child)
            if child_reason != ReasonCode.NONE:
                return child_reason
    return ReasonCode.NONE


class TickObserver(Protocol):
    """Watches a run (the logs and live monitors of :mod:`m4bt.observe`); must never block.

    ``on_start`` comes before the first tick, ``on_tick`` after each tick (the runner's
    ``events`` hold everything recorded so far), ``on_end`` once the tree is halted.
    """

    def on_start(self, runner: TreeRunner) -> None: ...

    def on_tick(self, runner: TreeRunner) -> None: ...

    def on_end(self, runner: TreeRunner, result: MissionResult) -> None: ...


class Executive:
    """Ticks a mission tree at its rate until it ends, the time limit passes or it is cancelled.

    ``runner`` holds the tree and its event log. ``wait_until(time_s)`` returns once the
    clock reads at least ``time_s``: a simulator steps its world, a test advances a
    ManualClock; None waits in real time (and wakes on :meth:`cancel`). ``services.robot``
    is sent a stop when the mission ends. ``show_tree`` receives a unicode snapshot of the
    tree after each tick, ``on_tick`` the tree's root (for a progress display); ``observers``
    are called around and after every tick.
    """

    def __init__(
        self,
        runner: TreeRunner,
        *,
        clock: Clock,
        config: M4Config,
        services: Services | None = None,
        wait_until: Callable[[float], None] | None = None,
        show_tree: Callable[[str], None] | None = None,
        on_tick: Callable[[Behaviour], None] | None = None,
        observers: Sequence[TickObserver] = (),
    ) -> None:
        self.runner = runner
        self.root = runner.root
        self.events = runner.events
        self.clock = clock
        self.config = config
        self.services = services
        self._wait_until = wait_until
        self._show_tree = show_tree
        self._on_tick = on_tick
        self._observers = tuple(observers)
        self._cancel = threading.Event()

    def cancel(self) -> None:
        """Ask the run to stop (CANCELED) before its next tick; safe from a signal handler or thread."""
        self._cancel.set()

    def _wait(self, time_s: float) -> None:
        if self._wait_until is not None:
            self._wait_until(time_s)
        else:
            self._cancel.wait(max(0.0, time_s - self.clock.now()))

    def run(self) -> MissionResult:
        """Tick until the mission ends; the tree is halted and the robot stopped whenever it ends."""
        period_s = 1.0 / self.config.executive.tick_rate_hz
        time_limit_s = self.config.executive.mission_timeout_s
        start_s = self.clock.now()
        next_tick_s = start_s
        self.events.record("mission_start", detail={"tick_rate_hz": self.config.executive.tick_rate_hz})
        for observer in self._observers:
            observer.on_start(self.runner)
        while True:
            if self._cancel.is_set():
                return self._finish(MissionOutcome.CANCELED, ReasonCode.CANCELED, start_s)
            if self.clock.now() - start_s >= time_limit_s:
                return self._finish(MissionOutcome.CANCELED, ReasonCode.MISSION_TIMEOUT, start_s)
            try:
                status = self.runner.tick()
            except Exception as error:
                self.events.record("tick_error", detail={"error": f"{type(error).__name__}: {error}"})
                return self._finish(MissionOutcome.FAILED, ReasonCode.TREE_FAILED, start_s)
            if self._show_tree is not None:
                self._show_tree(py_trees.display.unicode_tree(self.root, show_status=True))
            if self._on_tick is not None:
                self._on_tick(self.root)
            for observer in self._observers:
                observer.on_tick(self.runner)
            if status == Status.SUCCESS:
                return self._finish(MissionOutcome.SUCCEEDED, ReasonCode.SUCCEEDED, start_s)
            if status == Status.FAILURE:
                reason = failure_reason(self.root)
                reason = reason if reason != ReasonCode.NONE else ReasonCode.TREE_FAILED
                return self._finish(MissionOutcome.FAILED, reason, start_s)
            next_tick_s = max(next_tick_s + period_s, self.clock.now())
            self._wait(next_tick_s)

    def _finish(self, outcome: MissionOutcome, reason: ReasonCode, start_s: float) -> MissionResult:
        self.runner.halt()
        if self.services is not None:
            self.services.robot.send_velocity(ZERO_TWIST)
        duration_s = self.clock.now() - start_s
        self.events.record("mission_end", detail={"outcome": outcome.value, "reason": reason.value})
        result = MissionResult(outcome, reason, duration_s, self.runner.node_stats(), self.runner.ticks)
        for observer in self._observers:
            observer.on_end(self.runner, result)
        return result


# --------------------------------------------------------------------------- missions

MISSION_KEYS: dict[str, str] = {
    "tree": "the tree file, relative to the mission file",
    "trees_root": "the folder that the tree's includes may not leave, relative to the mission file "
    "(default: the tree file's folder)",
    "parameters": "values for the tree's parameters",
    "config": "overrides of the m4bt configuration (section: {field: value})",
    "goals": "the goals, in order: a list of [x, y] in metres, map frame",
    "plugins": "modules to import (they register behaviours)",
    "time_limit_s": "the mission is CANCELED (MISSION_TIMEOUT) after this much clock time, in seconds",
    "backend": "what the tree drives: a name of the backend table (sim, ros)",
    "world": "the simulated world (sim backend): size, features, start; see docs/simulator.md",
    "doc": "free text, kept for readers",
}
MAX_GOALS = 10_000
"""The most goals a mission file may list."""
GOALS_KEY = "/goals"
"""The blackboard key that holds the goals not yet started (the tree declares it as an input)."""
DEFAULT_BACKEND = "sim"
DEFAULT_MISSION_FILE = Path("missions/default.yaml")
"""What ``m4bt run`` runs when no mission is named (relative to the working directory)."""


@dataclass(frozen=True)
class Mission:
    """A checked mission file. ``config`` has the mission's overrides and time limit applied."""

    file: Path
    tree_file: Path
    parameters: dict[str, Any]
    config: M4Config
    goals: tuple[Point2D, ...]
    plugins: tuple[str, ...]
    backend: str
    trees_root: Path | None = None
    """The folder that the tree's includes may not leave (None: the tree file's folder)."""

    def initial_values(self) -> dict[str, Any]:
        """What the executive writes to the blackboard before the first tick."""
        return {GOALS_KEY: self.goals}


def _error(where: Location, message: str, **details: Any) -> TreeError:
    return TreeError.at(where, message, **details)


def _config_errors(data: YamlMap) -> tuple[M4Config, list[TreeError]]:
    """Apply the mission's ``config:`` overrides; every bad entry gives an error at its line."""
    overrides = data.get("config")
    if overrides is None:
        return M4Config(), []
    if not isinstance(overrides, YamlMap):
        return M4Config(), [
            _error(data.value_loc("config"), "'config' must be a mapping", expected="section: {...}")
        ]
    config, problems = override_problems(overrides)
    errors = [_error(_override_loc(overrides, problem), f"config: {problem.message}") for problem in problems]
    return (M4Config(), errors) if errors else (config, [])


def _override_loc(overrides: YamlMap, problem: ConfigProblem) -> Location:
    """Where the file gives the first field of ``problem`` that it overrides (its key when the key is
    unknown): the deepest entry of the dotted path that the file holds."""
    for dotted in problem.paths:
        entries, where = overrides, None
        for depth, key in enumerate(parts := dotted.split(".")):
            if not isinstance(entries, YamlMap) or key not in entries:
                break
            last = depth == len(parts) - 1
            where = entries.key_loc(key) if last and problem.unknown_key else entries.value_loc(key)
            entries = entries[key]
        else:
            return where if where is not None else overrides.loc
    return overrides.loc


def _config_section(data: YamlMap, name: str) -> Mapping[str, Any]:
    """The mission's ``config.<name>`` overrides (empty when absent or not a mapping)."""
    config = data.get("config")
    section = config.get(name) if isinstance(config, Mapping) else None
    return section if isinstance(section, Mapping) else {}


def _goal_errors(data: YamlMap) -> tuple[tuple[Point2D, ...], list[TreeError]]:
    goals = data.get("goals")
    expected = "goals: a non-empty list of [x, y] in metres"
    if not isinstance(goals, YamlList) or not goals:
        where = data.value_loc("goals") if "goals" in data else data.loc
        return (), [_error(where, "a mission needs goals", expected=expected, found=bounded_repr(goals))]
    if len(goals) > MAX_GOALS:
        return (), [
            _error(data.value_loc("goals"), f"{len(goals)} goals", expected=f"at most {MAX_GOALS} goals")
        ]
    parsed: list[Point2D] = []
    errors = []
    for index, goal in enumerate(goals):
        numbers = (
            isinstance(goal, list)
            and len(goal) == 2
            and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in goal)
        )
        if not numbers:
            errors.append(
                _error(
                    goals.item_loc(index),
                    f"goal {index + 1} is not [x, y]",
                    expected="[x, y]",
                    found=bounded_repr(goal),
                )
            )
            continue
        parsed.append((float(goal[0]), float(goal[1])))
    return tuple(parsed), errors


def load_mission(path: str | Path, *, trees_root: Path | None = None) -> Mission:
    """Read and check a mission file; raises :class:`~m4bt.tree.TreeLoadError` with every problem.

    The tree itself is not built here (see :func:`validate_mission` and :func:`build_tree`),
    but the mission's plugins are imported, so that their behaviours can be found.
    ``trees_root`` (``--trees-root``) replaces the mission's own ``trees_root:``.
    """
    mission_path = Path(path)
    data = load_yaml_file(mission_path, what="mission file")
    errors: list[TreeError] = []
    for key in data:
        if key not in MISSION_KEYS:
            errors.append(
                _error(
                    data.key_loc(key),
                    f"unknown mission key {bounded_repr(key)}",
                    expected="one of " + ", ".join(MISSION_KEYS),
                    found=bounded_repr(key),
                    suggestions=difflib.get_close_matches(str(key), MISSION_KEYS, n=3, cutoff=0.6),
                )
            )
    tree = data.get("tree")
    tree_file = mission_path
    if not isinstance(tree, str) or not tree:
        where = data.value_loc("tree") if "tree" in data else data.loc
        errors.append(
            _error(
                where, "a mission needs 'tree: <tree file>'", expected="a file name", found=bounded_repr(tree)
            )
        )
    else:
        tree_file = mission_path.parent / tree
        if not tree_file.is_file():
            errors.append(
                _error(data.value_loc("tree"), f"tree file '{tree}' not found", found=str(tree_file))
            )
    if trees_root is None and "trees_root" in data:
        written = data["trees_root"]
        trees_root = mission_path.parent / str(written)
        if not isinstance(written, str) or not written or not trees_root.is_dir():
            errors.append(
                _error(
                    data.value_loc("trees_root"),
                    f"trees_root {written!r} is not a folder",
                    expected="a folder, relative to the mission file",
                    found=str(trees_root),
                )
            )
            trees_root = None
    parameters = data.get("parameters", {})
    if not isinstance(parameters, dict):
        errors.append(
            _error(data.value_loc("parameters"), "'parameters' must be a mapping", expected="name: value")
        )
        parameters = {}
    config, config_errors = _config_errors(data)
    errors += config_errors
    goals, goal_errors = _goal_errors(data)
    errors += goal_errors
    plugins = data.get("plugins", YamlList(data.loc))
    if not isinstance(plugins, YamlList):
        errors.append(_error(data.value_loc("plugins"), "'plugins' must be a list", expected="[module, ...]"))
        plugins = YamlList(data.loc)
    locations = [plugins.item_loc(i) for i in range(len(plugins))]
    errors += import_plugins(plugins, locations, mission_path.parent)
    if "time_limit_s" in data:
        limit = data["time_limit_s"]
        if isinstance(limit, bool) or not isinstance(limit, int | float) or not 0 < limit < math.inf:
            errors.append(
                _error(data.value_loc("time_limit_s"), "'time_limit_s' must be a positive number of seconds")
            )
        elif "mission_timeout_s" in _config_section(data, "executive"):
            errors.append(
                _error(
                    data.key_loc("time_limit_s"),
                    "the time limit is given twice (time_limit_s and config.executive.mission_timeout_s)",
                )
            )
        elif not config_errors:
            config = apply_overrides(config, {"executive": {"mission_timeout_s": float(limit)}})
    backend = data.get("backend", DEFAULT_BACKEND)
    if backend not in BACKENDS:
        errors.append(
            _error(
                data.value_loc("backend"),
                f"unknown backend {bounded_repr(backend)}",
                expected="one of " + ", ".join(BACKENDS),
                found=bounded_repr(backend),
                suggestions=difflib.get_close_matches(str(backend), BACKENDS, n=3, cutoff=0.6),
            )
        )
    if errors:
        raise TreeLoadError(errors)
    return Mission(
        file=mission_path,
        tree_file=tree_file,
        parameters=dict(parameters),
        config=config,
        goals=goals,
        plugins=tuple(plugins),
        backend=str(backend),
        trees_root=trees_root,
    )


def validate_mission(path: str | Path, *, trees_root: Path | None = None) -> list[TreeError]:
    """Every problem of a mission file, of its tree and, for a simulated mission, of its world and
    goals (empty when all load); needs no services. ``trees_root`` as for :func:`load_mission`."""
    try:
        mission = load_mission(path, trees_root=trees_root)
    except TreeLoadError as error:
        return error.errors
    errors = validate_tree(mission)
    if mission.backend == "sim":
        from m4bt.sim.world import mission_world_errors  # numpy and scipy: only for sim missions

        errors = errors + mission_world_errors(mission.file, mission.goals, mission.config)
    return errors


def validate_tree(mission: Mission) -> list[TreeError]:
    """Every problem of the mission's tree, loaded with its parameters, goals and trees root."""
    return validate_file(
        mission.tree_file,
        parameters=mission.parameters,
        supplied_keys=[GOALS_KEY],
        trees_root=mission.trees_root,
    )


def build_tree(
    mission: Mission, context: LeafContext, *, leaf_override: LeafOverride | None = None
) -> LoadedTree:
    """Load the mission's tree with its parameters, the leaves given ``context``."""
    return load_tree(
        mission.tree_file,
        parameters=mission.parameters,
        context=context,
        clock=context.clock,
        leaf_override=leaf_override,
        supplied_keys=[GOALS_KEY],
        trees_root=mission.trees_root,
    )


# --------------------------------------------------------------------------- backends


class Backend(Protocol):
    """What a mission runs on: services (with the robot), the clock, and how to wait for time."""

    services: Services
    clock: Clock

    def wait_until(self, time_s: float) -> None:
        """Return once ``clock.now() >= time_s`` (a simulator steps its world until then)."""
        ...

    def close(self) -> None:
        """Release what the backend holds (threads, ports, the simulated world)."""
        ...


BackendFactory = Callable[[Mission], Backend]

BACKENDS: dict[str, str] = {
    "sim": "m4bt.sim.backend:create_backend",
    "ros": "m4bt.ros.backend:create_backend",
}
"""Backend name -> ``module:function`` of its factory ``(Mission) -> Backend``.

The module is imported only when a mission runs on the backend. A backend arrives by
providing that module; until then :func:`resolve_backend` says that it is not available.
"""


class BackendUnavailableError(RuntimeError):
    """The mission's backend has no implementation (yet) in this installation."""


def resolve_backend(name: str) -> BackendFactory:
    """The factory of backend ``name``; :class:`BackendUnavailableError` when its module does not exist."""
    if name not in BACKENDS:
        raise BackendUnavailableError(f"unknown backend '{name}' (known: {', '.join(BACKENDS)})")
    module_name, function_name = BACKENDS[name].split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        missing = error.name or ""
        if module_name == missing or module_name.startswith(missing + "."):
            raise BackendUnavailableError(
                f"no '{name}' backend is available yet: its module {module_name} does not exist "
                f"in this installation (the {name} backend arrives with its own issue)"
            ) from None
        raise
    factory: BackendFactory = getattr(module, function_name)
    return factory


def run_mission(
    mission: Mission,
    backend: Backend,
    *,
    events: EventLog | None = None,
    show_tree: Callable[[str], None] | None = None,
    on_tick: Callable[[Behaviour], None] | None = None,
    install_sigint: bool = False,
    on_sigint: Callable[[], None] | None = None,
    leaf_override: LeafOverride | None = None,
    observers: Sequence[TickObserver] = (),
    tap_services: Callable[[Services], Services] | None = None,
) -> MissionResult:
    """Build the mission's tree on ``backend`` and run it to the end.

    With ``install_sigint``, SIGINT (Ctrl-C) cancels the run; ``on_sigint`` is then called for
    each SIGINT, after the cancel, from the signal handler. ``leaf_override`` replaces leaves
    (``m4bt run --substitute``: scripted leaves).

    A backend with an ``executor`` attribute runs the leaves' long jobs there (the simulator
    runs them inline, so that simulated time waits for them); otherwise the shared thread pool does.
    ``tap_services`` may wrap the services the leaves get (a recorder that logs what they send);
    ``observers`` watch each tick.
    """
    events = events if events is not None else EventLog(backend.clock)
    context = LeafContext(
        clock=backend.clock,
        config=mission.config,
        services=tap_services(backend.services) if tap_services is not None else backend.services,
        events=events.leaf_sink,
        executor=getattr(backend, "executor", None),
    )
    tree = build_tree(mission, context, leaf_override=leaf_override)
    executive = Executive(
        TreeRunner(tree.root, events, tree.blackboard_keys, tree.initial_values(mission.initial_values())),
        clock=backend.clock,
        config=mission.config,
        services=backend.services,
        wait_until=backend.wait_until,
        show_tree=show_tree,
        on_tick=on_tick,
        observers=observers,
    )
    previous = None
    if install_sigint:

        def cancel_on_sigint(signum: int, frame: FrameType | None) -> None:
            executive.cancel()
            if on_sigint is not None:
                on_sigint()

        previous = signal.signal(signal.SIGINT, cancel_on_sigint)
    try:
        return executive.run()
    finally:
        if install_sigint:
            signal.signal(signal.SIGINT, previous)


# --------------------------------------------------------------------------- CLI


def mission_path_problem(path: Path) -> str:
    """Why ``path`` cannot be a mission file, for a person ('' when it may be one): a folder, a
    missing file (with the names it may be a typo of), or a tree file."""
    if path.is_dir():
        inside = sorted(str(found) for found in path.glob("*.yaml"))[:5]
        listing = f": {', '.join(inside)}" if inside else ""
        return f"{path} is a folder; name a mission file in it{listing}"
    if not path.exists():
        folder = path.parent if path.parent.is_dir() else Path(".")
        candidates = [str(found) for found in folder.glob("*.yaml")] + [
            str(found) for found in Path("missions").glob("*.yaml")
        ]
        close = difflib.get_close_matches(str(path), sorted(set(candidates)), n=2, cutoff=0.75)
        hint = f"; did you mean {' or '.join(close)}?" if close else ""
        return f"mission file {path} not found{hint}"
    is_tree = path.suffix.lower() == ".xml"  # a BehaviorTree.CPP tree, never a mission
    if not is_tree:
        try:
            data = load_yaml_file(path, what="mission file")
        except TreeLoadError:
            return ""  # load_mission reports the problem with its line
        is_tree = "root" in data and "tree" not in data
    if is_tree:
        return (
            f"{path} is a tree file, not a mission: a mission file names it ('tree: {path.name}') with its "
            f"goals and world; run one with 'm4bt run missions/default.yaml', or draw this tree with "
            f"'m4bt show {path}' (docs/missions.md)"
        )
    return ""


class RunInterrupts:
    """What Ctrl-C does in ``m4bt run``: the first cancels the mission (the tree is halted, the
    robot stopped) and the run folder is still written; another one, before or while the report
    is drawn, leaves ``report.png`` out once ``summary.json`` is written, and never before."""

    def __init__(self, stream: IO[str]) -> None:
        self.stream = stream
        self.count = 0
        self.summary_written = False

    def during_run(self) -> None:
        """Called by the run's SIGINT handler (the mission is already being cancelled)."""
        self.count += 1
        if self.count == 1:
            print(
                "\nm4bt run: cancelling, writing the report… (Ctrl-C again: summary.json only)",
                file=self.stream,
            )

    def during_report(self, signum: int, frame: FrameType | None) -> None:
        """SIGINT handler while the run folder is written."""
        self.count += 1
        if self.summary_written:
            raise KeyboardInterrupt
        print("\nm4bt run: writing summary.json, then stopping", file=self.stream)

    def after_summary(self) -> None:
        """Called once ``summary.json`` is on disk: stop now if a second Ctrl-C came."""
        self.summary_written = True
        if self.count >= 2:
            raise KeyboardInterrupt


EXIT_SUCCEEDED, EXIT_MISSION_DID_NOT_SUCCEED, EXIT_BAD_MISSION, EXIT_NO_BACKEND = 0, 1, 2, 3


def _substitution_override(rules_file: Path, mission: Mission) -> tuple[LeafOverride | None, list[TreeError]]:
    """The leaf override of a rules file, or the file's errors (a pattern that matches no leaf
    of the mission's tree is one: it is usually a typo)."""
    from m4bt.tree.substitution import load_substitution_rules, substitution

    try:
        rules = load_substitution_rules(rules_file)
    except TreeLoadError as error:
        return None, error.errors
    override, used = substitution(rules)
    validate_file(
        mission.tree_file,
        parameters=mission.parameters,
        supplied_keys=[GOALS_KEY],
        trees_root=mission.trees_root,
        leaf_override=override,
    )
    unused = sorted(set(rules) - used)
    where = Location(display_path(rules_file))
    return override, [
        TreeError.at(where, f"substitution pattern {pattern!r} matches no leaf") for pattern in unused
    ]


def cli_main(argv: Sequence[str]) -> int:
    """``m4bt run [MISSION]``: run a mission on its backend, write its run folder, print its summary."""
    parser = argparse.ArgumentParser(
        prog="m4bt run",
        description=(
            "Run a mission file (missions/*.yaml) on its backend. A live progress line shows the run; "
            "the run folder gets summary.json, events.jsonl and report.png; one summary line is printed "
            "(the whole summary as JSON with --json)."
        ),
        epilog=(
            "exit status: 0 succeeded, 1 failed or canceled (the reason is printed), 2 bad input (a "
            "mission, tree, world, config value or weights file), 3 internal error or backend not "
            "available, 130 interrupted. Ctrl-C cancels the mission (the tree is halted, the robot "
            "stopped) and the run folder is still written; a second Ctrl-C writes summary.json only."
        ),
    )
    parser.add_argument(
        "mission",
        type=Path,
        nargs="?",
        default=DEFAULT_MISSION_FILE,
        help=f"mission file (default: {DEFAULT_MISSION_FILE})",
    )
    parser.add_argument(
        "--output",
        "--out",
        dest="output",
        type=Path,
        default=None,
        help="run folder (default: a new folder runs/<mission name>-NNN)",
    )
    parser.add_argument(
        "--show-tree", action="store_true", help="print a unicode snapshot of the tree each tick"
    )
    parser.add_argument("--quiet", action="store_true", help="no live progress line")
    parser.add_argument(
        "--json", action="store_true", help="print the whole summary as JSON instead of one line"
    )
    parser.add_argument(
        "--trees-root",
        type=Path,
        help="folder that the tree's includes may not leave (default: the mission's trees_root, "
        "else the tree file's folder)",
    )
    parser.add_argument(
        "--substitute",
        type=Path,
        metavar="FILE",
        help="replace leaves by scripted ones, as a YAML or JSON rules file says (docs/testing.md)",
    )
    parser.add_argument(
        "--monitor",
        nargs="?",
        type=int,
        const=-1,
        default=None,
        metavar="PORT",
        help="serve the Groot2 live monitor on PORT (default 1667) and PORT+1 (docs/observability.md)",
    )
    parser.add_argument(
        "--live",
        nargs="?",
        type=int,
        const=-1,
        default=None,
        metavar="PORT",
        help="serve the run to Foxglove over WebSocket on PORT (default 8765)",
    )
    parser.add_argument(
        "--no-logs", action="store_true", help="write no tree.btlog and run.mcap (events.jsonl only)"
    )
    args = parser.parse_args(list(argv))
    not_a_mission = mission_path_problem(args.mission)
    if not_a_mission:
        print(f"m4bt run: {not_a_mission}", file=sys.stderr)
        return EXIT_BAD_MISSION
    try:
        mission = load_mission(args.mission, trees_root=args.trees_root)
    except TreeLoadError as error:
        for problem in error.errors:
            print(problem, file=sys.stderr)
        return EXIT_BAD_MISSION
    problems = validate_tree(mission)
    leaf_override: LeafOverride | None = None
    if args.substitute is not None and not problems:
        leaf_override, problems = _substitution_override(args.substitute, mission)
    if problems:
        for problem in problems:
            print(problem, file=sys.stderr)
        return EXIT_BAD_MISSION
    try:
        factory = resolve_backend(mission.backend)
    except BackendUnavailableError as error:
        print(f"m4bt run: {error}. The mission and its tree are valid; nothing was run.", file=sys.stderr)
        return EXIT_NO_BACKEND
    try:
        backend = factory(mission)
    except TreeLoadError as error:
        for problem in error.errors:
            print(problem, file=sys.stderr)
        return EXIT_BAD_MISSION
    except bad_input_errors() as error:  # a bad weights file or configuration value: no traceback
        print(f"m4bt run: {error}", file=sys.stderr)
        return EXIT_BAD_MISSION
    from m4bt import report
    from m4bt.observe import session

    try:
        watch = session.open_watchers(mission, backend.clock, monitor_port=args.monitor, live_port=args.live)
    except session.PortInUseError as error:
        backend.close()
        print(f"m4bt run: {error}", file=sys.stderr)
        return EXIT_BAD_MISSION
    out = args.output if args.output is not None else report.new_run_folder(Path("runs"), mission.file.stem)
    events = EventLog.to_file(backend.clock, out / report.EVENTS_FILE)
    logs = session.open_logs(None if args.no_logs else out, mission, backend.services, backend.clock, watch)
    observers = [*(logs.observers if logs is not None else []), *watch.observers]
    progress = (
        None
        if args.quiet or args.show_tree
        else report.ProgressLine.for_backend(sys.stderr, backend, mission.config, len(mission.goals))
    )
    interrupts = RunInterrupts(sys.stderr)
    try:
        result = run_mission(
            mission,
            backend,
            events=events,
            show_tree=print if args.show_tree else None,
            on_tick=progress.update if progress is not None else None,
            install_sigint=True,
            on_sigint=interrupts.during_run,
            leaf_override=leaf_override,
            observers=observers,
            tap_services=logs.tap if logs is not None else None,
        )
    finally:
        events.close()
        watch.close()
        if progress is not None:
            progress.finish()
    previous_handler = signal.signal(signal.SIGINT, interrupts.during_report)
    try:
        record = backend.run_record() if isinstance(backend, report.RecordingBackend) else None
        if logs is not None:
            logs.close(record)
        summary = report.write_run_folder(
            out,
            mission.file,
            result,
            events.events,
            record,
            mission.config.report,
            after_summary=interrupts.after_summary,
        )
    except KeyboardInterrupt:
        print(f"m4bt run: interrupted: wrote {out / report.SUMMARY_FILE}, not the report", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        signal.signal(signal.SIGINT, previous_handler)
        backend.close()
    if args.json:
        print(json.dumps(summary | {"folder": str(out)}, indent=2))
    else:
        print(report.summary_line(summary, out))
    if result.outcome == MissionOutcome.SUCCEEDED:
        return EXIT_SUCCEEDED
    print(f"m4bt run: mission {result.outcome.value}: {result.reason.value} (see {out})", file=sys.stderr)
    return EXIT_MISSION_DID_NOT_SUCCEED
