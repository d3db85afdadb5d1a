"""Passages that the costmap's max-pooling closes and its fine detail shows open.

The perception writes each 0.1 m cell of the costmap as the highest cost of the 0.04 m cells of
its traversability layer that overlap it (:mod:`m4bt.perception.costmap`; the fine cells are the
costmap's ``detail``). That keeps the search on the safe side of every obstacle, but it also
closes a way whose free band for the robot's centre is narrower than about two coarse cells: each
coarse cell across the band holds a lethal fine cell at its edge, so all of them are lethal, and
the search finds no path where the controller, which checks the rectangle on the fine cells,
could drive.

:func:`open_passages` gives such cells back to the search: a lethal coarse cell takes the cost of
its cheapest fine cell when it holds the centre of a known fine cell below the controller's obstacle band
(``controller.obstacle_band_cost``, 33: T above 0.5, the labels' decision boundary, where the
robot centred there fits in any heading). Those are the cells the controller's obstacle estimate
leaves free; the path then runs through the centre of a coarse cell that holds one (at most half
a coarse cell's diagonal, 0.07 m, off it), and the controller drives the rectangle where it fits.
[!] Before the controller's estimate knew walls whose own cells the map has not judged
(:func:`m4bt.planning.footprint.obstacle_mask`, :mod:`m4bt.perception.steps`), the ways this
opens took the robot's corners into a wall of generated world 14 of the missions bench.

``planner.open_passages`` turns it on (the default); without a detail the costmap is searched
as it is."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from m4bt.types import CostGrid


def fine_cells_inside(
    coarse_origin_m: float,
    coarse_resolution_m: float,
    fine_origin_m: float,
    fine_resolution_m: float,
    index: npt.NDArray[np.int64],
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Along one axis, for coarse cell indices: the first fine cell whose centre lies in the coarse
    cell (in [lower edge, upper edge)), and how many fine centres do."""
    lower_m = coarse_origin_m + index * coarse_resolution_m
    first = np.ceil((lower_m - fine_origin_m) / fine_resolution_m - 0.5 - 1e-9).astype(np.int64)
    end = np.ceil((lower_m + coarse_resolution_m - fine_origin_m) / fine_resolution_m - 0.5 - 1e-9)
    return first, end.astype(np.int64) - first


def open_passages(grid: CostGrid, lethal_cost: int, band_cost: int) -> CostGrid:
    """``grid`` (a copy) in which each lethal cell (``lethal_cost`` .. 100) that holds the centre of a
    known fine cell of ``grid.detail`` below ``band_cost`` (the controller's obstacle band) takes
    the cost of the cheapest such cell; ``grid`` itself without a detail or when no cell opens.
    The detail is dropped from the result (it is the search's)."""
    detail = grid.detail
    if detail is None:
        return grid
    data = np.asarray(grid.data)
    rows, cols = _lethal_cells(data, lethal_cost)
    if len(rows) == 0:
        return grid
    fine = np.asarray(detail.data)
    first_row, row_count = fine_cells_inside(
        grid.origin_y_m, grid.resolution_m, detail.origin_y_m, detail.resolution_m, rows
    )
    first_col, col_count = fine_cells_inside(
        grid.origin_x_m, grid.resolution_m, detail.origin_x_m, detail.resolution_m, cols
    )
    taps = math.ceil(grid.resolution_m / detail.resolution_m) + 1
    cheapest = np.full(len(rows), band_cost, dtype=np.int16)
    for row_step in range(taps):
        for col_step in range(taps):
            fine_row, fine_col = first_row + row_step, first_col + col_step
            inside = (
                (row_step < row_count)
                & (col_step < col_count)
                & (fine_row >= 0)
                & (fine_row < fine.shape[0])
                & (fine_col >= 0)
                & (fine_col < fine.shape[1])
            )
            cost = fine[fine_row[inside], fine_col[inside]].astype(np.int16)
            cheapest[inside] = np.where(cost >= 0, np.minimum(cheapest[inside], cost), cheapest[inside])
    clear = cheapest < band_cost
    if not clear.any():
        return grid
    opened = data.copy()
    opened[rows[clear], cols[clear]] = cheapest[clear]
    return CostGrid(opened, grid.resolution_m, grid.origin_x_m, grid.origin_y_m)


def _lethal_cells(
    data: npt.NDArray[np.int8], lethal_cost: int
) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """Row and column indices of the cells of cost ``lethal_cost`` .. 100, found in the bounding box of
    the rows and columns that hold any (``np.nonzero`` over the whole 1000 x 1000 grid took twice as
    long as the mask)."""
    lethal = (data >= lethal_cost) & (data <= 100)
    used_rows = np.flatnonzero(lethal.any(axis=1))
    if len(used_rows) == 0:
        return used_rows, used_rows
    row0, row1 = int(used_rows[0]), int(used_rows[-1]) + 1
    used_cols = np.flatnonzero(lethal[row0:row1].any(axis=0))
    col0, col1 = int(used_cols[0]), int(used_cols[-1]) + 1
    rows, cols = np.nonzero(lethal[row0:row1, col0:col1])
    return rows + row0, cols + col0
