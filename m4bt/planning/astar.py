"""Energy-aware A* on the costmap, compiled with numba.

Graph: the grid's cells, 8-connected. A step between the centres of neighbouring cells a and
b costs ``step_m * (e(C_a) + e(C_b)) / 2`` joules (``m4bt.planning.energy``), the exact line
integral of the ground energy over the step. Impassable cells (lethal, invalid, unknown under
the 'lethal' policy) are never entered, and a diagonal step is allowed only when both cells
beside it are passable (no corner cutting, the same rule as the supercover lines of pruning).

Heuristic: the octile distance to the goal times the cheapest energy per metre on the map
(the floor). Every step costs at least the floor times its length, and the octile distance is
the shortest 8-connected distance, so the heuristic is admissible and consistent, and it is
the tightest of that form.

Open list: a bucket queue over f = g + h. With a consistent heuristic f never decreases along
the search, so buckets of width ``BUCKET_WIDTH_STEPS`` floor steps are emptied in order, in a
ring just wide enough for the largest f increase of one step; inside a bucket the newest entry
goes first (which dives towards the goal on open floor). Because entries of one bucket are not
taken in exact f order, a node may later be reached more cheaply; it is then queued and
expanded again (label correcting), and the search ends only when every bucket below the goal's
cost is empty. The result is exact, and the queue costs O(1) per operation instead of a heap's
O(log n): about three times faster on the 1000 x 1000 bench map.

Time budget: compiled code cannot call the injected :class:`~m4bt.clock.Clock`, so the search
runs in chunks of ``PlannerConfig.expansions_per_clock_check`` expansions. Its whole state
(g, parents, buckets) lives in numpy arrays owned by Python; between chunks Python reads the
clock and stops with TIMEOUT once ``timeout_s`` has passed. A chunk of the default size takes
about a millisecond, so the budget is kept to that precision.
"""

from __future__ import annotations

import math
from typing import TypeVar, cast

import numba
import numpy as np
import numpy.typing as npt

from m4bt.clock import Clock, WallClock
from m4bt.config import EnergyConfig, PlannerConfig
from m4bt.planning import dstar_lite, inflation, pruning, raster
from m4bt.planning import energy as energy_model
from m4bt.types import CostGrid, PlanResult, ReasonCode

SEARCHING, FOUND, EXHAUSTED, POOL_FULL = 0, 1, 2, 3
"""Status codes of one search chunk."""

BUCKET_WIDTH_STEPS = 0.25
"""Width of a bucket of the open list, in cheapest straight steps (f units of one floor cell)."""

INITIAL_POOL_FRACTION = 0.25
"""Queue entries allocated at first, per cell; the pool doubles when it runs out."""
MIN_POOL_ENTRIES = 16

# Slots of the search state that persists across chunks.
CURRENT_BUCKET, LIVE_ENTRIES, FREE_ENTRY, UNUSED_ENTRY, EXPANSIONS = range(5)


@numba.njit(cache=True, nogil=True)
def _floor_cost(codes: npt.NDArray[np.uint8], table: npt.NDArray[np.float64]) -> float:
    """Lowest effective cost of any passable cell (-1.0 when none is passable)."""
    lowest = math.inf
    for k in range(codes.shape[0]):
        cost = table[codes[k]]
        if 0.0 <= cost < lowest:
            lowest = cost
            if lowest == 0.0:
                break
    return lowest if lowest < math.inf else -1.0


@numba.njit(cache=True, nogil=True, inline="always")
def _octile(row: int, col: int, goal_row: int, goal_col: int) -> float:
    """Octile distance in cells between (row, col) and the goal."""
    d_row = abs(row - goal_row)
    d_col = abs(col - goal_col)
    return max(d_row, d_col) + (math.sqrt(2.0) - 1.0) * min(d_row, d_col)


@numba.njit(cache=True, nogil=True)
def _search_chunk(
    codes: npt.NDArray[np.uint8],
    table: npt.NDArray[np.float64],
    cols: int,
    start: int,
    goal: int,
    step_base_j: float,
    step_terrain_j: float,
    heuristic_j_per_cell: float,
    bucket_width_j: float,
    g: npt.NDArray[np.float64],
    parent: npt.NDArray[np.int32],
    seen: npt.NDArray[np.uint8],
    heads: npt.NDArray[np.int64],
    entry_node: npt.NDArray[np.int32],
    entry_g: npt.NDArray[np.float64],
    entry_next: npt.NDArray[np.int64],
    counters: npt.NDArray[np.int64],
    max_expansions: int,
) -> int:
    """Expand up to ``max_expansions`` nodes; return SEARCHING, FOUND, EXHAUSTED or POOL_FULL.

    ``codes`` is the flattened grid with a border of one impassable cell on every side
    (``cols`` columns, border included), so that neighbours need no bounds checks. A
    straight step between cells of costs a and b costs ``step_base_j + step_terrain_j *
    (a + b) / 2`` joules, a diagonal one sqrt(2) times that. ``g`` is valid where ``seen``.
    Bucket i (absolute) holds f in [f_start + i w, f_start + (i + 1) w) and lives in slot
    i % len(heads) as a linked list of entries (node, g at queueing, next). Entries come
    from a free list, then from the unused tail of the pool; POOL_FULL (fewer than 8 entries
    left) asks the caller to grow the pool and call again. ``counters`` holds the state
    named by the slot constants.
    """
    n_buckets = heads.shape[0]
    goal_row = goal // cols
    goal_col = goal - goal_row * cols
    start_row = start // cols
    f_start = heuristic_j_per_cell * _octile(start_row, start - start_row * cols, goal_row, goal_col)
    sqrt2 = math.sqrt(2.0)
    offsets = np.array([-cols - 1, -cols, -cols + 1, -1, 1, cols - 1, cols, cols + 1])
    row_steps = np.array([-1, -1, -1, 0, 0, 1, 1, 1])
    col_steps = np.array([-1, 0, 1, -1, 1, -1, 0, 1])
    current = counters[CURRENT_BUCKET]
    live = counters[LIVE_ENTRIES]
    free = counters[FREE_ENTRY]
    unused = counters[UNUSED_ENTRY]
    g_goal = g[goal] if seen[goal] else math.inf
    done = 0
    status = EXHAUSTED
    while live > 0:
        slot = current % n_buckets
        entry = heads[slot]
        if entry < 0:
            current += 1
            if f_start + current * bucket_width_j >= g_goal:
                break
            continue
        if done >= max_expansions:
            status = SEARCHING
            break
        if entry_node.shape[0] - live < 8:
            status = POOL_FULL  # entries that are not live are free or unused: too few for 8 neighbours
            break
        heads[slot] = entry_next[entry]
        node = entry_node[entry]
        g_here = entry_g[entry]
        entry_next[entry] = free
        free = entry
        live -= 1
        if g_here != g[node] or node == goal:
            continue  # superseded by a cheaper entry, or the goal itself
        row = node // cols
        col = node - row * cols
        if g_here + heuristic_j_per_cell * _octile(row, col, goal_row, goal_col) >= g_goal:
            continue  # cannot lead to a cheaper way to the goal
        done += 1
        cost_here = table[codes[node]]
        for k in range(8):
            neighbour = node + offsets[k]
            cost_there = table[codes[neighbour]]
            if cost_there < 0.0:
                continue
            step = step_base_j + step_terrain_j * 0.5 * (cost_here + cost_there)
            if row_steps[k] != 0 and col_steps[k] != 0:
                if table[codes[node + col_steps[k]]] < 0.0 or table[codes[node + row_steps[k] * cols]] < 0.0:
                    continue
                step *= sqrt2
            g_new = g_here + step
            if seen[neighbour] and g_new >= g[neighbour]:
                continue
            seen[neighbour] = 1
            g[neighbour] = g_new
            parent[neighbour] = node
            if neighbour == goal:
                g_goal = g_new
            f = g_new + heuristic_j_per_cell * _octile(
                row + row_steps[k], col + col_steps[k], goal_row, goal_col
            )
            bucket = max(int((f - f_start) / bucket_width_j), current)
            if free >= 0:
                new_entry = free
                free = entry_next[free]
            else:
                new_entry = unused
                unused += 1
            entry_node[new_entry] = neighbour
            entry_g[new_entry] = g_new
            entry_next[new_entry] = heads[bucket % n_buckets]
            heads[bucket % n_buckets] = new_entry
            live += 1
    counters[CURRENT_BUCKET] = current
    counters[LIVE_ENTRIES] = live
    counters[FREE_ENTRY] = free
    counters[UNUSED_ENTRY] = unused
    counters[EXPANSIONS] += done
    if status == EXHAUSTED and g_goal < math.inf:
        return FOUND
    return status


@numba.njit(cache=True, nogil=True)
def _trace(parent: npt.NDArray[np.int32], start: int, goal: int, cols: int) -> npt.NDArray[np.int64]:
    """(M, 2) cells (row, col) of the unpadded grid from start to goal, following ``parent``.

    Node indices are those of the padded grid of ``cols`` columns (border included).
    """
    count = 1
    node = goal
    while node != start:
        node = parent[node]
        count += 1
    cells = np.empty((count, 2), dtype=np.int64)
    node = goal
    for k in range(count - 1, -1, -1):
        cells[k, 0] = node // cols - 1
        cells[k, 1] = node - (node // cols) * cols - 1
        if k > 0:
            node = parent[node]
    return cells


Scalar = TypeVar("Scalar", bound=np.generic)


def _doubled(array: npt.NDArray[Scalar]) -> npt.NDArray[Scalar]:
    """``array`` followed by as many uninitialised entries."""
    return cast("npt.NDArray[Scalar]", np.concatenate((array, np.empty_like(array))))


EMPTY_WAYPOINTS = np.zeros((0, 2), dtype=np.float64)
EMPTY_CELLS = np.zeros((0, 2), dtype=np.int64)


class GroundPlanner:
    """Energy-aware A* on a :class:`~m4bt.types.CostGrid`; see the module docstring.

    ``plan`` never raises for a bad start or goal, a missing path or a timeout: the result's
    ``reason`` says what happened. It raises ValueError only for a malformed grid (not 2-D,
    empty, non-numeric, bad resolution or origin). One instance may be used from one thread
    at a time; the compiled search releases the GIL.
    """

    def __init__(self, planner: PlannerConfig, energy: EnergyConfig, clock: Clock | None = None) -> None:
        self._planner = planner
        self._energy = energy
        self._clock: Clock = clock if clock is not None else WallClock()
        self._table = energy_model.cost_table(planner)
        self._profiles: dict[float, npt.NDArray[np.uint8]] = {}
        self._last_search: tuple[object, ...] | None = None
        """Goal and grid geometry of the last plan: a second plan with the same one replans."""
        self._incremental: dstar_lite.DStarLiteState | None = None
        self._incremental_key: tuple[object, ...] | None = None

    def plan(self, grid: CostGrid, start_xy: tuple[float, float], goal_xy: tuple[float, float]) -> PlanResult:
        """Cheapest ground path from ``start_xy`` to ``goal_xy`` (world metres) on ``grid``.

        The waypoints run from the centre of the start cell to the centre of the goal cell
        (pruned unless ``prune_path`` is off); ``cells`` holds the unpruned A* cells.
        """
        started_s = self._clock.now()
        measured_codes, invalid = energy_model.cell_codes(grid)
        codes2d = inflation.inflate_codes(measured_codes, self._table, self._profile(grid.resolution_m))
        rows, cols = codes2d.shape

        def failed(reason: ReasonCode, expansions: int = 0) -> PlanResult:
            return PlanResult(
                reason=reason,
                waypoints=EMPTY_WAYPOINTS,
                expansions=expansions,
                planning_time_s=self._clock.now() - started_s,
                invalid_cells=invalid,
            )

        start = self._cell_of(grid, start_xy)
        if start is None:
            return failed(ReasonCode.START_OUT_OF_MAP)
        goal = self._cell_of(grid, goal_xy)
        if goal is None:
            return failed(ReasonCode.GOAL_OUT_OF_MAP)
        if self._table[codes2d[start]] < 0:
            return failed(ReasonCode.START_LETHAL)
        if self._table[codes2d[goal]] < 0:
            snapped = self._snap_goal(grid, codes2d, goal)
            if snapped is None:
                return failed(ReasonCode.GOAL_LETHAL)
            goal = snapped

        if start == goal:
            return self._result(
                grid, codes2d, measured_codes, np.array([start], dtype=np.int64), 0, started_s, invalid
            )

        floor_cost = _floor_cost(codes2d.ravel(), self._table)
        c_d = energy_model.drive_energy_per_m(self._energy)
        step_base_j = c_d * grid.resolution_m
        step_terrain_j = step_base_j * self._energy.terrain_weight / energy_model.COST_MAX
        heuristic = step_base_j + step_terrain_j * floor_cost
        bucket_width_j = BUCKET_WIDTH_STEPS * heuristic
        # The largest f increase of one step: the dearest diagonal step plus the heuristic's change.
        largest_step_j = math.sqrt(2.0) * (
            step_base_j + step_terrain_j * float(self._table.max()) + heuristic
        )
        heads = np.full(math.ceil(largest_step_j / bucket_width_j) + 2, -1, dtype=np.int64)

        padded = np.full((rows + 2, cols + 2), energy_model.INVALID_CODE, dtype=np.uint8)
        padded[1:-1, 1:-1] = codes2d
        padded_cols = cols + 2
        codes = padded.ravel()
        start_index = (start[0] + 1) * padded_cols + start[1] + 1
        goal_index = (goal[0] + 1) * padded_cols + goal[1] + 1

        search = (goal_index, rows, cols, grid.resolution_m, grid.origin_x_m, grid.origin_y_m)
        if self._planner.incremental_replanning and search == self._last_search:
            replanned = self._replan(
                grid, codes2d, measured_codes, codes, search, (start_index, goal_index), started_s, invalid
            )
            if replanned is not None:
                return replanned
        self._last_search = search

        n = codes.shape[0]
        g = np.empty(n, dtype=np.float64)
        parent = np.empty(n, dtype=np.int32)
        seen = np.zeros(n, dtype=np.uint8)
        capacity = max(round(n * INITIAL_POOL_FRACTION), MIN_POOL_ENTRIES)
        entry_node = np.empty(capacity, dtype=np.int32)
        entry_g = np.empty(capacity, dtype=np.float64)
        entry_next = np.empty(capacity, dtype=np.int64)
        g[start_index], seen[start_index] = 0.0, 1
        entry_node[0], entry_g[0], entry_next[0], heads[0] = start_index, 0.0, -1, 0
        counters = np.zeros(5, dtype=np.int64)
        counters[LIVE_ENTRIES], counters[FREE_ENTRY], counters[UNUSED_ENTRY] = 1, -1, 1

        while True:
            status = _search_chunk(
                codes,
                self._table,
                padded_cols,
                start_index,
                goal_index,
                step_base_j,
                step_terrain_j,
                heuristic,
                bucket_width_j,
                g,
                parent,
                seen,
                heads,
                entry_node,
                entry_g,
                entry_next,
                counters,
                self._planner.expansions_per_clock_check,
            )
            expansions = int(counters[EXPANSIONS])
            if status == FOUND:
                break
            if status == EXHAUSTED:
                return failed(ReasonCode.NO_PATH, expansions)
            if status == POOL_FULL:
                entry_node, entry_g, entry_next = (
                    _doubled(entry_node),
                    _doubled(entry_g),
                    _doubled(entry_next),
                )
            elif self._clock.now() - started_s > self._planner.timeout_s:
                return failed(ReasonCode.TIMEOUT, expansions)

        cells = _trace(parent, start_index, goal_index, padded_cols)
        return self._result(grid, codes2d, measured_codes, cells, expansions, started_s, invalid)

    def _replan(
        self,
        grid: CostGrid,
        codes2d: npt.NDArray[np.uint8],
        measured_codes: npt.NDArray[np.uint8],
        codes: npt.NDArray[np.uint8],
        search: tuple[object, ...],
        start_goal: tuple[int, int],
        started_s: float,
        invalid: int,
    ) -> PlanResult | None:
        """The same goal again: repair the kept D* Lite search, or start it on the first replan.

        The search may use half of ``timeout_s``; one that is not done by then is kept to go on
        at the next plan, and this one returns None (the caller runs the A* instead).
        """
        start_index, goal_index = start_goal
        state = self._incremental
        if state is None or self._incremental_key != search:
            step_base_j = energy_model.drive_energy_per_m(self._energy) * grid.resolution_m
            step_terrain_j = step_base_j * self._energy.terrain_weight / energy_model.COST_MAX
            state = dstar_lite.DStarLiteState(
                codes,
                self._table,
                codes2d.shape[1] + 2,
                goal_index,
                start_index,
                step_base_j,
                step_terrain_j,
            )
            self._incremental, self._incremental_key = state, search
        else:
            state.move_start(start_index)
            state.update_codes(codes)
        expansions = 0
        while True:
            status, done = state.search(self._planner.expansions_per_clock_check)
            expansions += done
            if status != dstar_lite.SEARCHING:
                break
            if self._clock.now() - started_s > 0.5 * self._planner.timeout_s:
                return None
        if status == dstar_lite.EXHAUSTED:
            return self._failed(ReasonCode.NO_PATH, expansions, started_s, invalid)
        cells = state.cells()
        if len(cells) == 0:
            # The walk met cells the repair left inconsistent: the A* answers, and the next
            # replan starts a fresh search rather than repair this one again.
            self._incremental = None
            return None
        return self._result(grid, codes2d, measured_codes, cells, expansions, started_s, invalid)

    def _failed(self, reason: ReasonCode, expansions: int, started_s: float, invalid: int) -> PlanResult:
        return PlanResult(
            reason=reason,
            waypoints=EMPTY_WAYPOINTS,
            expansions=expansions,
            planning_time_s=self._clock.now() - started_s,
            invalid_cells=invalid,
        )

    def _profile(self, resolution_m: float) -> npt.NDArray[np.uint8]:
        """The inflation profile for grids of this resolution (computed once)."""
        if resolution_m not in self._profiles:
            self._profiles[resolution_m] = inflation.inflation_profile(self._planner, resolution_m)
        return self._profiles[resolution_m]

    def _cell_of(self, grid: CostGrid, point_xy: tuple[float, float]) -> tuple[int, int] | None:
        """(row, col) of the cell holding ``point_xy``; None when outside or not two finite numbers."""
        try:
            x, y = (float(v) for v in point_xy)
        except (TypeError, ValueError):
            return None
        if not (math.isfinite(x) and math.isfinite(y)):
            return None
        cell = grid.world_to_cell(x, y)
        return cell if grid.contains_cell(*cell) else None

    def _snap_goal(
        self, grid: CostGrid, codes2d: npt.NDArray[np.uint8], goal: tuple[int, int]
    ) -> tuple[int, int] | None:
        """The passable cell nearest to ``goal`` within ``goal_snap_radius_m``, or None."""
        radius = int(self._planner.goal_snap_radius_m / grid.resolution_m)
        if radius <= 0:
            return None
        row_lo, col_lo = max(goal[0] - radius, 0), max(goal[1] - radius, 0)
        window = codes2d[row_lo : goal[0] + radius + 1, col_lo : goal[1] + radius + 1]
        d_rows, d_cols = np.mgrid[0 : window.shape[0], 0 : window.shape[1]]
        distance2 = (d_rows + row_lo - goal[0]) ** 2 + (d_cols + col_lo - goal[1]) ** 2
        candidates = (self._table[window] >= 0) & (distance2 <= radius * radius)
        if not candidates.any():
            return None
        best = np.argmin(np.where(candidates, distance2, np.iinfo(np.int64).max))
        r, c = np.unravel_index(best, window.shape)
        return int(r) + row_lo, int(c) + col_lo

    def _result(
        self,
        grid: CostGrid,
        codes2d: npt.NDArray[np.uint8],
        measured_codes: npt.NDArray[np.uint8],
        cells: npt.NDArray[np.int64],
        expansions: int,
        started_s: float,
        invalid: int,
    ) -> PlanResult:
        """A found result: prune the cells on the searched (inflated) codes, so that a shortcut
        does not cut back towards an obstacle, then measure the waypoints on the grid as it is."""
        centres_uv = cells[:, ::-1].astype(np.float64) + 0.5
        if self._planner.prune_path:
            keep = pruning.prune_indices(codes2d, self._table, centres_uv, self._energy.terrain_weight > 0)
            centres_uv = centres_uv[keep]
        metrics = energy_model.metrics_from_integrals(
            *raster.polyline_integral(measured_codes, self._table, centres_uv),
            resolution_m=grid.resolution_m,
            energy=self._energy,
        )
        waypoints = centres_uv * grid.resolution_m + np.array([grid.origin_x_m, grid.origin_y_m])
        return PlanResult(
            reason=ReasonCode.NONE,
            waypoints=waypoints,
            length_m=metrics.length_m,
            terrain_cost=metrics.terrain_cost,
            energy_j=metrics.energy_j,
            max_cost=metrics.max_cost,
            expansions=expansions,
            planning_time_s=self._clock.now() - started_s,
            cells=cells,
            invalid_cells=invalid,
        )
