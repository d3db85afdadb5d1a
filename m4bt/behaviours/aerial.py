"""Leaves of the aerial bypass: the ground-or-air decision, transform, flight, detector reset.

The robot's ``transform`` and ``fly_to`` return futures; the leaves poll them, so a tick
never waits for the servos or the flight. The Robot protocol's ``fly_to`` flies *and
lands*, so there is no separate landing leaf.
"""

from __future__ import annotations

from concurrent.futures import Future
from typing import Any

from py_trees.common import Status

from m4bt.behaviours.base import Leaf, behaviour
from m4bt.behaviours.navigation import GOAL, PLAN, ROBOT_MODE
from m4bt.behaviours.signals import Point2D, StampedPlan
from m4bt.tree.registry import ParamSpec, PortSpec
from m4bt.types import Mode, ReasonCode

SWITCH_REASON = PortSpec(
    "/switch_reason", "why the robot last left ground navigation (a ReasonCode; NONE after reset)", ReasonCode
)
RESET_STAMP = PortSpec(
    "/detector_reset_s", "clock time (s) of the last ResetDetectors; detectors ignore older samples", float
)


def _future_succeeded(future: Future[bool]) -> bool:
    """True when a finished future returned True (an exception or a cancel counts as failure)."""
    return not future.cancelled() and future.exception() is None and future.result() is True


def _error_of(future: Future[bool]) -> BaseException | None:
    """The exception a finished future failed with (None when it returned or was cancelled)."""
    return None if future.cancelled() else future.exception()


def _report_failure(leaf: Leaf, future: Future[bool], action: str) -> None:
    """Put why the robot failed or refused ``action`` in the event log (``robot_request_failed``),
    when its future's exception says."""
    error = _error_of(future)
    if error is not None:
        leaf.emit("robot_request_failed", action=action, error=str(error)[:500])


def _failure_reason(future: Future[bool], default: ReasonCode) -> ReasonCode:
    """The reason code that a failed future's exception carries (its ``reason``), else ``default``.

    A transform refused while the wheels move or a flight failsafe (``m4bt.hardware.flight``)
    so reaches the mission result under its own code.
    """
    reason = getattr(_error_of(future), "reason", None)
    return reason if isinstance(reason, ReasonCode) and reason is not ReasonCode.CANCELED else default


@behaviour(
    "TransformTo",
    params={"mode": ParamSpec(str, doc="target locomotion mode", choices=tuple(m.value for m in Mode))},
    writes={"robot_mode": ROBOT_MODE},
)
class TransformTo(Leaf):
    """Fold the appendages into ``mode``; SUCCESS when done (at once if already in it).

    Fails with TRANSFORM_TIMEOUT when the robot reports failure (the future resolves
    False or raises; an exception's own reason code, e.g. TRANSFORM_REFUSED, is kept) or
    when ``morphology.transform_timeout_s`` of clock time has passed.
    Halting cancels the transform future.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.target = Mode(self.params["mode"])
        self._future: Future[bool] | None = None
        self._started_s = 0.0

    def initialise(self) -> None:
        super().initialise()
        robot = self.services.robot
        self._started_s = self.now()
        self._future = None if robot.mode() == self.target else robot.transform(self.target)

    def update(self) -> Status:
        future = self._future
        if future is None or (future.done() and _future_succeeded(future)):
            self.write("robot_mode", self.target)
            return Status.SUCCESS
        if future.done():
            _report_failure(self, future, f"transform to {self.target.value}")
            return self.fail(_failure_reason(future, ReasonCode.TRANSFORM_TIMEOUT))
        if self.elapsed(self._started_s, self.config.morphology.transform_timeout_s):
            future.cancel()
            return self.fail(ReasonCode.TRANSFORM_TIMEOUT)
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID and self._future is not None:
            self._future.cancel()
        self._future = None


@behaviour(
    "FlyTo",
    reads={"target": PortSpec("/goal", "where to fly and land: (x, y) in metres, map frame", tuple)},
)
class FlyTo(Leaf):
    """Fly to the target and land there; SUCCESS when landed, FLIGHT_FAILED when the robot reports failure.

    The flight has no timeout of its own (the thesis gives no flight time); wrap it in a
    ``timeout`` decorator, or rely on the mission time limit. Halting cancels the flight future.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._future: Future[bool] | None = None

    def initialise(self) -> None:
        super().initialise()
        target: Point2D | None = self.read("target", None)
        self._future = None if target is None else self.services.robot.fly_to(target[0], target[1])

    def update(self) -> Status:
        future = self._future
        if future is None:
            return self.fail(ReasonCode.FLIGHT_FAILED)
        if not future.done():
            return Status.RUNNING
        if _future_succeeded(future):
            return Status.SUCCESS
        _report_failure(self, future, "flight")
        return self.fail(_failure_reason(future, ReasonCode.FLIGHT_FAILED))

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID and self._future is not None:
            self._future.cancel()
        self._future = None


@behaviour(
    "ResetDetectors",
    writes={"reset_stamp": RESET_STAMP, "switch_reason": SWITCH_REASON},
)
class ResetDetectors(Leaf):
    """Unlatch every failure detector (they ignore samples older than now); SUCCESS."""

    def update(self) -> Status:
        self.write("reset_stamp", self.now())
        self.write("switch_reason", ReasonCode.NONE)
        return Status.SUCCESS


@behaviour(
    "AerialCheaper",
    reads={"plan": PLAN, "goal": GOAL, "reset_stamp": RESET_STAMP},
    writes={"switch_reason": SWITCH_REASON},
    is_condition=True,
)
class AerialCheaper(Leaf):
    """SUCCESS when the mode selector prefers flying over the latest ground plan (AERIAL_CHEAPER).

    Compares the ground energy of the newest found plan to the current goal (as the selector
    judges it, ``modes.unknown_ground_cost``) with the energy of flying from that plan's start to
    the goal, under the selector's gamma-hysteresis rule for the robot's current mode. FAILURE
    when there is no such plan since the last reset.
    """

    def update(self) -> Status:
        plan: StampedPlan | None = self.read("plan", None)
        goal: Point2D | None = self.read("goal", None)
        reset_s: float = self.read("reset_stamp", float("-inf"))
        if (
            plan is None
            or goal is None
            or plan.goal_xy != goal
            or not plan.result.found
            or plan.stamp_s <= reset_s
        ):
            return Status.FAILURE
        selector = self.services.mode_selector
        aerial_j = selector.aerial_energy_j(plan.start_xy, plan.goal_xy)
        ground_j = selector.ground_energy_j(plan.result, plan.grid)
        if selector.prefer_aerial(self.services.robot.mode(), ground_j, aerial_j):
            self.reason = ReasonCode.AERIAL_CHEAPER
            self.write("switch_reason", ReasonCode.AERIAL_CHEAPER)
            return Status.SUCCESS
        return Status.FAILURE
