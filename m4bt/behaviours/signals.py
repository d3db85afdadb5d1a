"""Timestamped values that leaves write to the blackboard and detectors read.

Every signal carries the clock time at which it was produced, so a detector can tell a
new sample from one it has already seen, and ignore samples from before its last reset.
"""

from __future__ import annotations

from dataclasses import dataclass

from m4bt.types import CostGrid, PlanResult, Pose2D, ReasonCode, Twist2D

Point2D = tuple[float, float]
"""A map-frame point (x, y) in metres."""

CLOCK_SLACK_S = 1e-9
"""Slack of "at least this long" time checks, so that ten clock steps of 0.1 s make one second."""


@dataclass(frozen=True)
class Odometry:
    """The robot's pose and body velocity as read at ``stamp_s`` (clock seconds)."""

    stamp_s: float
    pose: Pose2D
    twist: Twist2D


@dataclass(frozen=True)
class StampedPlan:
    """A ground planner result that arrived at ``stamp_s``, with the start and goal it was asked for."""

    stamp_s: float
    start_xy: Point2D
    goal_xy: Point2D
    result: PlanResult
    grid: CostGrid | None = None
    """The costmap the plan was made on (an immutable snapshot; the planning service's search grid
    when it made one, ``PlanResult.grid``), when known."""


@dataclass(frozen=True)
class NavigationAbort:
    """Ground navigation gave up an attempt at ``stamp_s``: a failed plan or a controller abort."""

    stamp_s: float
    reason: ReasonCode


@dataclass(frozen=True)
class VelocityCommand:
    """The body velocity that a leaf commanded the robot at ``stamp_s`` (clock seconds)."""

    stamp_s: float
    twist: Twist2D
