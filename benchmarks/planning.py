"""Planning: A* speed and exactness, the textbook baseline, the controller step, the thesis's table.

Figures (one JSON object with ``--json``):

- ``astar_cross_ms``: median time of a >= 100 m plan across the 1000 x 1000 bench costmap
  (random smooth terrain and box obstacles, see :func:`bench_costmap`), pruning included.
- ``astar_cross_cpu_ms``: the same in process CPU time (a check on machine load).
- ``astar_cross_inflated_ms``: the cross plan with 0.4 m obstacle inflation (the simulated
  missions' setting), the spread over the whole grid included.
- ``astar_20m_ms``: the same for a 20 m start-goal distance.
- ``textbook_ms`` / ``speedup``: the thesis's algorithm written plainly in Python (heapq, the
  path carried in each queue entry, Euclidean heuristic in metres) on the 20 m case.
- ``optimality_max_rel_err``: the largest relative difference between the planner's cell
  path cost and a scipy Dijkstra on the same graph, over random maps.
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
from m4bt.config import ControllerConfig, CostmapConfig, DriveConfig, EnergyConfig, M4Config, PlannerConfig
from m4bt.planning.astar import GroundPlanner
from m4bt.planning.controller import LocalController
from m4bt.planning.energy import cell_codes, cost_table, drive_energy_per_m
from m4bt.planning.scenario import PlannerComparison, Scenario, compare_planners, load_scenario
from m4bt.types import CostGrid, Pose2D, Twist2D
from m4bt.warmup import warm_up_kernels

DATA_DIR = Path(__file__).parent / "data"
SCENARIO_FILES = ("planning_scenario1.yaml", "planning_scenario2.yaml")
CROSS_CASE = ((-45.0, -45.0), (45.0, 40.0))
"""Start and goal (m) of the crossing plan: 124 m apart."""
SHORT_CASE = ((-10.0, -5.0), (6.0, 7.0))
"""Start and goal (m) of the 20 m plan."""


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
    warm_up_kernels(M4Config())  # compile before timing: the first plan would spend its budget compiling
    ground = GroundPlanner(planner, energy)
    cross = ground.plan(grid, *CROSS_CASE)
    short = ground.plan(grid, *SHORT_CASE)
    if not (cross.found and short.found):
        raise RuntimeError(f"bench costmap has no path: cross {cross.reason}, 20 m {short.reason}")
    astar_cross_ms = median_ms(lambda: ground.plan(grid, *CROSS_CASE), args.repeats)
    astar_20m_ms = median_ms(lambda: ground.plan(grid, *SHORT_CASE), args.repeats)
    astar_cross_cpu_ms = median_cpu_ms(lambda: ground.plan(grid, *CROSS_CASE), args.repeats)
    inflated = GroundPlanner(dataclasses.replace(planner, inflation_radius_m=0.4), energy)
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
