"""Persistent world-fixed costmap fed by the elevation map's traversability (the thesis's converter).

The grid is ``int8`` with ``nav_msgs/OccupancyGrid`` semantics (0..100, -1 unknown,
row-major from the lower-left corner: row = y, column = x), 1000 x 1000 cells of 0.1 m
from (-50, -50) by default, every cell starting at 50 (unknown ground is assumed
traversable). Each elevation update, after the first ``warmup_updates``:

1. takes the trusted central crop of the traversability layer: the crop's side is
   ``min(crop_m, map side)`` minus ``edge_buffer_m`` on each side (3 m x 3 m of a 5 m map);
2. maps T to cost C with the thesis's piecewise function (:func:`traversability_to_cost`);
3. resamples conservatively to the costmap's cells: a costmap cell lying wholly inside the
   crop takes the highest known cost among the elevation cells that overlap it, so it is
   never cheaper than any of them; a costmap cell with no known elevation cell is left as
   it was (unknown elevation never overwrites known cost); costmap cells only partly
   inside the crop are not written;
4. keeps the nearest view: each cell remembers how far the robot was when its cost was
   written, and a new cost replaces it only when the robot is no farther now than then plus
   ``nearer_view_slack_m`` (0 by default), or when it is an obstacle (``max_cost``), which is
   written from any distance so that something put down where the robot once saw floor is
   still seen. The map's view of a cell 1.5 m away is sparser and more shadowed than its view
   from 0.5 m, and it changes with where the robot stands: with the last view winning, narrow
   ways that looked closed from beside them looked open again from farther off, and the robot
   turned back and forth between two of them until Stuck fired (generated worlds 3 and 14 of
   the missions bench);
5. writes what falls inside the world grid and counts what falls outside.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any, overload

import numpy as np
import numpy.typing as npt
import torch

from m4bt.config import CostmapConfig, PlannerConfig
from m4bt.types import CostGrid

FLOOR_TOLERANCE = 1e-4
"""Added before flooring the cost (cost units): absorbs the float32 rounding of T (at most
about 1e-5 cost units) and of the thresholds' arithmetic, so that T = 0.3 stored in float32
(0.30000001) gives 60, not 59; it moves no T by more than 1e-6."""

OCCUPANCY_FULL_SCALE = 100
"""Top of the ``nav_msgs/OccupancyGrid`` 0..100 scale: the planner's T = C / 100."""

GRID_TOLERANCE_M = 1e-9
"""Two cell edges closer than this (m) are the same edge (0.1 m and 0.04 m cells meet every 0.2 m)."""


@overload
def traversability_to_cost(
    traversability: torch.Tensor, config: CostmapConfig | None = None
) -> torch.Tensor: ...


@overload
def traversability_to_cost(
    traversability: npt.NDArray[np.floating], config: CostmapConfig | None = None
) -> npt.NDArray[np.int8]: ...


def traversability_to_cost(
    traversability: torch.Tensor | npt.NDArray[np.floating], config: CostmapConfig | None = None
) -> torch.Tensor | npt.NDArray[np.int8]:
    """The thesis's map from traversability T to cost C (int8), element-wise; NaN or T < 0 -> -1.

    With T_high = ``traversable_threshold`` and T_crit = ``critical_threshold``:
    C = 0 for T >= T_high; C = floor(20 (T_high - T) / (T_high - T_crit)) for T_crit <= T < T_high;
    C = floor(100 - 80 T / T_crit) for 0 <= T < T_crit (20 and 100 are ``critical_cost`` and
    ``max_cost``). Returns a tensor on the input's device for a tensor, an ndarray for an ndarray.
    """
    config = config or CostmapConfig()
    if isinstance(traversability, torch.Tensor) and traversability.device.type != "cpu":
        return _cost(traversability.to(torch.float64), torch, config).to(torch.int8)
    # CPU tensors go through numpy: torch runs some float64 ops (floor) over threads even for a
    # few thousand cells, which costs milliseconds on a busy machine.
    if isinstance(traversability, torch.Tensor):
        values = traversability.detach().numpy().astype(np.float64)
        return torch.from_numpy(_cost(values, np, config).astype(np.int8))
    return _cost(np.asarray(traversability, dtype=np.float64), np, config).astype(np.int8)


def _cost(t: Any, xp: Any, config: CostmapConfig) -> Any:
    """The piecewise map on float64 ``t``, with ``xp`` either numpy or torch (same function names)."""
    t_high, t_crit = config.traversable_threshold, config.critical_threshold
    ramp = xp.floor(config.critical_cost * (t_high - t) / (t_high - t_crit) + FLOOR_TOLERANCE)
    steep = xp.floor(
        config.max_cost - (config.max_cost - config.critical_cost) * t / t_crit + FLOOR_TOLERANCE
    )
    cost = xp.where(t >= t_high, 0.0, xp.where(t >= t_crit, ramp, steep))
    return xp.where(xp.isnan(t) | (t < 0.0), -1.0, cost)


@dataclass(frozen=True)
class CostmapUpdateStats:
    """What one elevation update did to the costmap (counts of costmap cells)."""

    update_index: int
    """1 for the first elevation update offered, 2 for the next, ..."""
    warmup: bool
    """True when the update was discarded as warm-up."""
    cells_written: int = 0
    """Costmap cells that took a cost from this update."""
    cells_unknown: int = 0
    """Costmap cells of the crop with no known elevation cell: left as they were."""
    cells_clipped: int = 0
    """Costmap cells of the crop outside the world grid: not written."""
    cells_kept_nearer: int = 0
    """Costmap cells with a known cost in the crop that kept a nearer view's cost instead (the new
    cost was lower than an obstacle's and seen from farther)."""


class Costmap:
    """The persistent world costmap; safe to read (:meth:`grid`) from another thread while updated."""

    def __init__(self, config: CostmapConfig) -> None:
        self.config = config
        self.resolution_m = config.resolution_m
        self.cells = round(config.size_m / config.resolution_m)
        self._data = np.full((self.cells, self.cells), config.initial_cost, dtype=np.int8)
        self._view_m = np.full((self.cells, self.cells), np.inf, dtype=np.float16)
        """How far (m) the robot was from each cell when its cost was written (inf: never);
        half precision (1 mm at 2 m) keeps the fine layer's copy at 2 bytes a cell."""
        self._detail: npt.NDArray[np.int8] | None = None
        """The costs at the traversability layer's own resolution (allocated at the first update,
        every cell -1 until seen): the grid's ``detail``."""
        self._detail_view_m: npt.NDArray[np.float16] | None = None
        """``_view_m`` of the detail's cells."""
        self._detail_resolution_m = math.nan
        self._lock = threading.Lock()
        self._updates = 0
        self._version = 0
        self._snapshot: CostGrid | None = None
        self._snapshot_version = -1

    @property
    def updates_seen(self) -> int:
        """Elevation updates offered so far, warm-up included."""
        return self._updates

    def grid(self) -> CostGrid:
        """A read-only snapshot of the whole grid; a new copy only after the grid changed."""
        with self._lock:
            if self._snapshot is None or self._snapshot_version != self._version:
                data = self._data.copy()
                data.flags.writeable = False
                detail = None
                if self._detail is not None:
                    fine = self._detail.copy()
                    fine.flags.writeable = False
                    detail = CostGrid(
                        fine, self._detail_resolution_m, self.config.origin_x_m, self.config.origin_y_m
                    )
                self._snapshot = CostGrid(
                    data=data,
                    resolution_m=self.resolution_m,
                    origin_x_m=self.config.origin_x_m,
                    origin_y_m=self.config.origin_y_m,
                    detail=detail,
                )
                self._snapshot_version = self._version
            return self._snapshot

    def terrain_cost(self) -> npt.NDArray[np.float32]:
        """Normalised terrain cost T = C / 100 for the planner, float32 (rows, cols), NaN unknown."""
        data = self.grid().data
        return np.where(
            data < 0, np.float32(np.nan), data.astype(np.float32) / np.float32(OCCUPANCY_FULL_SCALE)
        )

    def lethal_mask(self, lethal_cost: int = PlannerConfig.lethal_cost) -> npt.NDArray[np.bool_]:
        """Cells the planner never enters: C >= ``lethal_cost`` (bool, rows x cols)."""
        return self.grid().data >= lethal_cost

    def clear_within(self, x_m: float, y_m: float, radius_m: float) -> int:
        """Set the cells whose centre lies within ``radius_m`` of (x_m, y_m) (world metres) back to
        ``initial_cost``, to be observed afresh. Returns the number of cells cleared."""
        with self._lock:
            cleared = _clear_disc(
                self._data,
                self._view_m,
                self.resolution_m,
                self.config,
                x_m,
                y_m,
                radius_m,
                self.config.initial_cost,
            )
            if self._detail is not None and self._detail_view_m is not None:
                _clear_disc(
                    self._detail,
                    self._detail_view_m,
                    self._detail_resolution_m,
                    self.config,
                    x_m,
                    y_m,
                    radius_m,
                    -1,
                )
            if cleared:
                self._version += 1
        return cleared

    def update_from_elevation(
        self,
        traversability: torch.Tensor | npt.NDArray[np.floating],
        origin_x_m: float,
        origin_y_m: float,
        resolution_m: float,
        robot_xy: tuple[float, float],
    ) -> CostmapUpdateStats:
        """Fold one traversability layer (H, W; NaN unknown) into the grid.

        ``origin_x_m``, ``origin_y_m``: world corner of the layer's cell (0, 0); rows are y,
        columns x, cells ``resolution_m`` wide (the elevation map's ``grid_origin``).
        ``robot_xy``: where the robot stands, world metres: a cell's cost is replaced only from a
        view no farther than the one it was written from (plus ``nearer_view_slack_m``), or by
        an obstacle's cost (``max_cost``).
        """
        self._updates += 1
        if self._updates <= self.config.warmup_updates:
            return CostmapUpdateStats(update_index=self._updates, warmup=True)
        rows_crop, cols_crop = self.crop_slices(
            int(traversability.shape[0]), int(traversability.shape[1]), resolution_m
        )
        crop_rows, crop_cols = rows_crop.stop - rows_crop.start, cols_crop.stop - cols_crop.start
        crop_x0 = origin_x_m + cols_crop.start * resolution_m
        crop_y0 = origin_y_m + rows_crop.start * resolution_m
        col_cells, col_taps = self._cover(crop_x0, crop_cols, resolution_m, self.config.origin_x_m)
        row_cells, row_taps = self._cover(crop_y0, crop_rows, resolution_m, self.config.origin_y_m)
        in_world_cols = (col_cells >= 0) & (col_cells < self.cells)
        in_world_rows = (row_cells >= 0) & (row_cells < self.cells)
        clipped = len(row_cells) * len(col_cells) - int(in_world_rows.sum()) * int(in_world_cols.sum())
        col_cells, col_taps = col_cells[in_world_cols], col_taps[in_world_cols]
        row_cells, row_taps = row_cells[in_world_rows], row_taps[in_world_rows]
        if len(col_cells) == 0 or len(row_cells) == 0:
            return CostmapUpdateStats(update_index=self._updates, warmup=False, cells_clipped=clipped)

        crop = traversability[rows_crop, cols_crop]
        if isinstance(crop, torch.Tensor):
            crop = crop.detach().cpu().numpy()
        fine_cost = traversability_to_cost(np.asarray(crop))
        # Max over the fine cells that overlap each coarse cell, separably: columns, then rows.
        coarse = fine_cost[:, col_taps].max(axis=2)[row_taps, :].max(axis=1)
        rows_slice = slice(row_cells[0], row_cells[-1] + 1)
        cols_slice = slice(col_cells[0], col_cells[-1] + 1)
        view_m = _distances(
            self.config.origin_x_m + (col_cells + 0.5) * self.resolution_m,
            self.config.origin_y_m + (row_cells + 0.5) * self.resolution_m,
            robot_xy,
        )
        known_count = int((coarse >= 0).sum())
        with self._lock:
            written = _write_nearer_views(
                self._data[rows_slice, cols_slice],
                self._view_m[rows_slice, cols_slice],
                coarse,
                view_m,
                self.config,
            )
            if known_count:
                self._write_detail(fine_cost, crop_x0, crop_y0, resolution_m, robot_xy)
                self._version += 1
        return CostmapUpdateStats(
            update_index=self._updates,
            warmup=False,
            cells_written=written,
            cells_unknown=int(coarse.size) - known_count,
            cells_clipped=clipped,
            cells_kept_nearer=known_count - written,
        )

    def _write_detail(
        self,
        fine_cost: npt.NDArray[np.int8],
        x0_m: float,
        y0_m: float,
        resolution_m: float,
        robot_xy: tuple[float, float],
    ) -> None:
        """Copy the known cells of the crop's fine costs (corner at x0_m, y0_m) into the detail
        layer, allocated at the first update's resolution, under the grid's nearer-view rule; the
        crop is placed on the nearest fine cell (the elevation map's cells are world-aligned, so
        it fits exactly), and what falls outside the world is dropped. Called under the lock."""
        if self._detail is None or self._detail_view_m is None:
            self._detail_resolution_m = resolution_m
            side = round(self.config.size_m / resolution_m)
            self._detail = np.full((side, side), -1, dtype=np.int8)
            self._detail_view_m = np.full((side, side), np.inf, dtype=np.float16)
        if abs(resolution_m - self._detail_resolution_m) > GRID_TOLERANCE_M:
            return  # a layer of another resolution: the detail keeps the first one's
        side = self._detail.shape[0]
        col0 = math.floor((x0_m - self.config.origin_x_m) / resolution_m + 0.5)
        row0 = math.floor((y0_m - self.config.origin_y_m) / resolution_m + 0.5)
        rows, cols = fine_cost.shape
        r_lo, r_hi = max(row0, 0), min(row0 + rows, side)
        c_lo, c_hi = max(col0, 0), min(col0 + cols, side)
        if r_lo >= r_hi or c_lo >= c_hi:
            return
        source = fine_cost[r_lo - row0 : r_hi - row0, c_lo - col0 : c_hi - col0]
        origin_x, origin_y = self.config.origin_x_m, self.config.origin_y_m
        view_m = _distances(
            origin_x + (np.arange(c_lo, c_hi) + 0.5) * resolution_m,
            origin_y + (np.arange(r_lo, r_hi) + 0.5) * resolution_m,
            robot_xy,
        )
        _write_nearer_views(
            self._detail[r_lo:r_hi, c_lo:c_hi],
            self._detail_view_m[r_lo:r_hi, c_lo:c_hi],
            source,
            view_m,
            self.config,
        )

    def crop_slices(self, rows: int, cols: int, resolution_m: float) -> tuple[slice, slice]:
        """The trusted crop of a traversability layer of ``rows`` x ``cols`` cells ``resolution_m``
        wide (the central ``crop_m`` less ``edge_buffer_m`` each side): its row and column slices,
        the only cells :meth:`update_from_elevation` reads."""
        crop_rows = self._crop_cells(rows, resolution_m)
        crop_cols = self._crop_cells(cols, resolution_m)
        first_row, first_col = (rows - crop_rows) // 2, (cols - crop_cols) // 2
        return slice(first_row, first_row + crop_rows), slice(first_col, first_col + crop_cols)

    def _crop_cells(self, map_cells: int, resolution_m: float) -> int:
        """Cells per side of the trusted crop of a map ``map_cells`` wide."""
        side_m = min(self.config.crop_m, map_cells * resolution_m) - 2.0 * self.config.edge_buffer_m
        cells = round(side_m / resolution_m)
        if cells <= 0:
            raise ValueError(
                f"costmap crop_m={self.config.crop_m} minus two edge_buffer_m={self.config.edge_buffer_m} "
                f"leaves nothing of a {map_cells * resolution_m:.2f} m elevation map"
            )
        return cells

    def _cover(
        self, crop_start_m: float, crop_cells: int, fine_resolution_m: float, world_origin_m: float
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        """Along one axis: the costmap cells wholly inside the crop, and for each the crop's cells
        that overlap it, as an (M, K) index array (short lists padded by repeating their last index).
        """
        coarse_m = self.resolution_m
        crop_end_m = crop_start_m + crop_cells * fine_resolution_m
        first = math.ceil((crop_start_m - world_origin_m - GRID_TOLERANCE_M) / coarse_m)
        last = math.floor((crop_end_m - world_origin_m + GRID_TOLERANCE_M) / coarse_m)  # exclusive
        coarse_cells = np.arange(first, max(first, last), dtype=np.int64)
        lower_edge_m = world_origin_m + coarse_cells * coarse_m - crop_start_m
        lo = np.floor((lower_edge_m + GRID_TOLERANCE_M) / fine_resolution_m).astype(np.int64)
        hi = np.ceil((lower_edge_m + coarse_m - GRID_TOLERANCE_M) / fine_resolution_m).astype(np.int64)
        taps = int((hi - lo).max()) if len(coarse_cells) else 1
        index = np.minimum(lo[:, None] + np.arange(taps, dtype=np.int64)[None, :], hi[:, None] - 1)
        return coarse_cells, np.clip(index, 0, crop_cells - 1)


def _write_nearer_views(
    costs: npt.NDArray[np.int8],
    views_m: npt.NDArray[np.float16],
    new_costs: npt.NDArray[np.int8],
    new_views_m: npt.NDArray[np.float16],
    config: CostmapConfig,
) -> int:
    """The nearer-view rule on one block, in place: write the known ``new_costs`` (-1 unknown) into
    ``costs`` where their view is no farther than the kept one (``views_m``) plus
    ``nearer_view_slack_m``, or where they are an obstacle's (``max_cost``), and keep their view
    distances there. Returns the cells written."""
    nearer = new_views_m <= views_m + config.nearer_view_slack_m
    accepted = (new_costs >= 0) & (nearer | (new_costs >= config.max_cost))
    costs[accepted] = new_costs[accepted]
    views_m[accepted] = new_views_m[accepted]
    return int(accepted.sum())


def _distances(
    centre_x_m: npt.NDArray[np.float64], centre_y_m: npt.NDArray[np.float64], robot_xy: tuple[float, float]
) -> npt.NDArray[np.float16]:
    """(rows, cols) distances (m) from ``robot_xy`` to the cells with these centre columns and
    rows, in the view layers' half precision (so that a view compares equal to itself)."""
    dx = centre_x_m[None, :] - robot_xy[0]
    dy = centre_y_m[:, None] - robot_xy[1]
    return np.hypot(dx, dy).astype(np.float16)


def _clear_disc(
    data: npt.NDArray[np.int8],
    view_m: npt.NDArray[np.float16],
    resolution_m: float,
    config: CostmapConfig,
    x_m: float,
    y_m: float,
    radius_m: float,
    value: int,
) -> int:
    """Set the cells of a world grid (``config``'s origin, ``resolution_m`` cells) whose centre lies
    within ``radius_m`` of (x_m, y_m) to ``value``, and their view distance to never seen, in place;
    returns how many."""
    rows, cols, inside = CostGrid(data, resolution_m, config.origin_x_m, config.origin_y_m).cells_within(
        x_m, y_m, radius_m
    )
    data[rows, cols][inside] = value
    view_m[rows, cols][inside] = np.inf
    return int(inside.sum())


class FootprintClearing:
    """Clears the robot's footprint from costmaps, as Nav2's costmap does.

    :meth:`apply` gives the grid with every cell whose centre lies within ``radius_m`` of the
    robot at 0: the robot stands on them. The LiDAR sees little right under the robot, and a
    false obstacle there would leave the planner without a start (START_LETHAL) and the
    controller without a valid arc. The last result is kept, so a grid asked for again with the
    robot in the same cell costs nothing.
    """

    def __init__(self, radius_m: float) -> None:
        self.radius_m = radius_m
        self._last: tuple[CostGrid, tuple[int, int], CostGrid] | None = None

    def apply(self, grid: CostGrid, x_m: float, y_m: float) -> CostGrid:
        """``grid`` with the footprint at (x_m, y_m) cleared (``grid`` itself when nothing there
        is above 0, or the position is not finite: no pose yet)."""
        if not (math.isfinite(x_m) and math.isfinite(y_m)):
            return grid
        cell = grid.world_to_cell(x_m, y_m)
        if self._last is not None and self._last[0] is grid and self._last[1] == cell:
            return self._last[2]
        coarse = self._cleared(grid, x_m, y_m)
        detail = None if grid.detail is None else self._cleared(grid.detail, x_m, y_m)
        cleared = grid
        if coarse is not grid or detail is not grid.detail:
            cleared = CostGrid(coarse.data, grid.resolution_m, grid.origin_x_m, grid.origin_y_m, detail)
        self._last = (grid, cell, cleared)
        return cleared

    def _cleared(self, grid: CostGrid, x_m: float, y_m: float) -> CostGrid:
        """``grid`` with the cells under the footprint at (x_m, y_m) set to 0 (a read-only copy
        without a detail), or ``grid`` itself when none of them is above 0."""
        rows, cols, under = grid.cells_within(x_m, y_m, self.radius_m)
        if not np.any(grid.data[rows, cols][under] > 0):
            return grid
        data = grid.data.copy()
        data[rows, cols][under] = 0
        data.flags.writeable = False
        return CostGrid(data, grid.resolution_m, grid.origin_x_m, grid.origin_y_m)
