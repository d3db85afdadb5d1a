"""The mission area that plans stay in: the world's extent, the mission's fence and keep-out zones.

A mission fences its plans with any of three ``planner`` settings, on every backend:

- ``geofence_m``: a box ``(x_min, x_max, y_min, y_max)``;
- ``geofence_polygon_m``: a simple polygon, its vertices ``[[x, y], ...]`` in order (either turn);
- ``keepout_zones_m``: polygons that plans stay out of (as Nav2's keep-out filter).

A costmap cell is fenced (lethal to the search) when its centre lies outside the box, outside
the polygon or inside a keep-out zone, or closer to the polygon's or a zone's edge than half the
robot's width (``robot.width_m / 2``, 0.265 m): the body stays out of a zone, and inside the
polygon, as the robot drives along an edge. The local controller sees the same fenced cells in
its window (:class:`~m4bt.planning.controller.LocalController`), as lethal cells that its
obstacle estimate erodes back to the zone's edge, so that no arc, turn on the spot or recovery
move takes the body's rectangle into a zone (as Nav2's keep-out filter acts on both costmaps).
All coordinates are metres in the map frame.

Kept apart from :mod:`m4bt.planning.service`, which needs the search and its compiled kernels,
so that a mission's validation checks the fence without loading them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from m4bt.config import ConfigError, M4Config
from m4bt.types import CostGrid

Bounds = tuple[float, float, float, float]
"""An axis-aligned area: (x_min, x_max, y_min, y_max) in metres, map frame."""
Point = tuple[float, float]
"""(x, y) in metres, map frame."""
Polygon = tuple[Point, ...]
"""A simple polygon's vertices in order; the last joins the first."""
Segment = tuple[Point, Point]
"""A polygon's edge: its two vertices."""

MAX_POLYGON_VERTICES = 256
"""Vertices a fence or a keep-out zone may have: each costs the fence's mask a pass over the grid."""
MAX_KEEPOUT_ZONES = 64
"""Keep-out zones a mission may give."""


@dataclass(frozen=True)
class MissionArea:
    """Where plans may go: inside ``box_m`` (the robot's centre) and ``polygon_m`` (either None:
    no such limit), and outside every polygon of ``keepouts_m``, the robot's centre at least
    ``margin_m`` inside the polygon and away from each zone (half the robot's width, so that its
    body stays out as it drives along an edge)."""

    box_m: Bounds | None = None
    polygon_m: Polygon | None = None
    keepouts_m: tuple[Polygon, ...] = ()
    margin_m: float = 0.0

    def why_fenced(self, x_m: float, y_m: float) -> str | None:
        """Why plans may not reach the point (x, y) in metres, or None when they may."""
        xs, ys = np.array([[x_m]]), np.array([[y_m]])
        if self.box_m is not None and self._outside_box(self.box_m, xs, ys)[0, 0]:
            return f"it lies outside the box {list(self.box_m)} (x_min, x_max, y_min, y_max)"
        if self.polygon_m is not None and not self._inside_fence(self.polygon_m, xs, ys)[0, 0]:
            return f"it lies outside planner.geofence_polygon_m, or within {self.margin_m:g} m of its edge"
        for index, zone in enumerate(self.keepouts_m):
            if self._in_zone(zone, xs, ys)[0, 0]:
                return f"it lies in planner.keepout_zones_m[{index}], or within {self.margin_m:g} m of it"
        return None

    def fenced_cells(self, grid: CostGrid) -> npt.NDArray[np.bool_]:
        """(rows, cols) bool: the cells of ``grid`` whose centre lies where plans may not go."""
        return self.fenced_block(grid, 0, 0, grid.shape)

    def fenced_block(
        self, grid: CostGrid, row0: int, col0: int, shape: tuple[int, int]
    ) -> npt.NDArray[np.bool_]:
        """``shape`` bool: the fenced cells of the block of ``grid``'s lattice whose cell (0, 0) is
        the grid's (``row0``, ``col0``); the block may reach beyond the grid (the controller's
        window round a robot near its edge)."""
        rows, cols = shape
        centre_x = grid.origin_x_m + (col0 + np.arange(cols) + 0.5) * grid.resolution_m
        centre_y = grid.origin_y_m + (row0 + np.arange(rows) + 0.5) * grid.resolution_m
        return self._fenced(centre_x[None, :], centre_y[:, None])

    def _fenced(self, xs: npt.NDArray[np.float64], ys: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
        """Fenced points of the grid that ``xs`` (1, cols) and ``ys`` (rows, 1) span."""
        shape = (ys.shape[0], xs.shape[1])
        outside = np.zeros(shape, dtype=bool)
        if self.box_m is not None:
            outside |= self._outside_box(self.box_m, xs, ys)
        if self.polygon_m is not None:
            outside |= ~self._inside_fence(self.polygon_m, xs, ys)
        for zone in self.keepouts_m:
            outside |= self._in_zone(zone, xs, ys)
        return outside

    @staticmethod
    def _outside_box(
        box_m: Bounds, xs: npt.NDArray[np.float64], ys: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.bool_]:
        """Points of the grid that ``xs`` (1, cols) and ``ys`` (rows, 1) span outside ``box_m``."""
        x_min, x_max, y_min, y_max = box_m
        return ((ys < y_min) | (ys > y_max)) | ((xs < x_min) | (xs > x_max))

    def _inside_fence(
        self, polygon: Polygon, xs: npt.NDArray[np.float64], ys: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.bool_]:
        """Points inside ``polygon`` and at least ``margin_m`` from its edges."""
        near = _edges_near(polygon, xs, ys, self.margin_m)
        return inside_polygon(polygon, xs, ys) & ~self._within_margin(near, xs, ys)

    def _in_zone(
        self, polygon: Polygon, xs: npt.NDArray[np.float64], ys: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.bool_]:
        """Points inside ``polygon`` or within ``margin_m`` of its edges."""
        near = _edges_near(polygon, xs, ys, self.margin_m)
        return inside_polygon(polygon, xs, ys) | self._within_margin(near, xs, ys)

    def _within_margin(
        self, segments: list[Segment], xs: npt.NDArray[np.float64], ys: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.bool_]:
        """Points closer than ``margin_m`` to one of ``segments``: the edges that
        :func:`_edges_near` found can be that close (the controller asks for a small window every
        step, and most edges lie far from it)."""
        if self.margin_m <= 0 or not segments:
            return np.zeros((ys.shape[0], xs.shape[1]), dtype=bool)
        return _segment_distance_m(segments, xs, ys) < self.margin_m


def inside_polygon(
    polygon: Polygon, xs: npt.NDArray[np.float64], ys: npt.NDArray[np.float64]
) -> npt.NDArray[np.bool_]:
    """Whether each point of the grid that ``xs`` (1, cols) and ``ys`` (rows, 1) span lies inside
    ``polygon``, by the even-odd rule (a ray towards +x crosses its edges an odd number of times)."""
    inside = np.zeros((ys.shape[0], xs.shape[1]), dtype=bool)
    vertices = np.asarray(polygon, dtype=np.float64)
    for (x0, y0), (x1, y1) in zip(vertices, np.roll(vertices, -1, axis=0), strict=True):
        if y0 == y1:
            continue  # a horizontal edge: the ray runs along it or misses it
        spans = (y0 > ys) != (y1 > ys)  # (rows, 1): the edge straddles the row's height
        crossing_x = x0 + (ys - y0) * (x1 - x0) / (y1 - y0)
        inside ^= spans & (xs < crossing_x)
    return inside


def edge_distance_m(
    polygon: Polygon, xs: npt.NDArray[np.float64], ys: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """Distance (m) from each point of the grid that ``xs`` (1, cols) and ``ys`` (rows, 1) span to
    the nearest edge of ``polygon``."""
    return _segment_distance_m(_edges(polygon), xs, ys)


def _edges(polygon: Polygon) -> list[Segment]:
    """The polygon's edges, the last joining the last vertex to the first."""
    return list(zip(polygon, (*polygon[1:], polygon[0]), strict=True))


def _edges_near(
    polygon: Polygon, xs: npt.NDArray[np.float64], ys: npt.NDArray[np.float64], reach_m: float
) -> list[Segment]:
    """The edges whose bounding box, grown by ``reach_m``, meets the bounding box of the points of
    the grid that ``xs`` (1, cols) and ``ys`` (rows, 1) span; every other edge is farther than
    ``reach_m`` from all of the points."""
    x_low, x_high = float(xs.min()) - reach_m, float(xs.max()) + reach_m
    y_low, y_high = float(ys.min()) - reach_m, float(ys.max()) + reach_m
    return [
        (a, b)
        for a, b in _edges(polygon)
        if min(a[0], b[0]) <= x_high
        and max(a[0], b[0]) >= x_low
        and min(a[1], b[1]) <= y_high
        and max(a[1], b[1]) >= y_low
    ]


def _segment_distance_m(
    segments: list[Segment], xs: npt.NDArray[np.float64], ys: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """Distance (m) from each point of the grid that ``xs`` and ``ys`` span to the nearest segment."""
    nearest = np.full((ys.shape[0], xs.shape[1]), np.inf)
    for (x0, y0), (x1, y1) in segments:
        dx, dy = x1 - x0, y1 - y0
        along = np.clip(((xs - x0) * dx + (ys - y0) * dy) / (dx * dx + dy * dy), 0.0, 1.0)
        np.minimum(nearest, np.hypot(xs - (x0 + along * dx), ys - (y0 + along * dy)), out=nearest)
    return nearest


def polygon_problem(polygon: Polygon) -> str | None:
    """Why ``polygon`` cannot fence plans (too few or too many vertices, no area, edges that
    cross), or None when it is a simple polygon."""
    if len(polygon) < 3:
        return f"a polygon needs at least 3 vertices, found {len(polygon)}"
    if len(polygon) > MAX_POLYGON_VERTICES:
        return f"{len(polygon)} vertices; at most {MAX_POLYGON_VERTICES}"
    following = (*polygon[1:], polygon[0])
    count = len(polygon)
    for i in range(count):
        for j in range(i + 1, count):
            if j == i + 1 or (i == 0 and j == count - 1):
                continue  # neighbouring edges share a vertex
            if _segments_meet(polygon[i], following[i], polygon[j], following[j]):
                return f"edges {i + 1} and {j + 1} cross: the vertices must go round the polygon once"
    twice_area_m2 = sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(polygon, following, strict=True))
    if twice_area_m2 == 0.0:
        return "the polygon has no area"
    return None


def _segments_meet(a0: Point, a1: Point, b0: Point, b1: Point) -> bool:
    """Whether the closed segments a0-a1 and b0-b1 share a point."""

    def turn(p: Point, q: Point, r: Point) -> float:
        """Twice the signed area of the triangle p, q, r (positive when it turns left)."""
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    def within(p: Point, q: Point, r: Point) -> bool:
        """Whether r, on the line through p and q, lies between them."""
        return min(p[0], q[0]) <= r[0] <= max(p[0], q[0]) and min(p[1], q[1]) <= r[1] <= max(p[1], q[1])

    d1, d2, d3, d4 = turn(b0, b1, a0), turn(b0, b1, a1), turn(a0, a1, b0), turn(a0, a1, b1)
    if 0.0 not in (d1, d2, d3, d4):
        return (d1 > 0) != (d2 > 0) and (d3 > 0) != (d4 > 0)
    return (
        (d1 == 0 and within(b0, b1, a0))
        or (d2 == 0 and within(b0, b1, a1))
        or (d3 == 0 and within(a0, a1, b0))
        or (d4 == 0 and within(a0, a1, b1))
    )


@dataclass(frozen=True)
class FenceProblem:
    """Why a fence setting cannot fence plans: the ``planner`` field, the keep-out zone's index
    when it is one zone's problem, and the message."""

    field: str
    zone: int | None
    message: str


def fence_problems(config: M4Config) -> list[FenceProblem]:
    """Each reason that the mission's fence settings cannot fence plans."""
    planner = config.planner
    problems = []
    fence = planner.geofence_m
    if fence and (len(fence) != 4 or not (fence[0] < fence[1] and fence[2] < fence[3])):
        message = (
            f"'planner.geofence_m': expected (x_min, x_max, y_min, y_max) with x_min < x_max and "
            f"y_min < y_max, found {list(fence)}"
        )
        problems.append(FenceProblem("geofence_m", None, message))
    if planner.geofence_polygon_m and (problem := polygon_problem(planner.geofence_polygon_m)):
        problems.append(FenceProblem("geofence_polygon_m", None, f"'planner.geofence_polygon_m': {problem}"))
    zones = planner.keepout_zones_m
    if len(zones) > MAX_KEEPOUT_ZONES:
        message = f"'planner.keepout_zones_m': {len(zones)} zones; at most {MAX_KEEPOUT_ZONES}"
        problems.append(FenceProblem("keepout_zones_m", None, message))
    else:
        for index, zone in enumerate(zones):
            if problem := polygon_problem(zone):
                message = f"'planner.keepout_zones_m[{index}]': {problem}"
                problems.append(FenceProblem("keepout_zones_m", index, message))
    return problems


def mission_area(config: M4Config, world_m: Bounds | None = None) -> MissionArea | None:
    """The area plans must stay in: the mission's fence settings with ``planner.geofence_m``
    narrowed to ``world_m`` (the world's extent, when the backend knows it); None when nothing
    fences. Raises ConfigError for settings that cannot fence (:func:`fence_problems`)."""
    problems = fence_problems(config)
    if problems:
        raise ConfigError(problems[0].message)
    planner = config.planner
    box_m: Bounds | None = world_m
    if planner.geofence_m:
        x_min, x_max, y_min, y_max = planner.geofence_m
        box_m = (x_min, x_max, y_min, y_max)
        if world_m is not None:
            world_x_min, world_x_max, world_y_min, world_y_max = world_m
            box_m = (
                max(x_min, world_x_min),
                min(x_max, world_x_max),
                max(y_min, world_y_min),
                min(y_max, world_y_max),
            )
    margin_m = config.robot.width_m / 2.0
    area = MissionArea(box_m, planner.geofence_polygon_m or None, planner.keepout_zones_m, margin_m)
    return area if area.box_m or area.polygon_m or area.keepouts_m else None


def fenced(grid: CostGrid, cells: npt.NDArray[np.bool_], fence_cost: int) -> CostGrid:
    """``grid`` (a copy) with the ``cells`` (a mask of its shape, as
    :meth:`MissionArea.fenced_cells` gives) set to ``fence_cost``."""
    data = grid.data.copy()
    data[cells] = fence_cost
    return CostGrid(data, grid.resolution_m, grid.origin_x_m, grid.origin_y_m)
