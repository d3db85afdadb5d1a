"""Small hand-driven services for the leaf tests: each records its calls and returns what a test sets."""

from __future__ import annotations

import dataclasses
from concurrent.futures import Future
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import py_trees
import pytest

from m4bt.behaviours.services import LeafContext, Services
from m4bt.behaviours.worker import InlineExecutor
from m4bt.clock import ManualClock
from m4bt.config import M4Config
from m4bt.executive.backends import registry
from m4bt.hardware.interfaces import PointCloudFrame
from m4bt.types import (
    ZERO_TWIST,
    ControlOutput,
    ControlStatus,
    CostGrid,
    Mode,
    PlanResult,
    Pose2D,
    ReasonCode,
    Twist2D,
)


def small_grid() -> CostGrid:
    return CostGrid(np.zeros((10, 10), dtype=np.int8), 0.1, 0.0, 0.0)


def found_plan(waypoints: list[list[float]], energy_j: float = 100.0, max_cost: int = 0) -> PlanResult:
    points = np.asarray(waypoints, dtype=np.float64)
    return PlanResult(ReasonCode.NONE, points, length_m=1.0, energy_j=energy_j, max_cost=max_cost)


def no_path(reason: ReasonCode = ReasonCode.NO_PATH) -> PlanResult:
    return PlanResult(reason, np.zeros((0, 2)))


def scan(stamp_s: float, points: int = 10) -> PointCloudFrame:
    return PointCloudFrame(np.zeros((points, 3), np.float32), (0.0, 0.0, 0.3), Pose2D(0, 0, 0), stamp_s)


@dataclass
class FakeRobot:
    """A robot whose state the test sets; transform and flight futures resolve when the test says."""

    current_pose: Pose2D = field(default_factory=lambda: Pose2D(0.0, 0.0, 0.0))
    current_velocity: Twist2D = ZERO_TWIST
    current_mode: Mode = Mode.GROUND
    scans: list[PointCloudFrame] = field(default_factory=list)
    commands: list[Twist2D] = field(default_factory=list)
    transforms: list[tuple[Mode, Future[bool]]] = field(default_factory=list)
    flights: list[tuple[float, float, Future[bool]]] = field(default_factory=list)

    def pose(self) -> Pose2D:
        return self.current_pose

    def velocity(self) -> Twist2D:
        return self.current_velocity

    def point_cloud(self) -> PointCloudFrame | None:
        return self.scans.pop(0) if self.scans else None

    def send_velocity(self, twist: Twist2D) -> None:
        self.commands.append(twist)

    def mode(self) -> Mode:
        return self.current_mode

    def transform(self, to_mode: Mode) -> Future[bool]:
        future: Future[bool] = Future()
        self.transforms.append((to_mode, future))
        return future

    def fly_to(self, x: float, y: float) -> Future[bool]:
        future: Future[bool] = Future()
        self.flights.append((x, y, future))
        return future


@dataclass
class FakePerception:
    grid: CostGrid = field(default_factory=small_grid)
    fused: list[float] = field(default_factory=list)
    reject_points_below: int = 0
    """Frames with fewer points are rejected with ValueError, as a real service rejects bad scans."""

    def update(self, frame: PointCloudFrame) -> None:
        if frame.points.shape[0] < self.reject_points_below:
            raise ValueError("too few points")
        self.fused.append(frame.stamp_s)

    def costmap(self) -> CostGrid:
        return self.grid

    cleared: list[tuple[float, float, float]] = field(default_factory=list)

    def clear_around(self, x_m: float, y_m: float, radius_m: float) -> None:
        self.cleared.append((x_m, y_m, radius_m))


@dataclass
class FakePlanner:
    results: list[PlanResult] = field(default_factory=lambda: [found_plan([[0, 0], [1, 0]])])
    calls: list[tuple[tuple[float, float], tuple[float, float]]] = field(default_factory=list)

    def plan(self, grid: CostGrid, start_xy: tuple[float, float], goal_xy: tuple[float, float]) -> PlanResult:
        self.calls.append((start_xy, goal_xy))
        return self.results.pop(0) if len(self.results) > 1 else self.results[0]


@dataclass
class FakeController:
    outputs: list[ControlOutput] = field(
        default_factory=lambda: [ControlOutput(Twist2D(0.3, 0.0), ControlStatus.RUNNING)]
    )
    resets: int = 0
    steps: list[float] = field(default_factory=list)

    def reset(self) -> None:
        self.resets += 1

    def compute(
        self, pose: Pose2D, velocity: Twist2D, path_xy: npt.NDArray[np.float64], grid: CostGrid, now_s: float
    ) -> ControlOutput:
        self.steps.append(now_s)
        return self.outputs.pop(0) if len(self.outputs) > 1 else self.outputs[0]

    safe_up_to_m: float = float("inf")
    """motion_is_safe answers True for reverses up to this long (m)..."""
    safe_turn_up_to_rad: float = float("inf")
    """... and for turns on the spot up to this far (rad)."""
    safety_checks: list[tuple[float, float]] = field(default_factory=list)

    def motion_is_safe(self, pose: Pose2D, grid: CostGrid, forward_m: float, turn_rad: float) -> bool:
        self.safety_checks.append((forward_m, turn_rad))
        return abs(forward_m) <= self.safe_up_to_m and abs(turn_rad) <= self.safe_turn_up_to_rad


@dataclass
class FakeModeSelector:
    aerial_j: float = 1000.0
    impassable_above: int = 80
    decisions: list[tuple[Mode, float, float]] = field(default_factory=list)

    def aerial_energy_j(self, start_xy: tuple[float, float], goal_xy: tuple[float, float]) -> float:
        return self.aerial_j

    def prefer_aerial(self, mode: Mode, ground_energy_j: float, aerial_energy_j: float) -> bool:
        self.decisions.append((mode, ground_energy_j, aerial_energy_j))
        return aerial_energy_j < ground_energy_j

    skips_m: list[float] = field(default_factory=list)

    def ground_energy_j(self, plan: PlanResult, grid: CostGrid | None = None) -> float:
        return plan.energy_j

    def impassable(self, plan: PlanResult, grid: CostGrid | None = None, skip_m: float = 0.0) -> bool:
        self.skips_m.append(skip_m)
        return plan.max_cost > self.impassable_above


@dataclass
class Rig:
    """A clock, fake services and the leaf context built from them."""

    clock: ManualClock
    robot: FakeRobot
    perception: FakePerception
    planner: FakePlanner
    controller: FakeController
    mode_selector: FakeModeSelector
    config: M4Config
    context: LeafContext
    events: list[tuple[str, dict[str, object]]]


def make_rig(config: M4Config | None = None) -> Rig:
    py_trees.blackboard.Blackboard.clear()
    clock = ManualClock()
    robot, perception, planner = FakeRobot(), FakePerception(), FakePlanner()
    controller, selector = FakeController(), FakeModeSelector()
    config = config if config is not None else M4Config()
    events: list[tuple[str, dict[str, object]]] = []
    context = LeafContext(
        clock=clock,
        config=config,
        services=Services(robot, perception, planner, controller, selector),
        events=lambda kind, fields: events.append((kind, fields)),
        executor=InlineExecutor(),
    )
    return Rig(clock, robot, perception, planner, controller, selector, config, context, events)


def tick(leaf: py_trees.behaviour.Behaviour) -> py_trees.common.Status:
    """Tick one leaf outside a tree; its new status."""
    leaf.tick_once()
    return leaf.status


@dataclass
class FakeBackend:
    """A backend on a manual clock with fake services; waiting jumps the clock."""

    services: Services
    clock: ManualClock
    closed: bool = False

    def wait_until(self, time_s: float) -> None:
        self.clock.set(max(time_s, self.clock.now()))

    def close(self) -> None:
        self.closed = True


def create_backend(mission: object) -> FakeBackend:
    """A backend factory, as a backend spec names one (``module:function``)."""
    robot = FakeRobot()
    services = Services(robot, FakePerception(), FakePlanner(), FakeController(), FakeModeSelector())
    return FakeBackend(services, ManualClock())


def with_factory(monkeypatch: pytest.MonkeyPatch, name: str, factory: str) -> None:
    """Make the registered backend ``name`` build with ``factory`` (``module:function``) for one test."""
    specs = registry()
    monkeypatch.setitem(specs, name, dataclasses.replace(specs[name], factory=factory))
