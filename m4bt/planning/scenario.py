"""Offline planning scenarios: a costmap painted from a readable YAML description of shapes.

A scenario file gives the map (``resolution_m``, ``origin_xy``, ``size_m``, ``floor_cost``),
the ``start_xy`` and ``goal_xy``, the ``terrain_weight`` to plan with, optionally the
``thesis`` figures it reproduces, and a list of ``shapes``. Each shape is a ``rectangle``
(``min_xy``, ``max_xy``) or a ``disc`` (``centre_xy``, ``radius_m``) with a ``cost`` (0..100,
100 lethal), a ``name``, and optionally a soft border: ``edge_m`` wide, of cost ``edge_cost``
(the gradient that the traversability network leaves around an object). A cell takes the
highest cost of every shape and border whose area holds its centre, so the order of the
shapes does not matter. Files are read with the safe, bounded loader of tree files; a bad file raises
:class:`ScenarioError` naming the file and the key.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from m4bt.config import EnergyConfig, PlannerConfig
from m4bt.planning.astar import GroundPlanner
from m4bt.planning.energy import COST_MAX
from m4bt.tree.errors import TreeLoadError
from m4bt.tree.yaml_source import load_yaml_file
from m4bt.types import CostGrid, PlanResult

MAX_SCENARIO_CELLS = 16_000_000
"""The largest costmap a scenario file may paint, in cells."""


class ScenarioError(ValueError):
    """A scenario file is malformed; the message names the file and the key."""


@dataclass(frozen=True)
class Shape:
    """One painted object of a scenario (see the module docstring)."""

    name: str
    kind: str
    """'rectangle' or 'disc'."""
    cost: int
    corners_xy: tuple[tuple[float, float], ...]
    """A rectangle's (min_xy, max_xy); a disc's (centre_xy,)."""
    radius_m: float = 0.0
    """A disc's radius."""
    edge_m: float = 0.0
    edge_cost: int = 0


@dataclass(frozen=True)
class Scenario:
    """A planning scenario: its costmap, start, goal and terrain weight."""

    name: str
    description: str
    grid: CostGrid
    start_xy: tuple[float, float]
    goal_xy: tuple[float, float]
    terrain_weight: float
    shapes: tuple[Shape, ...]
    thesis: dict[str, float] = field(default_factory=dict)
    """The thesis's figures for this scenario (lengths in m, terrain costs), when it has them."""


def _number(raw: Any, where: str) -> float:
    if isinstance(raw, bool) or not isinstance(raw, int | float):
        raise ScenarioError(f"{where}: expected a number, found {raw!r}")
    return float(raw)


def _pair(raw: Any, where: str) -> tuple[float, float]:
    if not isinstance(raw, list | tuple) or len(raw) != 2:
        raise ScenarioError(f"{where}: expected [x, y], found {raw!r}")
    return _number(raw[0], where), _number(raw[1], where)


def _cost(raw: Any, where: str) -> int:
    if isinstance(raw, bool) or not isinstance(raw, int) or not 0 <= raw <= COST_MAX:
        raise ScenarioError(f"{where}: expected an integer cost in 0..{COST_MAX}, found {raw!r}")
    return raw


def _require(mapping: dict[str, Any], key: str, where: str) -> Any:
    if key not in mapping:
        raise ScenarioError(f"{where}: missing key '{key}'")
    return mapping[key]


SHAPE_PARAMS = {"rectangle": ("min_xy", "max_xy"), "disc": ("centre_xy", "radius_m")}


def _shape(raw: Any, where: str) -> Shape:
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}: expected a mapping, found {raw!r}")
    kind = _require(raw, "kind", where)
    if kind not in SHAPE_PARAMS:
        raise ScenarioError(f"{where}.kind: expected one of {sorted(SHAPE_PARAMS)}, found {kind!r}")
    allowed = {"kind", "name", "cost", "edge_m", "edge_cost", *SHAPE_PARAMS[kind]}
    unknown = sorted(set(raw) - allowed)
    if unknown:
        raise ScenarioError(f"{where}: unknown key '{unknown[0]}' for a {kind}")
    corners = tuple(
        _pair(_require(raw, key, where), f"{where}.{key}")
        for key in SHAPE_PARAMS[kind][:2]
        if key.endswith("_xy")
    )
    radius = _number(_require(raw, "radius_m", where), f"{where}.radius_m") if kind == "disc" else 0.0
    if kind == "rectangle" and not (corners[0][0] < corners[1][0] and corners[0][1] < corners[1][1]):
        raise ScenarioError(f"{where}: min_xy must lie below and left of max_xy")
    if kind == "disc" and not radius > 0:
        raise ScenarioError(f"{where}.radius_m: must be positive")
    return Shape(
        name=str(raw.get("name", kind)),
        kind=kind,
        cost=_cost(_require(raw, "cost", where), f"{where}.cost"),
        corners_xy=corners,
        radius_m=radius,
        edge_m=_number(raw.get("edge_m", 0.0), f"{where}.edge_m"),
        edge_cost=_cost(raw.get("edge_cost", 0), f"{where}.edge_cost"),
    )


def _distance_outside(shape: Shape, x: npt.NDArray[np.float64], y: npt.NDArray[np.float64]) -> npt.NDArray:
    """Distance (m) from each point to the shape (0 inside)."""
    if shape.kind == "rectangle":
        (x0, y0), (x1, y1) = shape.corners_xy
        dx = np.maximum(np.maximum(x0 - x, x - x1), 0.0)
        dy = np.maximum(np.maximum(y0 - y, y - y1), 0.0)
        return np.hypot(dx, dy)
    ((cx, cy),) = shape.corners_xy
    return np.maximum(np.hypot(x - cx, y - cy) - shape.radius_m, 0.0)


def paint(
    grid_shape: tuple[int, int],
    resolution_m: float,
    origin_xy: tuple[float, float],
    floor_cost: int,
    shapes: tuple[Shape, ...],
) -> npt.NDArray[np.int8]:
    """The int8 costmap (rows, cols) of ``shapes`` on a floor of ``floor_cost``."""
    rows, cols = grid_shape
    x = origin_xy[0] + (np.arange(cols) + 0.5) * resolution_m
    y = origin_xy[1] + (np.arange(rows) + 0.5) * resolution_m
    xx, yy = np.meshgrid(x, y)
    cost = np.full(grid_shape, floor_cost, dtype=np.int16)
    for shape in shapes:
        distance = _distance_outside(shape, xx, yy)
        cost = np.maximum(cost, np.where(distance == 0.0, shape.cost, 0))
        if shape.edge_m > 0:
            cost = np.maximum(
                cost, np.where((distance > 0.0) & (distance <= shape.edge_m), shape.edge_cost, 0)
            )
    return cost.astype(np.int8)


def load_scenario(path: str | Path) -> Scenario:
    """Read and paint the scenario file ``path``; raises ScenarioError for a malformed file."""
    path = Path(path)
    try:
        raw = load_yaml_file(path, what="scenario file")  # safe, and within the size and alias limits
    except TreeLoadError as error:
        raise ScenarioError(str(error)) from None
    where = str(path)
    resolution = _number(_require(raw, "resolution_m", where), f"{where}: resolution_m")
    width, height = _pair(_require(raw, "size_m", where), f"{where}: size_m")
    if not (resolution > 0 and width > 0 and height > 0):
        raise ScenarioError(f"{where}: resolution_m and size_m must be positive")
    origin = _pair(_require(raw, "origin_xy", where), f"{where}: origin_xy")
    shapes_raw = _require(raw, "shapes", where)
    if not isinstance(shapes_raw, list):
        raise ScenarioError(f"{where}: shapes: expected a list")
    shapes = tuple(_shape(s, f"{where}: shapes[{i}]") for i, s in enumerate(shapes_raw))
    grid_shape = (round(height / resolution), round(width / resolution))
    if grid_shape[0] * grid_shape[1] > MAX_SCENARIO_CELLS:
        raise ScenarioError(
            f"{where}: a {grid_shape[1]} x {grid_shape[0]} grid: at most {MAX_SCENARIO_CELLS} cells"
        )
    floor_cost = _cost(raw.get("floor_cost", 0), f"{where}: floor_cost")
    data = paint(grid_shape, resolution, origin, floor_cost, shapes)
    thesis_raw = raw.get("thesis", {})
    if not isinstance(thesis_raw, dict):
        raise ScenarioError(f"{where}: thesis: expected a mapping")
    return Scenario(
        name=str(raw.get("name", path.stem)),
        description=str(raw.get("description", "")).strip(),
        grid=CostGrid(data, resolution, origin[0], origin[1]),
        start_xy=_pair(_require(raw, "start_xy", where), f"{where}: start_xy"),
        goal_xy=_pair(_require(raw, "goal_xy", where), f"{where}: goal_xy"),
        terrain_weight=_number(_require(raw, "terrain_weight", where), f"{where}: terrain_weight"),
        shapes=shapes,
        thesis={str(k): _number(v, f"{where}: thesis.{k}") for k, v in thesis_raw.items()},
    )


@dataclass(frozen=True)
class PlannerComparison:
    """The thesis's table for one scenario: occupancy-only A* against the energy-aware one."""

    occupancy: PlanResult
    """Planned with w_t = 0: every passable cell costs the same per metre."""
    aware: PlanResult
    """Planned with the scenario's terrain weight."""

    @property
    def distance_increase_pct(self) -> float:
        return 100.0 * (self.aware.length_m / self.occupancy.length_m - 1.0)

    @property
    def terrain_cost_reduction_pct(self) -> float:
        return 100.0 * (1.0 - self.aware.terrain_cost / self.occupancy.terrain_cost)

    def figures(self) -> dict[str, float]:
        """The comparison as plain numbers (for JSON)."""
        return {
            "occupancy_length_m": self.occupancy.length_m,
            "occupancy_terrain_cost": self.occupancy.terrain_cost,
            "aware_length_m": self.aware.length_m,
            "aware_terrain_cost": self.aware.terrain_cost,
            "distance_increase_pct": self.distance_increase_pct,
            "terrain_cost_reduction_pct": self.terrain_cost_reduction_pct,
        }


def compare_planners(scenario: Scenario, planner: PlannerConfig, energy: EnergyConfig) -> PlannerComparison:
    """Plan ``scenario`` occupancy-only (w_t = 0) and energy-aware (its own w_t)."""
    plans = [
        GroundPlanner(planner, dataclasses.replace(energy, terrain_weight=weight)).plan(
            scenario.grid, scenario.start_xy, scenario.goal_xy
        )
        for weight in (0.0, scenario.terrain_weight)
    ]
    return PlannerComparison(occupancy=plans[0], aware=plans[1])
