"""The BehaviorTree.CPP and Nav2 control nodes that py_trees lacks, on the injected clock.

Scripts (:mod:`m4bt.tree.script`) run on the blackboard's storage of absolute keys. Every node
here is non-blocking: waiting is RUNNING until the clock says the time has come.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import py_trees
from py_trees.behaviour import Behaviour
from py_trees.common import Status

from m4bt.clock import Clock
from m4bt.tree.decorators import PERIOD_TOLERANCE_S
from m4bt.tree.script import CompiledScript, ScriptRuntimeError


def storage() -> dict[str, Any]:
    """The blackboard's storage: absolute key -> value (what scripts read and write)."""
    return py_trees.blackboard.Blackboard.storage


# --------------------------------------------------------------------------- leaves


class ScriptNode(Behaviour):
    """Run a script; SUCCESS, or FAILURE (with the fault as feedback) when it fails while running."""

    def __init__(self, name: str, code: CompiledScript) -> None:
        super().__init__(name)
        self.code = code

    def update(self) -> Status:
        try:
            self.code.evaluate(storage())
        except ScriptRuntimeError as error:
            self.feedback_message = str(error)
            return Status.FAILURE
        self.feedback_message = ""
        return Status.SUCCESS


class ScriptCondition(Behaviour):
    """SUCCESS when the condition script is true, else FAILURE (also when it cannot be evaluated)."""

    def __init__(self, name: str, code: CompiledScript) -> None:
        super().__init__(name)
        self.code = code

    def update(self) -> Status:
        try:
            holds = self.code.truth(storage())
        except ScriptRuntimeError as error:
            self.feedback_message = str(error)
            return Status.FAILURE
        self.feedback_message = ""
        return Status.SUCCESS if holds else Status.FAILURE


class SetBlackboard(Behaviour):
    """Write ``value`` (a literal, or the value of ``copy_from``) to ``key``; SUCCESS."""

    def __init__(self, name: str, key: str, value: Any, copy_from: str | None) -> None:
        super().__init__(name)
        self.key = key
        self.value = value
        self.copy_from = copy_from

    def update(self) -> Status:
        values = storage()
        if self.copy_from is not None:
            if self.copy_from not in values:
                self.feedback_message = f"key '{self.copy_from}' is not set"
                return Status.FAILURE
            values[self.key] = values[self.copy_from]
        else:
            values[self.key] = self.value
        return Status.SUCCESS


class Wait(Behaviour):
    """RUNNING for ``seconds`` of clock time after it starts, then SUCCESS (BT.CPP's Sleep, Nav2's Wait)."""

    def __init__(self, name: str, seconds: float, clock: Clock) -> None:
        super().__init__(name)
        self.seconds = seconds
        self.clock = clock
        self.until_s = 0.0

    def initialise(self) -> None:
        self.until_s = self.clock.now() + self.seconds

    def update(self) -> Status:
        return Status.SUCCESS if self.clock.now() >= self.until_s - PERIOD_TOLERANCE_S else Status.RUNNING


# --------------------------------------------------------------------------- decorators


class Delay(py_trees.decorators.Decorator):
    """RUNNING for ``seconds`` after it starts, then tick the child and return its status."""

    def __init__(self, name: str, child: Behaviour, seconds: float, clock: Clock) -> None:
        super().__init__(name=name, child=child)
        self.seconds = seconds
        self.clock = clock
        self.until_s = 0.0

    def tick(self) -> Iterator[Behaviour]:
        if self.status != Status.RUNNING:  # a fresh start: the delay begins now
            self.until_s = self.clock.now() + self.seconds
        if self.clock.now() >= self.until_s - PERIOD_TOLERANCE_S:
            yield from super().tick()
        else:
            yield from Behaviour.tick(self)

    def update(self) -> Status:
        if self.clock.now() < self.until_s - PERIOD_TOLERANCE_S:
            return Status.RUNNING
        return self.decorated.status


def _position(value: Any) -> tuple[float, float] | None:
    """(x, y) in metres of an Odometry (``.pose``), a Pose2D (``.x``, ``.y``) or an (x, y) pair."""
    pose = getattr(value, "pose", value)
    if hasattr(pose, "x") and hasattr(pose, "y"):
        return float(pose.x), float(pose.y)
    if isinstance(value, tuple | list) and len(value) >= 2:
        return float(value[0]), float(value[1])
    return None


class DistanceController(py_trees.decorators.Decorator):
    """Nav2's DistanceController: tick the child on a fresh start, every tick while it is RUNNING,
    and again once the robot is ``distance_m`` from where the child last succeeded; between
    those ticks return the child's last status. No pose on the blackboard: FAILURE."""

    def __init__(self, name: str, child: Behaviour, distance_m: float, pose_key: str) -> None:
        super().__init__(name=name, child=child)
        self.distance_m = distance_m
        self.pose_key = pose_key
        self.anchor: tuple[float, float] | None = None
        self.ticked = False

    def tick(self) -> Iterator[Behaviour]:
        here = _position(storage().get(self.pose_key))
        if here is None:
            self.feedback_message = f"no pose at '{self.pose_key}'"
            self.ticked = False
            yield from Behaviour.tick(self)
            return
        fresh = self.anchor is None
        anchor = self.anchor if self.anchor is not None else here
        self.anchor = anchor
        moved = math.hypot(here[0] - anchor[0], here[1] - anchor[1]) >= self.distance_m - PERIOD_TOLERANCE_S
        self.ticked = fresh or moved or self.decorated.status == Status.RUNNING
        if self.ticked:
            yield from super().tick()
            if self.decorated.status == Status.SUCCESS:
                self.anchor = here
        else:
            yield from Behaviour.tick(self)

    def update(self) -> Status:
        if not self.ticked and self.feedback_message.startswith("no pose"):
            return Status.FAILURE
        return self.decorated.status

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID:  # halted: the next tick is a fresh start
            self.anchor = None


class Precondition(py_trees.decorators.Decorator):
    """Tick the child while the condition holds (checked when the child is not RUNNING); otherwise
    return ``otherwise`` without ticking it (BT.CPP's Precondition)."""

    def __init__(self, name: str, child: Behaviour, condition: CompiledScript, otherwise: Status) -> None:
        super().__init__(name=name, child=child)
        self.condition = condition
        self.otherwise = otherwise
        self.passed = True

    def tick(self) -> Iterator[Behaviour]:
        if self.decorated.status != Status.RUNNING:
            try:
                self.passed = self.condition.truth(storage())
            except ScriptRuntimeError as error:
                self.feedback_message = str(error)
                self.passed = False
        if self.passed:
            yield from super().tick()
        else:
            yield from Behaviour.tick(self)

    def update(self) -> Status:
        return self.decorated.status if self.passed else self.otherwise


# --------------------------------------------------------------------------- composites


class Fallback(py_trees.composites.Selector):
    """BehaviorTree.CPP's Fallback (``memory``) or ReactiveFallback: py_trees' selector, except
    that a skipped child (:func:`is_skipped`) is passed over like a failed one instead of ending
    the fallback with SUCCESS. When every child was skipped the fallback is skipped too; when
    some failed and the rest were skipped it fails."""

    def __init__(self, name: str, memory: bool, children: Sequence[Behaviour]) -> None:
        super().__init__(name, memory=memory, children=list(children))
        report_skips(self)
        self.child_failed = False
        """Whether a child failed in this run (else every child passed over was skipped)."""

    def tick(self) -> Iterator[Behaviour]:
        if self.status != Status.RUNNING:
            self.current_child = self.children[0] if self.children else None
            self.initialise()
        if not self.children:
            self.stop(Status.FAILURE)
            yield self
            return
        start = 0
        if self.memory and self.status == Status.RUNNING and self.current_child is not None:
            start = self.children.index(self.current_child)
        else:
            self.child_failed = False
        for earlier in self.children[:start]:  # with memory they are done with: shown idle
            if earlier.status != Status.INVALID:
                earlier.stop(Status.INVALID)
        previous = self.current_child
        for index in range(start, len(self.children)):
            child = self.children[index]
            yield from child.tick()
            if child.status == Status.FAILURE or is_skipped(child):
                self.child_failed = self.child_failed or child.status == Status.FAILURE
                continue
            self.current_child = child
            if child is not previous:  # another child took over: halt those of lower priority
                for lower in self.children[index + 1 :]:
                    if lower.status != Status.INVALID:
                        lower.stop(Status.INVALID)
            if child.status == Status.SUCCESS:
                self.stop(Status.SUCCESS)
            else:
                self.status = child.status
            yield self
            return
        self.current_child = self.children[-1]
        self.stop(Status.FAILURE if self.child_failed else Status.SUCCESS)  # SUCCESS: all skipped
        yield self


class _Control(py_trees.composites.Composite):
    """A composite whose ``tick`` ticks chosen children; ``halt_child`` stops one if it runs."""

    def __init__(self, name: str, children: Sequence[Behaviour]) -> None:
        super().__init__(name=name, children=list(children))

    def halt_child(self, child: Behaviour) -> None:
        if child.status != Status.INVALID:
            child.stop(Status.INVALID)

    def halt_others(self, keep: Behaviour | None) -> None:
        for child in self.children:
            if child is not keep:
                self.halt_child(child)

    def finish(self, status: Status) -> Iterator[Behaviour]:
        """End this tick with ``status`` (children that still run are halted)."""
        if status != Status.RUNNING:
            self.halt_others(None)
        self.status = status
        if status != Status.RUNNING:
            self.stop(status)
        yield self

    def run(self, child: Behaviour) -> Iterator[Behaviour]:
        self.current_child = child
        yield from child.tick()

    def update(self) -> Status:  # the composites set their status in tick()
        return self.status


class IfThenElse(_Control):
    """Tick the condition (first child); on SUCCESS run the second child, on FAILURE the third (or
    fail). The branch, once chosen, runs to completion without the condition being ticked again."""

    def __init__(self, name: str, children: Sequence[Behaviour]) -> None:
        super().__init__(name, children)
        self.branch: Behaviour | None = None

    def initialise(self) -> None:
        self.branch = None

    def tick(self) -> Iterator[Behaviour]:
        if self.status != Status.RUNNING:
            self.initialise()
        if self.branch is None:
            condition = self.children[0]
            yield from self.run(condition)
            if condition.status == Status.RUNNING:
                yield from self.finish(Status.RUNNING)
                return
            if condition.status == Status.SUCCESS:
                self.branch = self.children[1]
            elif len(self.children) == 3:
                self.branch = self.children[2]
            else:
                yield from self.finish(Status.FAILURE)
                return
        yield from self.run(self.branch)
        yield from self.finish(self.branch.status)


class WhileDoElse(_Control):
    """Reactive if-then-else: the condition is ticked every tick; when its result changes, the
    branch that was running is halted."""

    def tick(self) -> Iterator[Behaviour]:
        condition = self.children[0]
        yield from self.run(condition)
        if condition.status == Status.RUNNING:
            self.halt_others(condition)
            yield from self.finish(Status.RUNNING)
            return
        if condition.status == Status.SUCCESS:
            branch: Behaviour | None = self.children[1]
        else:
            branch = self.children[2] if len(self.children) == 3 else None
        self.halt_others(condition if branch is None else branch)
        if branch is None:
            yield from self.finish(Status.FAILURE)
            return
        # the condition stays with its result; only the branch runs on
        yield from self.run(branch)
        yield from self.finish(branch.status)


def _matches(value: Any, case: Any) -> bool:
    if isinstance(value, enum.Enum):
        return value == case or value.name == case or value.value == case
    if isinstance(case, enum.Enum):
        return case == value or case.name == value or case.value == value
    return bool(value == case) or (isinstance(case, str) and str(value) == case)


class Switch(_Control):
    """Tick the child whose case equals the value (the last child is the default); reactive: when
    the value moves to another case, the child that was running is halted."""

    def __init__(
        self, name: str, children: Sequence[Behaviour], value: CompiledScript, cases: list[Any]
    ) -> None:
        super().__init__(name, children)
        self.value = value
        self.cases = cases

    def tick(self) -> Iterator[Behaviour]:
        try:
            current = self.value.evaluate(storage())
        except ScriptRuntimeError as error:
            self.feedback_message = str(error)
            yield from self.finish(Status.FAILURE)
            return
        index = next((i for i, case in enumerate(self.cases) if _matches(current, case)), len(self.cases))
        chosen = self.children[index]
        self.halt_others(chosen)
        yield from self.run(chosen)
        yield from self.finish(chosen.status)


class TryCatch(_Control):
    """Run the children but the last as a sequence; when one fails, run the last (the catch) to
    completion and then fail. Succeeds when the try children all succeed."""

    def __init__(self, name: str, children: Sequence[Behaviour]) -> None:
        super().__init__(name, children)
        self.index = 0
        self.catching = False

    def initialise(self) -> None:
        self.index = 0
        self.catching = False

    def tick(self) -> Iterator[Behaviour]:
        if self.status != Status.RUNNING:
            self.initialise()
        tries = self.children[:-1]
        while not self.catching and self.index < len(tries):
            child = tries[self.index]
            yield from self.run(child)
            if child.status == Status.RUNNING:
                yield from self.finish(Status.RUNNING)
                return
            if child.status == Status.FAILURE:
                self.catching = True
                break
            self.index += 1
        if not self.catching:
            yield from self.finish(Status.SUCCESS)
            return
        catch = self.children[-1]
        yield from self.run(catch)
        yield from self.finish(Status.RUNNING if catch.status == Status.RUNNING else Status.FAILURE)


class PipelineSequence(_Control):
    """Nav2's PipelineSequence: every tick, tick the children from the first up to the furthest
    reached, so that earlier stages keep running while later ones work. Fails at a failure;
    succeeds when the last child succeeds."""

    def __init__(self, name: str, children: Sequence[Behaviour]) -> None:
        super().__init__(name, children)
        self.reached = 0

    def initialise(self) -> None:
        self.reached = 0

    def tick(self) -> Iterator[Behaviour]:
        if self.status != Status.RUNNING:
            self.initialise()
        for index, child in enumerate(self.children):
            yield from self.run(child)
            if child.status == Status.FAILURE:
                self.reached = 0
                yield from self.finish(Status.FAILURE)
                return
            if child.status == Status.RUNNING and index >= self.reached:
                self.reached = index
                yield from self.finish(Status.RUNNING)
                return
        self.reached = 0
        yield from self.finish(Status.SUCCESS)


class RecoveryNode(_Control):
    """Nav2's RecoveryNode: tick the first child; when it fails, tick the second (the recovery) and,
    if that succeeds, the first again, up to ``retries`` recoveries. Fails when the recovery fails
    or the retries are used up."""

    def __init__(self, name: str, children: Sequence[Behaviour], retries: int) -> None:
        super().__init__(name, children)
        self.retries = retries
        self.recoveries = 0
        self.recovering = False

    def initialise(self) -> None:
        self.recoveries = 0
        self.recovering = False

    def tick(self) -> Iterator[Behaviour]:
        if self.status != Status.RUNNING:
            self.initialise()
        main, recovery = self.children
        if not self.recovering:
            yield from self.run(main)
            if main.status != Status.FAILURE:
                yield from self.finish(main.status)
                return
            if self.recoveries >= self.retries:
                yield from self.finish(Status.FAILURE)
                return
            self.halt_child(main)
            self.recovering = True
        yield from self.run(recovery)
        if recovery.status == Status.RUNNING:
            yield from self.finish(Status.RUNNING)
            return
        if recovery.status == Status.FAILURE:
            yield from self.finish(Status.FAILURE)
            return
        self.halt_child(recovery)
        self.recoveries += 1
        self.recovering = False
        yield from self.finish(Status.RUNNING)


class RoundRobin(_Control):
    """Nav2's RoundRobin: tick the children in turn, starting after the last one that succeeded;
    SUCCESS at the first success, FAILURE when every child has failed in one round."""

    def __init__(self, name: str, children: Sequence[Behaviour]) -> None:
        super().__init__(name, children)
        self.next_index = 0
        self.failures = 0

    def tick(self) -> Iterator[Behaviour]:
        if self.status != Status.RUNNING:
            self.failures = 0
        while self.failures < len(self.children):
            child = self.children[self.next_index]
            yield from self.run(child)
            if child.status == Status.RUNNING:
                yield from self.finish(Status.RUNNING)
                return
            self.next_index = (self.next_index + 1) % len(self.children)
            if child.status == Status.SUCCESS:
                self.failures = 0
                yield from self.finish(Status.SUCCESS)
                return
            self.failures += 1
        self.failures = 0
        yield from self.finish(Status.FAILURE)


ControlBuilder = Callable[[str, list[Behaviour], dict[str, Any], Clock], Behaviour]


# --------------------------------------------------------------------------- pre- and post-conditions

_BEFORE_START = (("_failureIf", Status.FAILURE), ("_successIf", Status.SUCCESS), ("_skipIf", Status.SUCCESS))
_SKIPPED_ATTRIBUTE = "m4bt_skipped"
_PASSES_SKIPS_ATTRIBUTE = "m4bt_passes_skips"


def is_skipped(node: Behaviour) -> bool:
    """True when ``node`` last ended SKIPPED (BT.CPP's fifth status): its status is SUCCESS, as
    py_trees has no SKIPPED, and ``_skipIf`` or ``_while`` skipped it, or it passes skips up
    (:func:`report_skips`) and every child of it was skipped."""
    if node.status is not Status.SUCCESS:
        return False
    if getattr(node, _SKIPPED_ATTRIBUTE, False):
        return True
    return (
        getattr(node, _PASSES_SKIPS_ATTRIBUTE, False)
        and bool(node.children)
        and all(is_skipped(child) for child in node.children)
    )


def status_name(node: Behaviour) -> str:
    """``node``'s status as the event log, the Groot2 monitor and ``tree.btlog`` name it: py_trees'
    name (INVALID, RUNNING, SUCCESS, FAILURE), or SKIPPED for a skipped node."""
    status = node.status  # compared by identity: an Enum's name and hash are slow in a tick
    if status is Status.SUCCESS:
        return "SKIPPED" if is_skipped(node) else "SUCCESS"
    if status is Status.RUNNING:
        return "RUNNING"
    return "FAILURE" if status is Status.FAILURE else "INVALID"


def _set_skipped(node: Behaviour, skipped: bool) -> None:
    setattr(node, _SKIPPED_ATTRIBUTE, skipped)


def report_skips(node: Behaviour) -> None:
    """Give a composite or decorator BT.CPP's rule for SKIPPED children: when every child of
    ``node`` was skipped, ``node`` is skipped too (:func:`is_skipped` finds it from the
    children's statuses, so ticks cost nothing more). A decorator then passes its skipped child
    on instead of mapping its status: an inverter over a skipped child is skipped, not FAILURE.
    :class:`Fallback` passes over skipped children itself."""
    setattr(node, _PASSES_SKIPS_ATTRIBUTE, True)
    decorated = getattr(node, "decorated", None)
    if isinstance(node, py_trees.decorators.Decorator) and decorated is not None:
        original_update = node.update

        def update() -> Status:
            return Status.SUCCESS if is_skipped(decorated) else original_update()

        setattr(node, "update", update)  # noqa: B010  (an instance attribute shadows the method)


def attach_conditions(node: Behaviour, scripts: dict[str, CompiledScript]) -> None:
    """Give ``node`` BT.CPP v4's pre- and post-conditions (keys of ``grammar.CONDITION_KEYS``).

    Before the node starts (when it is not RUNNING) ``_failureIf``, ``_successIf`` and
    ``_skipIf`` are checked in that order: the first that holds sets the node's status without
    ticking it (a skipped node's status is SUCCESS, py_trees having no SKIPPED, and
    :func:`is_skipped` tells it from a success: a :class:`Fallback` passes over it). ``_while`` is
    checked every tick: when false, a RUNNING node is halted and the node is skipped. When the
    node finishes with SUCCESS, ``_onSuccess`` then ``_post`` run; with FAILURE, ``_onFailure``
    then ``_post``; a halt while RUNNING runs ``_onHalted``. A condition that cannot be
    evaluated fails the node, with the fault as its feedback message.

    The pre-conditions wrap ``tick`` without a generator of their own, and the post-conditions
    run from ``stop`` (py_trees stops a node when it finishes), so that a tree with a condition
    on every node ticks nearly as fast as one without.
    """
    original_tick = node.tick
    original_stop = node.stop
    while_script = scripts.get("_while")
    before_start = [
        (scripts[key], status, key == "_skipIf") for key, status in _BEFORE_START if key in scripts
    ]
    """(condition, the status it sets, whether that is a skip), in the order they are checked."""
    after = {
        Status.SUCCESS: [scripts[key] for key in ("_onSuccess", "_post") if key in scripts],
        Status.FAILURE: [scripts[key] for key in ("_onFailure", "_post") if key in scripts],
    }
    on_halted = scripts.get("_onHalted")

    def settle(status: Status, message: str, skipped: bool = False) -> Iterator[Behaviour]:
        node.status = status
        node.feedback_message = message
        _set_skipped(node, skipped)
        return iter((node,))

    def tick() -> Iterator[Behaviour]:
        values = storage()
        try:
            if while_script is not None and not while_script.truth(values):
                if node.status == Status.RUNNING:
                    node.stop(Status.INVALID)
                return settle(Status.SUCCESS, "skipped: _while is false", skipped=True)
            if node.status != Status.RUNNING:
                for condition, status, skips in before_start:
                    if condition.truth(values):
                        return settle(status, f"{condition.source!r} holds", skipped=skips)
        except ScriptRuntimeError as error:
            if node.status == Status.RUNNING:
                node.stop(Status.INVALID)
            return settle(Status.FAILURE, str(error))
        _set_skipped(node, False)
        return original_tick()

    def stop(new_status: Status = Status.INVALID) -> None:
        was_running = node.status == Status.RUNNING
        original_stop(new_status)
        post = after.get(new_status, [])
        if new_status == Status.INVALID and was_running and on_halted is not None:
            post = [on_halted]
        try:
            for script in post:
                script.evaluate(storage())
        except ScriptRuntimeError as error:
            node.feedback_message = str(error)

    setattr(node, "tick", tick)  # noqa: B010  (an instance attribute shadows the method)
    setattr(node, "stop", stop)  # noqa: B010
