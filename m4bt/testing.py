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
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Access, Status

from m4bt.behaviours.services import LeafContext, Services
from m4bt.clock import ManualClock
from m4bt.config import M4Config
from m4bt.executive import Event, EventLog, Executive, NodeStats, TreeRunner
from m4bt.tree import DEFAULT_REGISTRY, LeafOverride, LeafRequest, LoadedTree, Registry, load_tree
from m4bt.types import ReasonCode

SUCCESS = Status.SUCCESS
FAILURE = Status.FAILURE
RUNNING = Status.RUNNING
INVALID = Status.INVALID

StatusLike = Status | str


def as_status(value: StatusLike) -> Status:
    """``Status`` from a Status or its name ("success", "FAILURE", ...)."""
    if isinstance(value, Status):
        return value
    try:
        return Status[str(value).upper()]
    except KeyError:
        raise ValueError(f"not a status: {value!r} (expected SUCCESS, FAILURE or RUNNING)") from None


# --------------------------------------------------------------------------- scripted leaves


@dataclass(frozen=True)
class Step:
    """One scripted tick (or ``times`` ticks): a status, blackboard writes and a reason code.

    ``writes`` maps a port name of the replaced leaf, or an absolute key ("/goal"), to the value
    written on that tick.
    """

    status: Status
    writes: Mapping[str, Any] = field(default_factory=dict)
    reason: ReasonCode = ReasonCode.NONE
    times: int = 1


def step(
    status: StatusLike,
    *,
    writes: Mapping[str, Any] | None = None,
    reason: ReasonCode = ReasonCode.NONE,
    times: int = 1,
) -> Step:
    """A :class:`Step`; ``times`` repeats it on that many ticks."""
    if times < 1:
        raise ValueError(f"step times must be >= 1, got {times}")
    return Step(as_status(status), dict(writes or {}), reason, times)


class Script:
    """A scripted status sequence; calling it with a LeafRequest builds a fresh :class:`ScriptedLeaf`.

    The leaf plays one step per tick of its own. After the last step it repeats ``then``
    (a status or step) forever, or the last step if ``then`` is None.
    """

    def __init__(self, *steps: StatusLike | Step, then: StatusLike | Step | None = None) -> None:
        if not steps:
            raise ValueError("a script needs at least one step")
        self.steps: list[Step] = []
        for item in steps:
            one = item if isinstance(item, Step) else step(item)
            self.steps.extend([one] * one.times)
        if then is None:
            self.then = self.steps[-1]
        else:
            self.then = then if isinstance(then, Step) else step(then)

    def at(self, index: int) -> Step:
        """The step played on the leaf's ``index``-th tick (0-based)."""
        return self.steps[index] if index < len(self.steps) else self.then

    def leaf(self, name: str, ports: Mapping[str, str] | None = None) -> ScriptedLeaf:
        """A leaf playing this script, for trees built by hand."""
        return ScriptedLeaf(name, self, dict(ports or {}))

    def __call__(self, request: LeafRequest) -> ScriptedLeaf:
        return self.leaf(request.node_name, request.ports)


def script(*steps: StatusLike | Step, then: StatusLike | Step | None = None) -> Script:
    """A :class:`Script`: ``script(RUNNING, SUCCESS)``, ``script(step(FAILURE, times=3), then=SUCCESS)``."""
    return Script(*steps, then=then)


class ScriptedLeaf(Behaviour):
    """A leaf that plays a :class:`Script` and records how it was driven.

    ``ticks`` counts its ticks, ``initialised`` its starts, and ``terminated`` lists the
    status of every ``terminate()`` call (INVALID when it was halted).
    """

    def __init__(self, name: str, plan: Script, ports: dict[str, str]) -> None:
        super().__init__(name)
        self.script = plan
        self.ports = ports
        self.reason = ReasonCode.NONE
        self.ticks = 0
        self.initialised = 0
        self.terminated: list[Status] = []
        self._blackboard = self.attach_blackboard_client(name=name)
        for written in [*plan.steps, plan.then]:
            for target in written.writes:
                self._blackboard.register_key(key=self._key(target), access=Access.WRITE)

    def _key(self, target: str) -> str:
        if target.startswith("/"):
            return target
        if target not in self.ports:
            raise KeyError(
                f"scripted leaf '{self.name}' writes '{target}', which is neither one of its ports "
                f"({', '.join(self.ports) or 'none'}) nor an absolute key"
            )
        return self.ports[target]

    def initialise(self) -> None:
        self.initialised += 1
        self.reason = ReasonCode.NONE

    def update(self) -> Status:
        current = self.script.at(self.ticks)
        self.ticks += 1
        for target, value in current.writes.items():
            self._blackboard.set(self._key(target), value)
        self.reason = current.reason
        return current.status

    def terminate(self, new_status: Status) -> None:
        self.terminated.append(new_status)


def substitution(patterns: Mapping[str, LeafOverride]) -> tuple[LeafOverride, set[str]]:
    """A ``leaf_override`` for the loader that applies ``patterns``, and the set of patterns used."""
    used: set[str] = set()

    def override(request: LeafRequest) -> Behaviour | None:
        for pattern, make in patterns.items():
            names = (request.node_name, request.node_path, request.spec.name)
            if any(fnmatch.fnmatchcase(name, pattern) for name in names):
                used.add(pattern)
                return make(request)
        return None

    return override, used


class InlineExecutor(Executor):
    """Runs each submitted job at once, on the calling thread: workers finish within the tick.

    Gives a leaf's worker a deterministic outcome on the next poll, for unit tests.
    """

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        future: Future[Any] = Future()
        future.set_running_or_notify_cancel()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as error:
            future.set_exception(error)
        return future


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
      ``"*/AerialNeeded/Spin"``). STATUS is SUCCESS, FAILURE, RUNNING, INVALID or ``*``.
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
    substitute: Mapping[str, LeafOverride] | None = None,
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
    substitution pattern that matches no leaf is an error (it is usually a typo).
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
        inputs=inputs,
        period_s=period_s,
        loaded=loaded,
        events=events,
        services=services,
    )
