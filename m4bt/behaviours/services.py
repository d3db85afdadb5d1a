"""The services that leaves call, as protocols, and the context every leaf receives.

Leaves never import a service's implementation: the executive (or a test) builds a
:class:`Services` bundle and passes it, with the clock, the configuration and an event
sink, as the :class:`LeafContext` that the tree loader hands to every leaf untouched.
The implementations arrive with their own issues (perception, planning, modes); each
implements exactly the protocol below.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from m4bt.clock import Clock
from m4bt.config import M4Config
from m4bt.hardware.interfaces import PointCloudFrame, Robot
from m4bt.types import ControlOutput, CostGrid, Mode, PlanResult, Pose2D, Twist2D


class PerceptionService(Protocol):
    """Elevation map -> traversability -> costmap."""

    def update(self, frame: PointCloudFrame) -> None:
        """Fuse one scan and refresh traversability and the costmap (long: leaves run it in a worker)."""
        ...

    def costmap(self) -> CostGrid:
        """The latest costmap snapshot (cheap; safe to call while an update runs)."""
        ...

    def clear_around(self, x_m: float, y_m: float, radius_m: float) -> None:
        """Forget the map within ``radius_m`` of (x_m, y_m), to be observed afresh (a ground recovery)."""
        ...


class GroundPlannerService(Protocol):
    """Energy-aware A* on the costmap."""

    def plan(self, grid: CostGrid, start_xy: tuple[float, float], goal_xy: tuple[float, float]) -> PlanResult:
        """Plan from ``start_xy`` to ``goal_xy`` (metres, map frame); ``reason`` NONE means found."""
        ...


class ControllerService(Protocol):
    """DWB-style local controller that follows a global path."""

    def reset(self) -> None:
        """Forget the state of the previous path (called when following starts)."""
        ...

    def compute(
        self,
        pose: Pose2D,
        velocity: Twist2D,
        path_xy: npt.NDArray[np.float64],
        grid: CostGrid,
        now_s: float,
    ) -> ControlOutput:
        """One control step along ``path_xy`` (K, 2); ABORTED with CONTROLLER_ABORTED when following fails."""
        ...

    def motion_is_safe(self, pose: Pose2D, grid: CostGrid, forward_m: float, turn_rad: float) -> bool:
        """Whether the robot's footprint can move ``forward_m`` straight (negative: reverse) and then
        turn ``turn_rad`` on the spot from ``pose`` without meeting an obstacle on ``grid``."""
        ...


class ModeSelectorService(Protocol):
    """Ground-versus-aerial decision (thesis, Multimodal decision)."""

    def aerial_energy_j(self, start_xy: tuple[float, float], goal_xy: tuple[float, float]) -> float:
        """Energy in joules of flying from ``start_xy`` to ``goal_xy``, both transformations included."""
        ...

    def prefer_aerial(self, mode: Mode, ground_energy_j: float, aerial_energy_j: float) -> bool:
        """The gamma-hysteresis rule: whether to be in aerial mode, given the current ``mode``."""
        ...

    def ground_energy_j(self, plan: PlanResult, grid: CostGrid | None = None) -> float:
        """The ground energy (J) of ``plan`` that the decision compares with flight (``grid``: the
        costmap it was planned on, when known)."""
        ...

    def impassable(self, plan: PlanResult, grid: CostGrid | None = None, skip_m: float = 0.0) -> bool:
        """True when the path's highest cost exceeds the impassable threshold (read on ``grid``
        past the first ``skip_m`` metres when given)."""
        ...


@dataclass(frozen=True)
class Services:
    """Everything the leaves of the default tree call."""

    robot: Robot
    perception: PerceptionService
    planner: GroundPlannerService
    controller: ControllerService
    mode_selector: ModeSelectorService


EventSink = Callable[[str, dict[str, Any]], None]
"""Receives ``(kind, fields)`` for notable leaf events (a dropped sample, a worker error)."""


def ignore_event(kind: str, fields: dict[str, Any]) -> None:
    """An :data:`EventSink` that drops every event."""


@dataclass(frozen=True)
class LeafContext:
    """What the loader passes to every leaf: clock, configuration, services, event sink.

    ``services`` may be None where no leaf calls one (a tree whose service leaves are all
    substituted by the test harness); a leaf that needs them then fails with a clear error.
    ``executor`` runs the leaves' long work (see :class:`m4bt.behaviours.worker.Worker`);
    None means one shared thread pool for the process.
    """

    clock: Clock
    config: M4Config = field(default_factory=M4Config)
    services: Services | None = None
    events: EventSink = ignore_event
    executor: Executor | None = None
