"""The runner: a mission's tree ticked at its rate until it ends, with the outcome and its reason.

:class:`TreeRunner` ticks a tree once and records what happened in the run's
:class:`~m4bt.executive.events.EventLog`. The :class:`Executive` ticks it at
``executive.tick_rate_hz`` on an injectable clock and stops on a terminal status, on the
mission time limit, or on :meth:`Executive.cancel` (SIGINT in ``m4bt run``). Stopping halts
the tree, so every running leaf's ``terminate()`` runs and the robot is stopped.
:func:`run_mission` builds a mission's tree on a backend and runs it.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import signal
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import FrameType
from typing import Any, Protocol

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from m4bt.behaviours.services import LeafContext, Services
from m4bt.clock import Clock
from m4bt.config import M4Config
from m4bt.executive.backends import Backend
from m4bt.executive.events import EventLog, to_json
from m4bt.executive.mission import Mission, build_tree
from m4bt.tree import LeafOverride
from m4bt.tree.controls import status_name
from m4bt.types import ZERO_TWIST, ReasonCode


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
        self._last_status = {id(node): (node.status, status_name(node)) for node in self._nodes}
        """Each node's last recorded status and its name (:func:`~m4bt.tree.controls.status_name`:
        SKIPPED is a SUCCESS by status)."""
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
            name = self._record_transition(node)
            stats.statuses[name] = stats.statuses.get(name, 0) + 1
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

    def _record_transition(self, node: Behaviour) -> str:
        """Record ``node``'s change of status, if it changed; returns its status name."""
        status = node.status
        old_status, old = self._last_status[id(node)]
        if status is old_status and status is not Status.SUCCESS:
            return old  # unchanged (only a SUCCESS can turn into a SKIPPED and back)
        new = status_name(node)
        self._last_status[id(node)] = (status, new)
        if new == old:
            return new
        reason = getattr(node, "reason", ReasonCode.NONE)
        self.events.record(
            "status",
            node=self.paths[id(node)],
            old=old,
            new=new,
            reason=reason.value if isinstance(reason, ReasonCode) else str(reason),
        )
        return new

    def _record_halted(self) -> None:
        """Record the nodes whose status changed without their being ticked (halted ones): a
        skip only changes in a tick, so comparing the status alone is enough here."""
        for node in self._nodes:
            if node.status is not self._last_status[id(node)][0]:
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
