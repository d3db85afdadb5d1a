"""Small value types shared by every layer: poses, twists, modes and reason codes."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt


@dataclass(frozen=True)
class Pose2D:
    """Planar pose in a REP-103 frame: x, y in metres, yaw in radians (counter-clockwise)."""

    x: float
    y: float
    yaw: float

    def distance_to(self, x: float, y: float) -> float:
        """Euclidean distance in metres from this pose to the point (x, y)."""
        return math.hypot(x - self.x, y - self.y)

    def is_finite(self) -> bool:
        """True when no component is NaN or infinite."""
        return all(math.isfinite(c) for c in (self.x, self.y, self.yaw))


@dataclass(frozen=True)
class Twist2D:
    """Body-frame velocity: forward speed ``v_mps`` and yaw rate ``w_rad_s``."""

    v_mps: float
    w_rad_s: float


ZERO_TWIST = Twist2D(0.0, 0.0)


class Mode(enum.Enum):
    """Locomotion mode of M4."""

    GROUND = "ground"
    AERIAL = "aerial"


class ReasonCode(enum.Enum):
    """Why something failed or switched; reaches the mission result and the event log."""

    NONE = "NONE"
    SUCCEEDED = "SUCCEEDED"
    NO_PATH = "NO_PATH"
    STUCK = "STUCK"
    SPIN = "SPIN"
    RETRY_LOOP = "RETRY_LOOP"
    IMPASSABLE = "IMPASSABLE"
    AERIAL_CHEAPER = "AERIAL_CHEAPER"
    CONTROLLER_ABORTED = "CONTROLLER_ABORTED"
    TRANSFORM_TIMEOUT = "TRANSFORM_TIMEOUT"
    FLIGHT_FAILED = "FLIGHT_FAILED"
    GOAL_OUT_OF_MAP = "GOAL_OUT_OF_MAP"
    START_OUT_OF_MAP = "START_OUT_OF_MAP"
    START_LETHAL = "START_LETHAL"
    GOAL_LETHAL = "GOAL_LETHAL"
    TIMEOUT = "TIMEOUT"
    MISSION_TIMEOUT = "MISSION_TIMEOUT"
    CANCELED = "CANCELED"
    HARDWARE_FAULT = "HARDWARE_FAULT"
    TREE_FAILED = "TREE_FAILED"
    TRANSFORM_REFUSED = "TRANSFORM_REFUSED"
    FLIGHT_NO_HEARTBEAT = "FLIGHT_NO_HEARTBEAT"
    """No autopilot heartbeat within ``flight.heartbeat_timeout_s``: nothing was sent, on the ground."""
    FLIGHT_ARMING_REFUSED = "FLIGHT_ARMING_REFUSED"
    """The autopilot refused to arm (its STATUSTEXT reason is in the message)."""
    FLIGHT_MODE_REFUSED = "FLIGHT_MODE_REFUSED"
    """The autopilot refused, or never reached, the requested flight mode."""
    FLIGHT_LINK_LOST = "FLIGHT_LINK_LOST"
    """The MAVLink link went silent in flight: the autopilot's own failsafe lands."""
    FLIGHT_GEOFENCE = "FLIGHT_GEOFENCE"
    """The flight target is not finite or lies outside the geofence: refused before take-off."""
    FLIGHT_LOW_BATTERY = "FLIGHT_LOW_BATTERY"
    """The battery fell below ``flight.low_battery_percent``: landed at once (or never took off)."""
    FLIGHT_REFUSED = "FLIGHT_REFUSED"
    """A flight was asked while another one runs."""


@dataclass(frozen=True)
class CostGrid:
    """A costmap snapshot with ``nav_msgs/OccupancyGrid`` semantics.

    ``data`` is ``int8`` of shape (rows, cols): 0..100 cost, -1 unknown. Row-major from
    the lower-left corner: row index grows with y, column index with x. Cell (r, c)
    covers x in [origin_x_m + c * res, origin_x_m + (c + 1) * res), likewise y with r.
    """

    data: npt.NDArray[np.int8]
    resolution_m: float
    origin_x_m: float
    origin_y_m: float
    detail: CostGrid | None = None
    """The same costs at the perception's own, finer resolution (the elevation map's 0.04 m), where
    the source keeps them (None: it does not). The local controller's footprint check reads its
    obstacle estimate from it (:mod:`m4bt.planning.footprint`); the planner plans on ``data``."""

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.data.shape[0]), int(self.data.shape[1]))

    def world_to_cell(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) of the cell containing world point (x, y); may lie outside the grid."""
        return (
            math.floor((y - self.origin_y_m) / self.resolution_m),
            math.floor((x - self.origin_x_m) / self.resolution_m),
        )

    def cell_to_world(self, row: int, col: int) -> tuple[float, float]:
        """World (x, y) in metres of the centre of cell (row, col)."""
        return (
            self.origin_x_m + (col + 0.5) * self.resolution_m,
            self.origin_y_m + (row + 0.5) * self.resolution_m,
        )

    def contains_cell(self, row: int, col: int) -> bool:
        """True when (row, col) lies inside the grid."""
        rows, cols = self.shape
        return 0 <= row < rows and 0 <= col < cols

    def cells_within(
        self, x_m: float, y_m: float, radius_m: float
    ) -> tuple[slice, slice, npt.NDArray[np.bool_]]:
        """The cells whose centre lies within ``radius_m`` of (x_m, y_m): the rows and columns of
        the grid's block round the disc (cut at the grid's edges) and the mask of the disc's cells
        in that block (empty when the disc misses the grid)."""
        row, col = self.world_to_cell(x_m, y_m)
        reach = math.ceil(radius_m / self.resolution_m)
        rows, cols = self.shape
        r0, r1 = min(max(row - reach, 0), rows), min(max(row + reach + 1, 0), rows)
        c0, c1 = min(max(col - reach, 0), cols), min(max(col + reach + 1, 0), cols)
        centre_x = self.origin_x_m + (np.arange(c0, c1) + 0.5) * self.resolution_m
        centre_y = self.origin_y_m + (np.arange(r0, r1) + 0.5) * self.resolution_m
        inside = np.hypot(centre_x[None, :] - x_m, centre_y[:, None] - y_m) <= radius_m
        return slice(r0, r1), slice(c0, c1), inside

    def window(self, x_m: float, y_m: float, half_m: float) -> CostGrid:
        """The cells within ``half_m`` (whole cells, centre to edge) of (x_m, y_m) as a grid of their
        own, cut at the grid's edges (no detail); the whole grid when the square covers it."""
        row, col = self.world_to_cell(x_m, y_m)
        reach = math.ceil(half_m / self.resolution_m)
        rows, cols = self.shape
        r0, r1 = min(max(row - reach, 0), rows), min(max(row + reach + 1, 0), rows)
        c0, c1 = min(max(col - reach, 0), cols), min(max(col + reach + 1, 0), cols)
        return CostGrid(
            self.data[r0:r1, c0:c1],
            self.resolution_m,
            self.origin_x_m + c0 * self.resolution_m,
            self.origin_y_m + r0 * self.resolution_m,
        )


@dataclass(frozen=True)
class PlanResult:
    """What the ground planner returns. ``reason`` is NONE when a path was found.

    ``waypoints`` is (K, 2) float64 world x, y in metres from start to goal (empty when
    no path). ``terrain_cost`` and ``energy_j`` follow ``docs/planning.md``;
    ``max_cost`` is the highest costmap value (0..100) on the path's cells.
    """

    reason: ReasonCode
    waypoints: npt.NDArray[np.float64]
    length_m: float = 0.0
    terrain_cost: float = 0.0
    energy_j: float = 0.0
    max_cost: int = 0
    expansions: int = 0
    planning_time_s: float = 0.0
    cells: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    """(M, 2) int64 (row, col) of the unpruned A* path, start cell first (empty when no path)."""
    invalid_cells: int = 0
    """Costmap cells whose value was not an OccupancyGrid value (NaN, out of range): treated as lethal."""
    grid: CostGrid | None = field(default=None, compare=False, repr=False)
    """The costmap the search ran on, when the planning service changed the one it was given
    (fenced, passages opened): the grid on which the path's costs are judged."""

    @property
    def found(self) -> bool:
        return self.reason is ReasonCode.NONE


class ControlStatus(enum.Enum):
    """State of the local controller while following a path."""

    RUNNING = "running"
    SUCCEEDED = "succeeded"
    ABORTED = "aborted"


@dataclass(frozen=True)
class ControlOutput:
    """One step of the local controller: the command and how following is going."""

    twist: Twist2D
    status: ControlStatus
    reason: ReasonCode = ReasonCode.NONE
    detail: str = ""
    """For ABORTED: why, in words (shown in the event log and report.png)."""
