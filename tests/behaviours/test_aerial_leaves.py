"""Transform, flight, detector reset and the energy comparison, against fake services."""

from __future__ import annotations

import math

import py_trees
import pytest
from py_trees.common import Status

from m4bt.behaviours.aerial import AerialCheaper, FlyTo, ResetDetectors, TransformTo
from m4bt.behaviours.signals import StampedPlan
from m4bt.config import M4Config, MorphologyConfig
from m4bt.hardware.interfaces import RequestRefusedError
from m4bt.types import Mode, ReasonCode
from tests.behaviours.fakes import Rig, found_plan, make_rig, no_path, tick

BB = py_trees.blackboard.Blackboard


def to_aerial(rig: Rig) -> TransformTo:
    return TransformTo("ToAerial", params={"mode": "aerial"}, context=rig.context)


def test_transform_succeeds_when_the_robot_reports_done(rig: Rig) -> None:
    leaf = to_aerial(rig)
    assert tick(leaf) == Status.RUNNING
    mode, future = rig.robot.transforms[0]
    assert mode == Mode.AERIAL
    future.set_result(True)
    assert tick(leaf) == Status.SUCCESS
    assert BB.get("/mode") == Mode.AERIAL


def test_transform_already_in_mode_succeeds_at_once(rig: Rig) -> None:
    rig.robot.current_mode = Mode.AERIAL
    assert tick(to_aerial(rig)) == Status.SUCCESS
    assert rig.robot.transforms == []


def test_transform_reported_failure_is_transform_timeout(rig: Rig) -> None:
    leaf = to_aerial(rig)
    tick(leaf)
    rig.robot.transforms[0][1].set_result(False)
    assert tick(leaf) == Status.FAILURE and leaf.reason == ReasonCode.TRANSFORM_TIMEOUT


def test_transform_exception_is_transform_timeout(rig: Rig) -> None:
    leaf = to_aerial(rig)
    tick(leaf)
    rig.robot.transforms[0][1].set_exception(OSError("servo fault"))
    assert tick(leaf) == Status.FAILURE and leaf.reason == ReasonCode.TRANSFORM_TIMEOUT


def test_transform_times_out_on_the_clock() -> None:
    rig = make_rig(M4Config(morphology=MorphologyConfig(transform_timeout_s=2.0)))
    leaf = to_aerial(rig)
    tick(leaf)
    rig.clock.advance(1.9)
    assert tick(leaf) == Status.RUNNING
    rig.clock.advance(0.1)
    assert tick(leaf) == Status.FAILURE and leaf.reason == ReasonCode.TRANSFORM_TIMEOUT
    assert rig.robot.transforms[0][1].cancelled()


def test_transform_halt_cancels_the_future(rig: Rig) -> None:
    leaf = to_aerial(rig)
    tick(leaf)
    leaf.stop(Status.INVALID)
    assert rig.robot.transforms[0][1].cancelled()


def test_transform_reason_clears_on_the_next_run(rig: Rig) -> None:
    leaf = to_aerial(rig)
    tick(leaf)
    rig.robot.transforms[0][1].set_result(False)
    tick(leaf)
    tick(leaf)  # a new run starts a new transform
    assert leaf.reason == ReasonCode.NONE and len(rig.robot.transforms) == 2


def test_fly_to_the_target(rig: Rig) -> None:
    BB.set("/goal", (3.0, 4.0))
    leaf = FlyTo("FlyTo", context=rig.context)
    assert tick(leaf) == Status.RUNNING
    x, y, future = rig.robot.flights[0]
    assert (x, y) == (3.0, 4.0)
    future.set_result(True)
    assert tick(leaf) == Status.SUCCESS


def test_fly_to_failure_is_flight_failed(rig: Rig) -> None:
    BB.set("/goal", (3.0, 4.0))
    leaf = FlyTo("FlyTo", context=rig.context)
    tick(leaf)
    rig.robot.flights[0][2].set_result(False)
    assert tick(leaf) == Status.FAILURE and leaf.reason == ReasonCode.FLIGHT_FAILED


@pytest.mark.parametrize(
    ("reason", "reported"),
    [
        (ReasonCode.FLIGHT_LOW_BATTERY, ReasonCode.FLIGHT_LOW_BATTERY),
        (ReasonCode.FLIGHT_LINK_LOST, ReasonCode.FLIGHT_LINK_LOST),
        (ReasonCode.CANCELED, ReasonCode.FLIGHT_FAILED),  # the robot's cancel is no reason of its own
    ],
)
def test_a_flight_failure_keeps_the_reason_code_of_its_failsafe(
    rig: Rig, reason: ReasonCode, reported: ReasonCode
) -> None:
    class FailsafeError(RuntimeError):
        def __init__(self) -> None:
            super().__init__("failsafe")
            self.reason = reason

    BB.set("/goal", (3.0, 4.0))
    leaf = FlyTo("FlyTo", context=rig.context)
    tick(leaf)
    rig.robot.flights[0][2].set_exception(FailsafeError())
    assert tick(leaf) == Status.FAILURE and leaf.reason == reported
    failed = {"node": "FlyTo", "action": "flight", "error": "failsafe"}
    assert rig.events[-1] == ("robot_request_failed", failed)


def test_a_refused_request_fails_with_its_code_and_says_why_in_the_log(rig: Rig) -> None:
    BB.set("/goal", (3.0, 4.0))
    fly = FlyTo("FlyTo", context=rig.context)
    tick(fly)
    why = "landing_not_free: (3.00, 4.00) is not free ground for the footprint"
    rig.robot.flights[0][2].set_exception(RequestRefusedError(ReasonCode.FLIGHT_REFUSED, why))
    assert tick(fly) == Status.FAILURE and fly.reason == ReasonCode.FLIGHT_REFUSED
    assert rig.events[-1] == ("robot_request_failed", {"node": "FlyTo", "action": "flight", "error": why})


def test_fly_to_without_a_target_fails(rig: Rig) -> None:
    leaf = FlyTo("FlyTo", context=rig.context)
    assert tick(leaf) == Status.FAILURE and leaf.reason == ReasonCode.FLIGHT_FAILED


def test_fly_to_halt_cancels(rig: Rig) -> None:
    BB.set("/goal", (3.0, 4.0))
    leaf = FlyTo("FlyTo", context=rig.context)
    tick(leaf)
    leaf.stop(Status.INVALID)
    assert rig.robot.flights[0][2].cancelled()


def test_reset_detectors_writes_the_reset_time(rig: Rig) -> None:
    BB.set("/switch_reason", ReasonCode.SPIN)
    rig.clock.set(12.5)
    assert tick(ResetDetectors("ResetDetectors", context=rig.context)) == Status.SUCCESS
    assert BB.get("/detector_reset_s") == 12.5
    assert BB.get("/switch_reason") == ReasonCode.NONE


def put_plan(
    stamp_s: float, energy_j: float, goal: tuple[float, float] = (5.0, 0.0), found: bool = True
) -> None:
    result = found_plan([[0, 0], [5, 0]], energy_j=energy_j) if found else no_path()
    BB.set("/plan", StampedPlan(stamp_s, (0.0, 0.0), goal, result))
    BB.set("/goal", (5.0, 0.0))


def test_aerial_cheaper_asks_the_mode_selector(rig: Rig) -> None:
    leaf = AerialCheaper("AerialCheaper", context=rig.context)
    put_plan(1.0, energy_j=5000.0)
    assert tick(leaf) == Status.SUCCESS and leaf.reason == ReasonCode.AERIAL_CHEAPER
    assert BB.get("/switch_reason") == ReasonCode.AERIAL_CHEAPER
    assert rig.mode_selector.decisions == [(Mode.GROUND, 5000.0, 1000.0)]
    put_plan(2.0, energy_j=500.0)
    assert tick(leaf) == Status.FAILURE


def test_aerial_cheaper_ignores_stale_or_missing_plans(rig: Rig) -> None:
    leaf = AerialCheaper("AerialCheaper", context=rig.context)
    assert tick(leaf) == Status.FAILURE  # no plan
    put_plan(1.0, energy_j=5000.0, goal=(9.0, 9.0))
    assert tick(leaf) == Status.FAILURE  # for another goal
    put_plan(1.0, energy_j=5000.0, found=False)
    assert tick(leaf) == Status.FAILURE  # no path: NoPathTwice's business
    put_plan(1.0, energy_j=5000.0)
    BB.set("/detector_reset_s", 1.0)
    assert tick(leaf) == Status.FAILURE  # planned before the last reset
    BB.set("/detector_reset_s", -math.inf)
    assert tick(leaf) == Status.SUCCESS
    assert len(rig.mode_selector.decisions) == 1
