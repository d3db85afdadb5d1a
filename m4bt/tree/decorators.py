"""Control nodes that py_trees lacks or that must read the injected clock.

py_trees' own ``Timeout`` reads ``time.monotonic``; the ones here read a
:class:`~m4bt.clock.Clock`, so a tree behaves the same on the robot, in a faster than real
time simulation and tick by tick in tests.
"""

from __future__ import annotations

from collections.abc import Iterator

import py_trees
from py_trees.common import Status

from m4bt.clock import Clock
from m4bt.types import ReasonCode

PERIOD_TOLERANCE_S = 1e-6
"""Slack on the rate limiter's period and the timeout's deadline, so that clock steps that add
up to it in floating point (ten steps of 0.1 s are 0.9999999999999999 s) still count as a full
period."""


class ClockTimeout(py_trees.decorators.Decorator):
    """Fail, and halt the child, once the child has been RUNNING for ``seconds`` (clock time).

    The deadline starts when the decorator starts (its first tick after it was not RUNNING).
    On the first tick at or after the deadline (less :data:`PERIOD_TOLERANCE_S`) the child is
    halted without another tick, and ``reason`` is :attr:`ReasonCode.TIMEOUT`.
    """

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, seconds: float, clock: Clock) -> None:
        super().__init__(name=name, child=child)
        self.seconds = seconds
        self.clock = clock
        self.deadline_s = 0.0
        self.reason = ReasonCode.NONE

    def initialise(self) -> None:
        self.deadline_s = self.clock.now() + self.seconds
        self.reason = ReasonCode.NONE

    def _expired(self) -> bool:
        return self.clock.now() >= self.deadline_s - PERIOD_TOLERANCE_S

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:
        if self.status == Status.RUNNING and self._expired():
            # Behaviour.tick: update() -> FAILURE, then stop() halts the running child.
            yield from py_trees.behaviour.Behaviour.tick(self)
        else:
            yield from super().tick()

    def update(self) -> Status:
        if self.decorated.status == Status.RUNNING and self._expired():
            self.feedback_message = f"timed out after {self.seconds:g} s"
            self.reason = ReasonCode.TIMEOUT
            return Status.FAILURE
        self.feedback_message = ""
        return self.decorated.status


class RateLimiter(py_trees.decorators.Decorator):
    """Tick the child at most ``hz`` times a second (clock time), like Nav2's RateController.

    The child is ticked on the first tick, on every tick while it is RUNNING, and again
    once ``1 / hz`` seconds have passed since it last started. Between those ticks the
    decorator returns the child's last finished status (``between="last_status"``, useful
    in a reactive sequence: a path planned at 5 Hz stays valid between replans) or RUNNING
    (``between="running"``, Nav2's behaviour). Halting the decorator resets it, so the
    child is ticked on the next tick whatever it returned last (Nav2 ticks its child on
    re-entry too): a halted patrol leg never reuses the previous leg's result.
    """

    def __init__(
        self,
        name: str,
        child: py_trees.behaviour.Behaviour,
        hz: float,
        clock: Clock,
        between: str = "last_status",
    ) -> None:
        super().__init__(name=name, child=child)
        self.period_s = 1.0 / hz
        self.clock = clock
        self.hold_last_status = between == "last_status"
        self.last_start_s: float | None = None
        self.last_finished = Status.RUNNING
        self.child_ticked = False

    def _child_due(self) -> bool:
        if self.last_start_s is None or self.decorated.status == Status.RUNNING:
            return True
        return self.clock.now() - self.last_start_s >= self.period_s - PERIOD_TOLERANCE_S

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:
        self.child_ticked = self._child_due()
        if self.child_ticked:
            if self.decorated.status != Status.RUNNING:
                self.last_start_s = self.clock.now()
            yield from super().tick()
        else:
            yield from py_trees.behaviour.Behaviour.tick(self)

    def update(self) -> Status:
        if self.child_ticked:
            if self.decorated.status in (Status.SUCCESS, Status.FAILURE):
                self.last_finished = self.decorated.status
            return self.decorated.status
        return self.last_finished if self.hold_last_status else Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        # Halted: the next tick is a fresh entry, so the child is ticked, never the cache.
        if new_status == Status.INVALID:
            self.last_start_s = None
            self.last_finished = Status.RUNNING


class HaltingRetry(py_trees.decorators.Retry):
    """py_trees' ``Retry`` that halts its child after each failed attempt, as BT.CPP's RetryNode.

    The halt makes every attempt a fresh start of the child, so that a decorator below (a
    rate limiter) cannot answer an attempt with a cached failure without ticking its child.
    """

    def update(self) -> Status:
        status = super().update()
        if status == Status.RUNNING and self.decorated.status == Status.FAILURE:
            self.decorated.stop(Status.INVALID)
        return status


class Guard(py_trees.composites.Sequence):
    """Eternal guard: tick ``condition`` every tick, and ``child`` only while it succeeds.

    A reactive sequence of the two: when the condition is not SUCCESS the child is halted
    and the guard returns the condition's status.
    """

    def __init__(
        self, name: str, condition: py_trees.behaviour.Behaviour, child: py_trees.behaviour.Behaviour
    ) -> None:
        super().__init__(name=name, memory=False, children=[condition, child])


class Placeholder(py_trees.behaviour.Behaviour):
    """A leaf that stands in for a real one where only the tree's shape matters (rendering)."""

    def update(self) -> Status:
        return Status.RUNNING
