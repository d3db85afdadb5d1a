"""Planning: A* speed and exactness, the textbook baseline, the controller step, the thesis's table.

Figures (one JSON object with ``--json``):

- ``astar_cross_ms``: median time of a >= 100 m plan across the 1000 x 1000 bench costmap
  (random smooth terrain and box obstacles, see :func:`bench_costmap`), pruning included. The
  A* figures are first plans (``incremental_replanning`` off: a planner asked again for the
  same goal would replan).
- ``astar_cross_cpu_ms``: the same in process CPU time (a check on machine load).
- ``astar_cross_inflated_ms``: the cross plan with 0.4 m obstacle inflation (the simulated
  missions' setting), the spread over the whole grid included.
- ``astar_20m_ms``: the same for a 20 m start-goal distance.
- ``textbook_ms`` / ``speedup``: the thesis's algorithm written plainly in Python (heapq, the
  path carried in each queue entry, Euclidean heuristic in metres) on the 20 m case.
- ``optimality_max_rel_err``: the largest relative difference between the planner's cell
  path cost and a scipy Dijkstra on the same graph, over random maps.
- ``replan_ms``: median replan at ``replan_rate_hz`` while a simulated robot drives the first
  10 m of the crossing case at ``REPLAN_SPEED_MPS``, with the map updating around it (see
  :func:`replan_figures`); ``replan_fresh_ms`` the same plans by a fresh A* each time, and
  ``replan_optimality_max_rel_err`` the largest relative difference between the replanned and
  the fresh cell-path costs over the drive.
- ``controller_step_ms``: median LocalController.compute on the bench costmap.
- ``scenario1`` / ``scenario2``: the thesis's table (occupancy-only vs energy-aware A*).
- ``first_call_compile_s`` / ``first_call_cached_s``: a fresh interpreter's import and first
  plan with an empty numba cache, and again with the cache that the first run left.

``--plot PATH`` also renders both scenarios (costmap, both paths) into a PNG.
"""

from __future__ import annotations

import argparse
import dataclasses
import heapq
import itertools
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import numpy.typing as npt
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from benchmarks.common import median_ms
from m4bt.config import ControllerConfig, CostmapConfig, DriveConfig, EnergyConfig, PlannerConfig
from m4bt.planning.astar import GroundPlanner
from m4bt.planning.controller import LocalController
from m4bt.planning.energy import cell_codes, cost_table, drive_energy_per_m
from m4bt.planning.scenario import PlannerComparison, Scenario, compare_planners, load_scenario
from m4bt.types import CostGrid, Pose2D, Twist2D

DATA_DIR = Path(__file__).parent / "data"
SCENARIO_FILES = ("planning_scenario1.yaml", "planning_scenario2.yaml")
CROSS_CASE = ((-45.0, -45.0), (45.0, 40.0))
"""Start and goal (m) of the crossing plan: 124 m apart."""
SHORT_CASE = ((-10.0, -5.0), (6.0, 7.0))
"""Start and goal (m) of the 20 m plan."""
REPLAN_DRIVE_M = 10.0
REPLAN_SPEED_MPS = 0.5
REPLAN_CROP_M = 3.0
"""Side of the square around the robot that each map update rewrites (the costmap's crop)."""
REPLAN_OBSTACLES = 12
"""Boxes on the way that the map only learns when the robot comes near."""


def bench_costmap(seed: int) -> CostGrid:
    """The bench costmap: the thesis's 100 m x 100 m map at 0.1 m, with random terrain and obstacles.

    Terrain: white noise smoothed over 0.8 m, scaled and clipped so that about a third of
    the cells cost 1..90 (mean about 28) and the rest is free floor; then 600 boxes of 0.3 to
    3 m a side are lethal (about 14 % of the map). The start and goal of both cases are kept free.
    """
    costmap = CostmapConfig()
    cells = round(costmap.size_m / costmap.resolution_m)
    rng = np.random.default_rng(seed)
    noise = ndimage.gaussian_filter(rng.standard_normal((cells, cells)), sigma=8.0)
    noise /= noise.std()
    data = np.clip((noise - 0.25) * 40.0, 0, 90).astype(np.int8)
    corners = rng.integers(0, cells, size=(600, 2))
    sizes = rng.integers(3, 30, size=(600, 2))
    for (row, col), (height, width) in zip(corners, sizes, strict=True):
        data[row : row + height, col : col + width] = 100
    grid = CostGrid(data, costmap.resolution_m, costmap.origin_x_m, costmap.origin_y_m)
    for point in (*CROSS_CASE, *SHORT_CASE):
        row, col = grid.world_to_cell(*point)
        data[row - 3 : row + 4, col - 3 : col + 4] = 0
    return grid


def textbook_astar(
    grid: CostGrid,
    start_xy: tuple[float, float],
    goal_xy: tuple[float, float],
    planner: PlannerConfig,
    energy: EnergyConfig,
) -> tuple[list[tuple[int, int]], float]:
    """The thesis's A* written plainly: heapq, the path in each queue entry, Euclidean heuristic.

    Same graph and edge costs as :class:`GroundPlanner` (8-connected, no corner cutting,
    the mean of both cells' energy per metre); the heuristic is the Euclidean distance in
    metres, as the thesis states it. Returns the cell path and its cost (J); ([], inf) if none.
    """
    codes, _ = cell_codes(grid)
    cost = cost_table(planner)[codes].tolist()
    rows, cols = codes.shape
    c_d = drive_energy_per_m(energy)
    res = grid.resolution_m
    start, goal = grid.world_to_cell(*start_xy), grid.world_to_cell(*goal_xy)

    def heuristic(cell: tuple[int, int]) -> float:
        return math.hypot(cell[0] - goal[0], cell[1] - goal[1]) * res

    best_g = {start: 0.0}
    closed: set[tuple[int, int]] = set()
    queue = [(heuristic(start), 0.0, start, [start])]
    while queue:
        _, g, cell, path = heapq.heappop(queue)
        if cell == goal:
            return path, g
        if cell in closed:
            continue
        closed.add(cell)
        row, col = cell
        here = cost[row][col]
        for d_row in (-1, 0, 1):
            for d_col in (-1, 0, 1):
                nxt = (row + d_row, col + d_col)
                if nxt == cell or not (0 <= nxt[0] < rows and 0 <= nxt[1] < cols) or nxt in closed:
                    continue
                there = cost[nxt[0]][nxt[1]]
                if there < 0 or (d_row and d_col and (cost[row][nxt[1]] < 0 or cost[nxt[0]][col] < 0)):
                    continue
                step = (
                    res * math.hypot(d_row, d_col) * c_d * (1 + energy.terrain_weight * (here + there) / 200)
                )
                g_next = g + step
                if g_next < best_g.get(nxt, math.inf):
                    best_g[nxt] = g_next
                    heapq.heappush(queue, (g_next + heuristic(nxt), g_next, nxt, [*path, nxt]))
    return [], math.inf


def _advance(waypoints: npt.NDArray[np.float64], distance_m: float) -> tuple[float, float]:
    """The point ``distance_m`` along the polyline ``waypoints`` (its end when shorter)."""
    for a, b in itertools.pairwise(waypoints):
        step = math.dist(a, b)
        if step >= distance_m:
            t = distance_m / step
            return float(a[0] + t * (b[0] - a[0])), float(a[1] + t * (b[1] - a[1]))
        distance_m -= step
    return float(waypoints[-1][0]), float(waypoints[-1][1])


def load_kernels(planner: GroundPlanner) -> None:
    """Plan twice on a small grid (A*, then the kept search), so that numba's cache is loaded
    and no timed plan or time budget pays for it."""
    warm = CostGrid(np.zeros((20, 20), dtype=np.int8), 0.1, 0.0, 0.0)
    for _ in range(2):
        planner.plan(warm, (0.05, 0.05), (1.85, 1.25))


def replan_figures(
    grid: CostGrid, planner: PlannerConfig, energy: EnergyConfig, seed: int
) -> dict[str, float | int]:
    """A robot drives 10 m of the crossing case, replanning at ``replan_rate_hz``.

    The world is the bench costmap plus ``REPLAN_OBSTACLES`` boxes near the straight line
    from the start, 2 to 12 m out, which the robot's map does not hold at first. Before each replan the
    map takes the world inside the ``REPLAN_CROP_M`` square around the robot, with a new
    +-3 jitter on every terrain cost there (as the costmap's updates from the CNN); then the
    robot moves along the new plan by speed / rate. The incremental planner (the default
    configuration) is timed; a fresh A* (``incremental_replanning`` off) is timed on the same
    grids, and both are checked without pruning against each other.
    """
    rng = np.random.default_rng(seed + 1)
    world = np.array(grid.data, copy=True)
    known = world.copy()
    (start_x, start_y), goal = CROSS_CASE
    length_m = math.dist((start_x, start_y), goal)
    for fraction in np.linspace(2.0, 12.0, REPLAN_OBSTACLES) / length_m:
        x = start_x + fraction * (goal[0] - start_x) + rng.uniform(-1.0, 1.0)
        y = start_y + fraction * (goal[1] - start_y) + rng.uniform(-1.0, 1.0)
        row, col = grid.world_to_cell(x, y)
        world[row - 4 : row + 4, col - 4 : col + 4] = 100
    goal_row, goal_col = grid.world_to_cell(*goal)
    world[goal_row - 3 : goal_row + 4, goal_col - 3 : goal_col + 4] = 0
    fresh_config = dataclasses.replace(planner, incremental_replanning=False)
    timed = GroundPlanner(planner, energy)
    load_kernels(timed)
    fresh = GroundPlanner(fresh_config, energy)
    checked = GroundPlanner(dataclasses.replace(planner, prune_path=False), energy)
    reference = GroundPlanner(dataclasses.replace(fresh_config, prune_path=False), energy)
    half = round(REPLAN_CROP_M / grid.resolution_m) // 2
    robot = (start_x, start_y)
    step_m = REPLAN_SPEED_MPS / planner.replan_rate_hz
    replan_ms: list[float] = []
    fresh_ms: list[float] = []
    expansions: list[int] = []
    worst = 0.0
    driven_m = 0.0
    while driven_m < REPLAN_DRIVE_M:
        row, col = grid.world_to_cell(*robot)
        window = (slice(max(row - half, 0), row + half), slice(max(col - half, 0), col + half))
        patch = world[window].astype(np.int16)
        terrain = (patch > 0) & (patch < 100)
        jitter = rng.integers(-3, 4, size=patch.shape)
        known[window] = np.where(terrain, np.clip(patch + jitter, 1, 99), patch).astype(np.int8)
        current = CostGrid(known.copy(), grid.resolution_m, grid.origin_x_m, grid.origin_y_m)
        started = time.perf_counter()
        plan = timed.plan(current, robot, goal)
        replan_ms.append((time.perf_counter() - started) * 1e3)
        started = time.perf_counter()
        fresh.plan(current, robot, goal)
        fresh_ms.append((time.perf_counter() - started) * 1e3)
        incremental_cells = checked.plan(current, robot, goal)
        fresh_cells = reference.plan(current, robot, goal)
        if not (plan.found and incremental_cells.found and fresh_cells.found):
            raise RuntimeError(f"replan drive lost its path: {plan.reason}, {fresh_cells.reason}")
        worst = max(worst, abs(incremental_cells.energy_j - fresh_cells.energy_j) / fresh_cells.energy_j)
        expansions.append(plan.expansions)
        robot = _advance(plan.waypoints, step_m)
        driven_m += step_m
    # The first plan is a fresh A* and the second starts the kept search: the rest are replans.
    return {
        "replan_ms": round(statistics.median(replan_ms[2:]), 3),
        "replan_p95_ms": round(float(np.percentile(replan_ms[2:], 95)), 3),
        "replan_first_ms": round(replan_ms[0], 2),
        "replan_start_search_ms": round(replan_ms[1], 2),
        "replan_fresh_ms": round(statistics.median(fresh_ms[2:]), 3),
        "replan_expansions_median": int(statistics.median(expansions[2:])),
        "replan_plans": len(replan_ms),
        "replan_optimality_max_rel_err": worst,
    }


def dijkstra_reference(
    data: npt.NDArray[np.int8], planner: PlannerConfig, energy: EnergyConfig, resolution_m: float, start: int
) -> npt.NDArray[np.float64]:
    """Cost (J) from flat cell ``start`` to every cell: scipy Dijkstra on the planner's graph, built apart."""
    cost = cost_table(planner)[data.view(np.uint8)]
    rows, cols = data.shape
    per_m = drive_energy_per_m(energy) * (1 + energy.terrain_weight * cost / 100)
    sources, targets, weights = [], [], []
    for d_row, d_col in [(0, 1), (1, 0), (1, 1), (1, -1)]:
        rr, cc = np.mgrid[0 : rows - d_row, max(0, -d_col) : cols - max(0, d_col)]
        rr, cc = rr.ravel(), cc.ravel()
        nr, nc = rr + d_row, cc + d_col
        ok = (cost[rr, cc] >= 0) & (cost[nr, nc] >= 0)
        if d_row and d_col:
            ok &= (cost[rr, nc] >= 0) & (cost[nr, cc] >= 0)
        w = resolution_m * math.hypot(d_row, d_col) * 0.5 * (per_m[rr, cc] + per_m[nr, nc])
        a, b = rr[ok] * cols + cc[ok], nr[ok] * cols + nc[ok]
        sources += [a, b]
        targets += [b, a]
        weights += [w[ok], w[ok]]
    matrix = coo_matrix(
        (np.concatenate(weights), (np.concatenate(sources), np.concatenate(targets))),
        shape=(rows * cols,) * 2,
    ).tocsr()
    return np.asarray(dijkstra(matrix, directed=True, indices=start))


def optimality_max_rel_err(maps: int, seed: int) -> float:
    """Largest |A* - Dijkstra| / Dijkstra over ``maps`` random small maps with a path."""
    rng = np.random.default_rng(seed)
    planner = dataclasses.replace(PlannerConfig(), prune_path=False)
    worst = 0.0
    for _ in range(maps):
        rows, cols = rng.integers(20, 60, size=2)
        data = rng.integers(0, 100, size=(rows, cols)).astype(np.int8)
        data[rng.random((rows, cols)) < 0.25] = 100
        energy = dataclasses.replace(EnergyConfig(), terrain_weight=float(rng.choice([0.0, 8.0, 20.0])))
        free = np.flatnonzero(data < 100)
        start, goal = (int(i) for i in rng.choice(free, size=2, replace=False))
        grid = CostGrid(data, 0.1, 0.0, 0.0)
        expected = dijkstra_reference(data, planner, energy, grid.resolution_m, start)[goal]
        result = GroundPlanner(planner, energy).plan(
            grid, grid.cell_to_world(*divmod(start, cols)), grid.cell_to_world(*divmod(goal, cols))
        )
        if result.found and math.isfinite(expected):
            worst = max(worst, abs(result.energy_j - expected) / expected)
        elif result.found != math.isfinite(expected):
            return math.inf
    return worst


FIRST_CALL = """
import time
started = time.perf_counter()
import numpy as np
from m4bt.config import EnergyConfig, PlannerConfig
from m4bt.planning.astar import GroundPlanner
from m4bt.types import CostGrid
grid = CostGrid(np.zeros((20, 20), dtype=np.int8), 0.1, 0.0, 0.0)
assert GroundPlanner(PlannerConfig(), EnergyConfig()).plan(grid, (0.05, 0.05), (1.85, 1.25)).found
print(time.perf_counter() - started)
"""


def first_call_seconds() -> tuple[float, float]:
    """(cold, cached): import + first plan in a fresh interpreter, without and with numba's cache."""
    repo = str(Path(__file__).resolve().parent.parent)
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONPATH": repo}
        times = [
            float(
                subprocess.run(
                    [sys.executable, "-c", FIRST_CALL], env=env, check=True, capture_output=True, text=True
                ).stdout
            )
            for _ in range(2)
        ]
    return times[0], times[1]


def median_cpu_ms(function: Callable[[], object], repeats: int) -> float:
    """Median process CPU time of ``function()`` in ms: less sensitive than wall time to other load."""
    samples = []
    for _ in range(repeats):
        started = time.process_time()
        function()
        samples.append((time.process_time() - started) * 1e3)
    return statistics.median(samples)


def controller_step_ms(grid: CostGrid, path: npt.NDArray[np.float64], repeats: int) -> float:
    """Median LocalController.compute on ``grid``, the robot at the path's start heading along it."""
    controller = LocalController(ControllerConfig(), DriveConfig())
    heading = math.atan2(*(path[1] - path[0])[::-1])
    pose = Pose2D(float(path[0, 0]), float(path[0, 1]), heading)
    return median_ms(lambda: controller.compute(pose, Twist2D(0.1, 0.0), path, grid, 0.0), repeats)


def plot_scenarios(scenarios: list[Scenario], comparisons: list[PlannerComparison], path: str) -> None:
    """Render each scenario's costmap with the occupancy-only and the energy-aware path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, len(scenarios), figsize=(7.5 * len(scenarios), 5.6), squeeze=False)
    for axis, scenario, comparison in zip(axes[0], scenarios, comparisons, strict=True):
        grid = scenario.grid
        rows, cols = grid.shape
        extent = (
            grid.origin_x_m,
            grid.origin_x_m + cols * grid.resolution_m,
            grid.origin_y_m,
            grid.origin_y_m + rows * grid.resolution_m,
        )
        image = axis.imshow(grid.data, origin="lower", extent=extent, cmap="magma_r", vmin=0, vmax=100)
        for plan, colour, label in (
            (comparison.occupancy, "tab:blue", "occupancy-only A*"),
            (comparison.aware, "tab:green", f"energy-aware A* (w_t = {scenario.terrain_weight:g})"),
        ):
            axis.plot(
                *plan.waypoints.T,
                "-o",
                color=colour,
                lw=2,
                ms=3,
                label=f"{label}: {plan.length_m:.2f} m, terrain cost {plan.terrain_cost:.2f}",
            )
        for shape in scenario.shapes:
            centre = np.mean(shape.corners_xy, axis=0)
            axis.annotate(
                shape.name,
                centre,
                ha="center",
                va="center",
                fontsize=7,
                bbox={"boxstyle": "round", "facecolor": "white", "alpha": 0.7, "linewidth": 0},
            )
        axis.plot(*scenario.start_xy, "k^", ms=9, label="start")
        axis.plot(*scenario.goal_xy, "k*", ms=12, label="goal")
        axis.set_title(
            f"{scenario.name}: +{comparison.distance_increase_pct:.1f} % distance, "
            f"-{comparison.terrain_cost_reduction_pct:.1f} % terrain cost"
        )
        axis.set_xlabel("x (m)")
        axis.set_ylabel("y (m)")
        axis.legend(loc="upper left", fontsize=8)
        figure.colorbar(image, ax=axis, label="cost (0..100; 100 lethal)", shrink=0.8)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--repeats", type=int, default=7, help="timed runs per A* figure (median)")
    parser.add_argument("--textbook-repeats", type=int, default=1, help="timed runs of the textbook A*")
    parser.add_argument("--maps", type=int, default=100, help="random maps for optimality_max_rel_err")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bench costmap and the random maps")
    parser.add_argument(
        "--plot",
        metavar="PNG",
        nargs="?",
        const="planning_scenarios.png",
        default=None,
        help="also render both scenarios into PNG (default planning_scenarios.png)",
    )


def run(args: argparse.Namespace) -> dict[str, object]:
    planner = PlannerConfig()
    energy = EnergyConfig()
    compile_cold_s, compile_cached_s = first_call_seconds()
    grid = bench_costmap(args.seed)
    load_kernels(GroundPlanner(planner, energy))
    # The A* figures time first plans: a planner asked again for the same goal would replan.
    first_plans = dataclasses.replace(planner, incremental_replanning=False)
    ground = GroundPlanner(first_plans, energy)
    cross = ground.plan(grid, *CROSS_CASE)
    short = ground.plan(grid, *SHORT_CASE)
    if not (cross.found and short.found):
        raise RuntimeError(f"bench costmap has no path: cross {cross.reason}, 20 m {short.reason}")
    astar_cross_ms = median_ms(lambda: ground.plan(grid, *CROSS_CASE), args.repeats)
    astar_20m_ms = median_ms(lambda: ground.plan(grid, *SHORT_CASE), args.repeats)
    astar_cross_cpu_ms = median_cpu_ms(lambda: ground.plan(grid, *CROSS_CASE), args.repeats)
    inflated = GroundPlanner(dataclasses.replace(first_plans, inflation_radius_m=0.4), energy)
    astar_cross_inflated_ms = median_ms(lambda: inflated.plan(grid, *CROSS_CASE), args.repeats)
    textbook_samples, textbook_cost = [], math.inf
    for _ in range(args.textbook_repeats):
        started = time.perf_counter()
        _, textbook_cost = textbook_astar(grid, *SHORT_CASE, planner, energy)
        textbook_samples.append((time.perf_counter() - started) * 1e3)
    textbook_ms = statistics.median(textbook_samples)
    unpruned = GroundPlanner(dataclasses.replace(planner, prune_path=False), energy).plan(grid, *SHORT_CASE)
    scenarios = [load_scenario(DATA_DIR / name) for name in SCENARIO_FILES]
    comparisons = [compare_planners(scenario, planner, energy) for scenario in scenarios]
    if args.plot:
        plot_scenarios(scenarios, comparisons, args.plot)
    data = np.asarray(grid.data)
    figures: dict[str, object] = {
        "astar_cross_ms": astar_cross_ms,
        "astar_cross_cpu_ms": astar_cross_cpu_ms,
        "astar_cross_length_m": cross.length_m,
        "astar_cross_expansions": cross.expansions,
        "astar_cross_inflated_ms": astar_cross_inflated_ms,
        "astar_20m_ms": astar_20m_ms,
        "astar_20m_length_m": short.length_m,
        "astar_20m_expansions": short.expansions,
        "textbook_ms": textbook_ms,
        "speedup": textbook_ms / astar_20m_ms,
        "textbook_cost_rel_diff": abs(textbook_cost - unpruned.energy_j) / unpruned.energy_j,
        "optimality_max_rel_err": optimality_max_rel_err(args.maps, args.seed),
        **replan_figures(grid, planner, energy, args.seed),
        "controller_step_ms": controller_step_ms(grid, short.waypoints, repeats=200),
        "first_call_compile_s": compile_cold_s,
        "first_call_cached_s": compile_cached_s,
        "bench_map_terrain_fraction": float(np.mean((data > 0) & (data < 100))),
        "bench_map_lethal_fraction": float(np.mean(data >= 100)),
    }
    for scenario, comparison in zip(scenarios, comparisons, strict=True):
        figures[scenario.name] = {**comparison.figures(), "thesis": scenario.thesis}
    if args.plot:
        figures["plot"] = str(Path(args.plot).resolve())
    return figures
