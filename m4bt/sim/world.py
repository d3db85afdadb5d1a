"""Simulated worlds: a height field with materials, described in YAML inside a mission.

A world is a :class:`~m4bt.sim.terrain.Terrain` (heights and materials on a grid) plus what
the simulated robot and the missions need to know about it: where the robot starts, which
cells it must never touch (:attr:`World.impassable`), and where its whole footprint fits on
safe ground (:attr:`World.free`). The format (``docs/simulator.md`` has the full reference)::

    world:
      preset: highbay            # optional: start from a named world (PRESETS)
      size_m: [15.0, 10.0]       # x, y extent; required without a preset
      resolution_m: 0.02         # height-field cell side (default 0.02)
      origin_m: [0.0, 0.0]       # world x, y of the lower-left corner (default 0, 0)
      start: {x: 1.5, y: 5.0, yaw_rad: 0.0}
      features:                  # placed by coordinates, applied in order
        - {type: box, x: 4.0, y: 5.0, length_m: 0.5, width_m: 0.5, height_m: 0.4}
        - {type: wall, x0: 0.0, y0: 9.9, x1: 15.0, y1: 9.9}
      generate:                  # random features drawn from a seed (WorldRecipe fields)
        seed: 7
        boxes: 6

Feature types are those of :data:`m4bt.sim.terrain.FEATURE_TYPES` (floor_noise, box, steps,
ramp, plank, rubble, cloth, gap) plus ``wall`` and ``table`` (:data:`FEATURE_TYPES`). Every
error names the file, line and column of the offending value (:class:`WorldError`).

Impassable cells are the two cells of every height change larger than the ground clearance
(``RobotConfig.ground_clearance_m``): vertical faces of boxes, walls, tall steps, ramp sides
and trench walls. The robot's rectangle already holds its wheels (its length is the wheelbase
plus a wheel radius at each end, its width the track plus a wheel width), so the cells are not
grown by a wheel radius as well: that counted a "contact" with the body still 0.1 m off a face,
and no gap 0.12 m wider than the robot could be driven without one. Gap cells are never free
(a start or a landing point must not lie in a trench).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from m4bt.config import M4Config, RobotConfig
from m4bt.sim.terrain import FEATURE_TYPES as TERRAIN_FEATURE_TYPES
from m4bt.sim.terrain import (
    Box,
    Cloth,
    Feature,
    FloatArray,
    FloorNoise,
    Gap,
    Material,
    Plank,
    Ramp,
    Rubble,
    Steps,
    Terrain,
    TerrainError,
)
from m4bt.tree.errors import Location, TreeError, TreeLoadError
from m4bt.tree.names import bounded_repr
from m4bt.tree.yaml_source import YamlList, YamlMap, load_yaml_file
from m4bt.types import Pose2D

DEFAULT_RESOLUTION_M = 0.02
"""Height-field cell side when a world file gives none: half an elevation-map cell, so that
edges stay sharp in the simulated scans."""

MAX_WORLD_CELLS = 16_000_000
"""The most height-field cells a world file may ask for (80 m x 80 m at 0.02 m; about 1 GB while
the world is built); the shipped worlds have under 400,000."""
MAX_WORLD_FEATURES = 10_000
"""The most features a world may list, and the most that ``generate:`` may draw."""
MAX_FEATURE_PARTS = 100_000
"""The largest ``count`` of one feature (stones of a rubble field, steps of a staircase)."""
GENERATE_COUNT_FIELDS = ("boxes", "tables", "walls", "cloths", "rubble", "ramps", "planks", "steps", "gaps")
"""The ``generate:`` fields that count features to draw."""
POSITIVE_SIZE_FIELDS = frozenset(
    {
        "length_m", "width_m", "height_m", "radius_m", "stone_size_m", "rise_m", "run_m",
        "thickness_m", "depth_m", "wavelength_m", "wrinkle_wavelength_m", "top_run_m",
    }
)  # fmt: skip
"""Feature fields that are sizes and must be > 0 (a zero or negative one would draw nothing)."""
NON_NEGATIVE_SIZE_FIELDS = frozenset({"top_length_m", "amplitude_m", "wrinkle_amplitude_m"})
"""Feature fields that are sizes and may be 0 but not negative."""


# --------------------------------------------------------------------------- errors


class WorldError(TreeLoadError):
    """A world description is wrong: ``errors`` lists every problem found, each as
    ``file:line:column: message``, as for tree and mission files."""

    @classmethod
    def at(
        cls, where: Location, message: str, *, expected: str = "", suggestions: Sequence[str] = ()
    ) -> WorldError:
        """A world error with one problem at ``where``."""
        return cls([TreeError.at(where, message, expected=expected, suggestions=suggestions)])

    @property
    def where(self) -> Location:
        """Location of the first problem."""
        return self.errors[0].location


def _loc_of(container: Any, key: Any, fallback: Location) -> Location:
    """Where ``container[key]`` is written, when the container knows it; else ``fallback``."""
    if isinstance(container, YamlMap) and key in container:
        return container.value_loc(key)
    if isinstance(container, YamlList) and isinstance(key, int):
        return container.item_loc(key)
    return _own_loc(container, fallback)


def _key_loc(container: Any, key: Any, fallback: Location) -> Location:
    """Where the key ``key`` of a mapping is written; else ``fallback``."""
    return container.key_loc(key) if isinstance(container, YamlMap) else _own_loc(container, fallback)


def _own_loc(value: Any, fallback: Location) -> Location:
    loc = getattr(value, "loc", None)
    return loc if isinstance(loc, Location) else fallback


def _number(value: Any, where: Location, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise WorldError.at(where, f"{what} must be a finite number, found {bounded_repr(value)}")
    return float(value)


def _pair(value: Any, where: Location, what: str) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise WorldError.at(
            where, f"{what} must be a list of two numbers [x, y], found {bounded_repr(value)}"
        )
    return (
        _number(value[0], _loc_of(value, 0, where), what),
        _number(value[1], _loc_of(value, 1, where), what),
    )


def _mapping(value: Any, where: Location, what: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise WorldError.at(
            where, f"{what} must be a mapping, found {type(value).__name__} {bounded_repr(value)}"
        )
    return value


def _unknown_keys(
    data: Mapping[str, Any], known: Sequence[str], where: Location, what: str
) -> list[TreeError]:
    """An error for each key of ``data`` that is not in ``known``, at the key."""
    return [
        TreeError.at(
            _key_loc(data, key, where),
            f"{what} has no key {bounded_repr(key)}",
            expected="one of " + ", ".join(known),
            suggestions=difflib.get_close_matches(str(key), known, n=3, cutoff=0.6),
        )
        for key in data
        if key not in known
    ]


def _check_keys(data: Mapping[str, Any], known: Sequence[str], where: Location, what: str) -> None:
    errors = _unknown_keys(data, known, where, what)
    if errors:
        raise WorldError(errors)


_T = typing.TypeVar("_T")


class _Problems:
    """Collects the errors of independent parts of a world, so that one run reports them all."""

    def __init__(self) -> None:
        self.errors: list[TreeError] = []

    def check(self, part: Callable[[], _T]) -> _T | None:
        """``part()``, or None after recording its :class:`WorldError`."""
        try:
            return part()
        except WorldError as error:
            self.errors += error.errors
            return None

    def raise_any(self) -> None:
        if self.errors:
            raise WorldError(self.errors)


# --------------------------------------------------------------------------- world-level features


@dataclass(frozen=True)
class Wall:
    """A straight wall from (x0, y0) to (x1, y1): a rigid block ``thickness_m`` thick."""

    kind: ClassVar[str] = "wall"
    x0: float
    y0: float
    x1: float
    y1: float
    thickness_m: float = 0.1
    height_m: float = 1.0

    def as_box(self) -> Box:
        length = math.hypot(self.x1 - self.x0, self.y1 - self.y0)
        return Box(
            x=(self.x0 + self.x1) / 2.0,
            y=(self.y0 + self.y1) / 2.0,
            length_m=length + self.thickness_m,
            width_m=self.thickness_m,
            height_m=self.height_m,
            yaw_rad=math.atan2(self.y1 - self.y0, self.x1 - self.x0),
        )

    def paint(
        self, height: FloatArray, material: npt.NDArray[np.uint8], x: FloatArray, y: FloatArray
    ) -> None:
        self.as_box().paint(height, material, x, y)


@dataclass(frozen=True)
class Table:
    """A table seen from above: a height field has no overhangs, so it is a solid block of the
    table top's height (the robot cannot drive under it; the LiDAR sees its top)."""

    kind: ClassVar[str] = "table"
    x: float
    y: float
    length_m: float = 1.5
    width_m: float = 0.75
    height_m: float = 0.75
    yaw_rad: float = 0.0

    def paint(
        self, height: FloatArray, material: npt.NDArray[np.uint8], x: FloatArray, y: FloatArray
    ) -> None:
        Box(self.x, self.y, self.length_m, self.width_m, self.height_m, self.yaw_rad).paint(
            height, material, x, y
        )


FEATURE_TYPES: dict[str, type[Any]] = {**TERRAIN_FEATURE_TYPES, Wall.kind: Wall, Table.kind: Table}
"""Every feature type a world file may name (``type:`` key of a feature entry)."""


def feature_from_yaml(entry: Any, where: Location) -> Feature:
    """Build one feature from a parsed YAML entry; errors point at the offending key or value."""
    data = _mapping(entry, where, "a feature")
    where = _own_loc(data, where)
    if "type" not in data:
        raise WorldError.at(where, f"a feature needs a 'type' (one of: {', '.join(FEATURE_TYPES)})")
    kind = data["type"]
    if not isinstance(kind, str) or kind not in FEATURE_TYPES:
        raise WorldError.at(
            _loc_of(data, "type", where),
            f"unknown feature type {bounded_repr(kind)} (known: {', '.join(FEATURE_TYPES)})",
            suggestions=difflib.get_close_matches(str(kind), FEATURE_TYPES, n=3, cutoff=0.6),
        )
    cls = FEATURE_TYPES[kind]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for key, value in data.items():
        if key == "type":
            continue
        value_where = _loc_of(data, key, where)
        if key not in fields:
            raise WorldError.at(
                _key_loc(data, key, where),
                f"feature {bounded_repr(kind)} has no field {bounded_repr(key)}",
                expected="one of " + ", ".join(fields),
                suggestions=difflib.get_close_matches(str(key), fields, n=3, cutoff=0.6),
            )
        if hints[key] is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise WorldError.at(
                    value_where, f"{kind}.{key} must be an integer, found {bounded_repr(value)}"
                )
            if key == "count" and not 1 <= value <= MAX_FEATURE_PARTS:
                raise WorldError.at(
                    value_where,
                    f"{kind}.count must be between 1 and {MAX_FEATURE_PARTS}, found {value}",
                )
            values[key] = value
        else:
            values[key] = _number(value, value_where, f"{kind}.{key}")
            if key in POSITIVE_SIZE_FIELDS and not values[key] > 0.0:
                raise WorldError.at(
                    value_where, f"{kind}.{key} must be a positive size in metres, found {values[key]:g}"
                )
            if key in NON_NEGATIVE_SIZE_FIELDS and values[key] < 0.0:
                raise WorldError.at(
                    value_where, f"{kind}.{key} must be a size >= 0 in metres, found {values[key]:g}"
                )
    missing = [name for name, f in fields.items() if f.default is dataclasses.MISSING and name not in values]
    if missing:
        raise WorldError.at(where, f"feature {bounded_repr(kind)} needs {', '.join(missing)}")
    feature: Feature = cls(**values)
    return feature


# --------------------------------------------------------------------------- generation


@dataclass(frozen=True)
class WorldRecipe:
    """How many features of each kind :func:`generate_features` draws, and their size ranges.

    (low, high) pairs are drawn uniformly; counts are exact. Features keep ``keep_clear_radius_m``
    (plus their own reach) away from every ``keep_clear`` point (start and goals) and
    ``margin_m`` inside the world's edge.
    """

    seed: int = 0
    boxes: int = 6
    box_size_m: tuple[float, float] = (0.3, 0.8)
    box_height_m: tuple[float, float] = (0.2, 0.6)
    tables: int = 0
    walls: int = 0
    wall_length_m: tuple[float, float] = (1.0, 3.0)
    cloths: int = 2
    cloth_size_m: tuple[float, float] = (0.8, 2.0)
    rubble: int = 1
    rubble_radius_m: tuple[float, float] = (0.4, 0.9)
    stone_size_m: tuple[float, float] = (0.04, 0.2)
    ramps: int = 1
    ramp_slope_rad: tuple[float, float] = (math.radians(8.0), math.radians(35.0))
    planks: int = 1
    plank_thickness_m: tuple[float, float] = (0.02, 0.08)
    steps: int = 1
    step_rise_m: tuple[float, float] = (0.05, 0.25)
    gaps: int = 0
    gap_width_m: tuple[float, float] = (0.1, 0.5)
    floor_noise_m: float = 0.002
    keep_clear: tuple[tuple[float, float], ...] = ()
    keep_clear_radius_m: float = 0.8
    margin_m: float = 0.5
    attempts: int = 50
    """Draws per feature before it is left out for lack of room."""


def generate_features(recipe: WorldRecipe, extent: tuple[float, float, float, float]) -> list[Feature]:
    """Draw the recipe's features inside ``extent`` (x_min, x_max, y_min, y_max); deterministic in
    ``recipe.seed``. A feature that finds no room in ``recipe.attempts`` draws is left out."""
    rng = np.random.default_rng(recipe.seed)
    x_min, x_max, y_min, y_max = extent
    clear = np.array(recipe.keep_clear, dtype=np.float64).reshape(-1, 2)

    def uniform(bounds: tuple[float, float]) -> float:
        return float(rng.uniform(bounds[0], bounds[1]))

    def place(reach_m: float) -> tuple[float, float, float] | None:
        """A centre and a yaw for a feature reaching ``reach_m`` from its centre, or None."""
        low_x, high_x = x_min + recipe.margin_m + reach_m, x_max - recipe.margin_m - reach_m
        low_y, high_y = y_min + recipe.margin_m + reach_m, y_max - recipe.margin_m - reach_m
        if low_x >= high_x or low_y >= high_y:
            return None
        for _ in range(recipe.attempts):
            x, y = float(rng.uniform(low_x, high_x)), float(rng.uniform(low_y, high_y))
            distances = np.hypot(clear[:, 0] - x, clear[:, 1] - y)
            if np.all(distances >= recipe.keep_clear_radius_m + reach_m):
                return x, y, float(rng.uniform(0.0, 2.0 * math.pi))
        return None

    def sub_seed() -> int:
        return int(rng.integers(0, 2**31 - 1))

    features: list[Feature] = [FloorNoise(recipe.floor_noise_m, 0.4, sub_seed())]
    for _ in range(recipe.gaps):
        length, width, depth = uniform((0.6, 2.0)), uniform(recipe.gap_width_m), uniform((0.2, 0.5))
        if spot := place(math.hypot(length, width) / 2.0):
            features.append(Gap(spot[0], spot[1], length, width, depth, spot[2]))
    for _ in range(recipe.ramps):
        length, width, top = uniform((0.6, 1.5)), uniform((0.6, 1.2)), uniform((0.0, 0.6))
        rise = length * math.tan(uniform(recipe.ramp_slope_rad))
        if spot := place(math.hypot(length + top, width / 2.0)):
            features.append(Ramp(spot[0], spot[1], spot[2], length, width, rise, top))
    for _ in range(recipe.steps):
        width, rise, run = uniform((0.6, 1.5)), uniform(recipe.step_rise_m), uniform((0.25, 0.45))
        count, top = int(rng.integers(1, 4)), uniform((0.3, 1.0))
        if spot := place(math.hypot((count - 1) * run + top, width / 2.0)):
            features.append(Steps(spot[0], spot[1], spot[2], width, rise, run, count, top))
    for _ in range(recipe.walls):
        length = uniform(recipe.wall_length_m)
        if spot := place(length / 2.0):
            dx, dy = 0.5 * length * math.cos(spot[2]), 0.5 * length * math.sin(spot[2])
            features.append(Wall(spot[0] - dx, spot[1] - dy, spot[0] + dx, spot[1] + dy))
    for _ in range(recipe.tables):
        if spot := place(math.hypot(1.5, 0.75) / 2.0):
            features.append(Table(spot[0], spot[1], yaw_rad=spot[2]))
    for _ in range(recipe.boxes):
        length, width = uniform(recipe.box_size_m), uniform(recipe.box_size_m)
        if spot := place(math.hypot(length, width) / 2.0):
            features.append(Box(spot[0], spot[1], length, width, uniform(recipe.box_height_m), spot[2]))
    for _ in range(recipe.planks):
        length, width, thickness = (
            uniform((0.8, 2.0)),
            uniform((0.15, 0.35)),
            uniform(recipe.plank_thickness_m),
        )
        if spot := place(math.hypot(length, width) / 2.0):
            features.append(Plank(spot[0], spot[1], spot[2], length, width, thickness))
    for _ in range(recipe.rubble):
        radius, size = uniform(recipe.rubble_radius_m), uniform(recipe.stone_size_m)
        stones = int(min(400.0, 2.0 * (radius / size) ** 2)) + 1
        if spot := place(radius):
            features.append(Rubble(spot[0], spot[1], radius, size, stones, sub_seed()))
    for _ in range(recipe.cloths):
        length, width = uniform(recipe.cloth_size_m), uniform(recipe.cloth_size_m)
        if spot := place(math.hypot(length, width) / 2.0):
            features.append(
                Cloth(
                    spot[0],
                    spot[1],
                    length,
                    width,
                    spot[2],
                    wrinkle_amplitude_m=uniform((0.01, 0.03)),
                    wrinkle_wavelength_m=uniform((0.1, 0.25)),
                    seed=sub_seed(),
                )
            )
    return features


def recipe_from_yaml(data: Any, where: Location) -> WorldRecipe:
    """A :class:`WorldRecipe` from the ``generate:`` mapping; unknown keys and wrong types are errors."""
    data = _mapping(data, where, "'generate'")
    where = _own_loc(data, where)
    fields = {f.name: f for f in dataclasses.fields(WorldRecipe)}
    hints = typing.get_type_hints(WorldRecipe)
    _check_keys(data, list(fields), where, "'generate'")
    values: dict[str, Any] = {}
    for key, value in data.items():
        value_where = _loc_of(data, key, where)
        hint = hints[key]
        if hint is int:
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise WorldError.at(
                    value_where, f"generate.{key} must be a whole number >= 0, found {bounded_repr(value)}"
                )
            if key != "seed" and value > MAX_WORLD_FEATURES:
                raise WorldError.at(
                    value_where, f"generate.{key} must be at most {MAX_WORLD_FEATURES}, found {value}"
                )
            values[key] = value
        elif hint is float:
            values[key] = _number(value, value_where, f"generate.{key}")
        elif key == "keep_clear":
            if not isinstance(value, list):
                raise WorldError.at(
                    value_where, f"generate.keep_clear must be a list of [x, y], found {bounded_repr(value)}"
                )
            values[key] = tuple(
                _pair(point, _loc_of(value, i, value_where), "a keep_clear point")
                for i, point in enumerate(value)
            )
        else:
            low, high = _pair(value, value_where, f"generate.{key}")
            if low > high:
                raise WorldError.at(value_where, f"generate.{key} must be [low, high] with low <= high")
            values[key] = (low, high)
    drawn = sum(values.get(key, getattr(WorldRecipe, key)) for key in GENERATE_COUNT_FIELDS)
    if drawn > MAX_WORLD_FEATURES:
        raise WorldError.at(
            where, f"'generate' asks for {drawn} features", expected=f"at most {MAX_WORLD_FEATURES} in all"
        )
    return WorldRecipe(**values)


# --------------------------------------------------------------------------- the world


@dataclass(frozen=True)
class WorldSpec:
    """A world before it is built: the grid, the features in order, and the start (if given)."""

    size_m: tuple[float, float]
    resolution_m: float = DEFAULT_RESOLUTION_M
    origin_m: tuple[float, float] = (0.0, 0.0)
    features: tuple[Feature, ...] = ()
    start: Pose2D | None = None
    name: str = "world"


@dataclass(frozen=True, eq=False)
class World:
    """A built world: terrain, start pose, and the masks the robot and the missions read.

    Masks share the terrain's grid (row = y, column = x from the lower-left corner).
    """

    terrain: Terrain
    start: Pose2D
    impassable: npt.NDArray[np.bool_]
    """The cells of every height change above the ground clearance: the robot's rectangle
    touching one is a lethal contact."""
    free: npt.NDArray[np.bool_]
    """Cells where the footprint fits in any heading: no impassable or gap cell within the
    footprint's circumradius, and the footprint inside the world."""
    footprint: RobotConfig
    clearance_m: float
    """The ground clearance the masks were made with (``RobotConfig.ground_clearance_m``)."""
    features: tuple[Feature, ...] = field(default=())
    name: str = "world"

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) in metres."""
        return self.terrain.extent_m

    def contains(self, x: float, y: float) -> bool:
        """True when the point (x, y) lies inside the world (a goal outside it is unreachable)."""
        x_min, x_max, y_min, y_max = self.extent_m
        return bool(x_min <= x < x_max and y_min <= y < y_max)

    def is_free(self, x: float, y: float) -> bool:
        """True when the robot, centred at (x, y) in any heading, stands on safe ground."""
        row, col, inside = self.terrain.cell_index(x, y)
        return bool(inside and self.free[row, col])

    def is_impassable(self, x: float, y: float) -> bool:
        """True when (x, y) is outside the world or on an impassable cell."""
        row, col, inside = self.terrain.cell_index(x, y)
        return bool(not inside or self.impassable[row, col])

    def nearest_free(
        self, x: float, y: float, floor_level_m: float | None = None
    ) -> tuple[float, float] | None:
        """Centre of the free cell nearest to (x, y), or None when no cell is free.

        With ``floor_level_m``, only free cells whose height lies within that much of the world's
        median height (its floor) count, so that the top of a large box is not chosen.
        """
        candidates = self.free
        if floor_level_m is not None:
            height = self.terrain.height_m
            candidates = candidates & (np.abs(height - np.median(height)) <= floor_level_m)
        rows, cols = np.nonzero(candidates)
        if rows.size == 0:
            return None
        xs, ys = self.terrain.cell_centres()
        k = int(np.argmin((xs[cols] - x) ** 2 + (ys[rows] - y) ** 2))
        return float(xs[cols[k]]), float(ys[rows[k]])

    def first_free_along(self, x0: float, y0: float, x1: float, y1: float) -> tuple[float, float] | None:
        """The first free point on the segment from (x0, y0) to (x1, y1) past its first non-free
        stretch (a landing point past a blockage); (x1, y1) itself when the segment never leaves
        free ground, None when no free point follows the blockage."""
        length = math.hypot(x1 - x0, y1 - y0)
        count = max(2, math.ceil(length / (0.5 * self.terrain.resolution_m)) + 1)
        t = np.linspace(0.0, 1.0, count)
        xs, ys = x0 + t * (x1 - x0), y0 + t * (y1 - y0)
        row, col, inside = self.terrain.cell_index(xs, ys)
        ok = inside & self.free[row, col]
        blocked = np.nonzero(~ok)[0]
        if blocked.size == 0:
            return (x1, y1)
        after = np.nonzero(ok[blocked[0] :])[0]
        if after.size == 0:
            return None
        k = blocked[0] + int(after[0])
        return float(xs[k]), float(ys[k])


def impassable_mask(terrain: Terrain, clearance_m: float) -> npt.NDArray[np.bool_]:
    """The cells of every height change above ``clearance_m``: the difference between two
    8-neighbouring cells; both cells of such an edge are marked."""
    height = terrain.height_m.astype(np.float64)
    padded = np.pad(height, 1, mode="edge")
    rows, cols = height.shape
    edge = np.zeros(height.shape, dtype=bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr or dc:
                neighbour = padded[1 + dr : 1 + dr + rows, 1 + dc : 1 + dc + cols]
                edge |= np.abs(neighbour - height) > clearance_m
    return edge


def free_mask(
    terrain: Terrain, impassable: npt.NDArray[np.bool_], footprint: RobotConfig
) -> npt.NDArray[np.bool_]:
    """Cells whose centre is farther than the footprint's circumradius from every impassable or gap
    cell and from the world's edge."""
    hazard = impassable | (terrain.material == Material.GAP)
    radius = footprint.circumradius_m
    if hazard.any():
        distance = ndimage.distance_transform_edt(~hazard) * terrain.resolution_m
        # The distance runs between cell centres; a hazard cell reaches half a cell towards us.
        clear = distance - 0.5 * terrain.resolution_m > radius
    else:
        clear = np.ones(hazard.shape, dtype=bool)
    xs, ys = terrain.cell_centres()
    x_min, x_max, y_min, y_max = terrain.extent_m
    inside_x = (xs - x_min > radius) & (x_max - xs > radius)
    inside_y = (ys - y_min > radius) & (y_max - ys > radius)
    result: npt.NDArray[np.bool_] = clear & inside_y[:, None] & inside_x[None, :]
    return result


def build_world(
    spec: WorldSpec, config: M4Config | None = None, start_where: Location | None = None
) -> World:
    """Paint the features on a flat floor, compute the masks and check the start.

    With no start in ``spec`` the robot starts, facing +x, at the free cell on the floor (within
    the ground clearance of the median height) nearest to the world's centre. Raises
    :class:`WorldError` (at ``start_where`` when given) when the given start is not free, or
    when no cell of the world is free.
    """
    config = config or M4Config()
    where = start_where or Location(spec.name)
    size_x, size_y = spec.size_m
    try:
        terrain = Terrain.flat(size_x, size_y, spec.resolution_m, spec.origin_m[0], spec.origin_m[1])
        terrain.apply(spec.features)
    except TerrainError as error:
        raise WorldError.at(where, str(error)) from None
    footprint = config.robot
    impassable = impassable_mask(terrain, config.robot.ground_clearance_m)
    free = free_mask(terrain, impassable, footprint)
    world = World(
        terrain,
        Pose2D(0.0, 0.0, 0.0),
        impassable,
        free,
        footprint,
        config.robot.ground_clearance_m,
        spec.features,
        spec.name,
    )
    x_min, x_max, y_min, y_max = terrain.extent_m
    centre_x, centre_y = (x_min + x_max) / 2.0, (y_min + y_max) / 2.0
    if spec.start is None:
        nearest = world.nearest_free(centre_x, centre_y, floor_level_m=config.robot.ground_clearance_m)
        if nearest is None:
            raise WorldError.at(
                where,
                f"no free start cell: the robot's footprint (a {footprint.circumradius_m:.2f} m disc) fits "
                "nowhere in this world without touching an obstacle, a gap or the edge",
            )
        return dataclasses.replace(world, start=Pose2D(nearest[0], nearest[1], 0.0))
    start = spec.start
    if not world.is_free(start.x, start.y):
        nearest = world.nearest_free(start.x, start.y)
        hint = (
            f"the nearest free cell is at ({nearest[0]:.2f}, {nearest[1]:.2f})"
            if nearest is not None
            else "no cell of this world is free"
        )
        raise WorldError.at(
            where,
            f"no free start cell at ({start.x:.2f}, {start.y:.2f}): the robot's footprint "
            f"(a {footprint.circumradius_m:.2f} m disc) would touch an obstacle, a gap or the world's edge; "
            + hint,
        )
    return dataclasses.replace(world, start=start)


# --------------------------------------------------------------------------- presets


def highbay_spec() -> WorldSpec:
    """The thesis's Highbay: 15 m x 10 m, walls, tables, boxes, a wire ramp and a black cloth.

    The robot starts at (1.5, 5.0) facing +x. Two regions reproduce the thesis's tests:
    Region 1, a 1.1 m passage at x = 11.2 .. 12.3 between a wire (cable) ramp and a stack of
    boxes; Region 2, a black cloth 1.2 m deep and 3.4 m wide across the short route along
    y = 5 at x = 6.4 .. 7.6, with floor around both of its ends.
    """
    features: list[Feature] = [FloorNoise(amplitude_m=0.002, wavelength_m=0.4, seed=11)]
    features += [
        Wall(0.05, 0.05, 14.95, 0.05),
        Wall(0.05, 9.95, 14.95, 9.95),
        Wall(0.05, 0.05, 0.05, 9.95),
        Wall(14.95, 0.05, 14.95, 9.95),
    ]
    features += [
        Table(3.0, 9.2),
        Table(5.2, 0.8),
        Table(12.6, 9.2),
        Table(9.6, 0.8, yaw_rad=math.pi / 2.0, length_m=1.2),
    ]
    features += [
        Box(4.2, 7.0, 0.6, 0.6, 0.45),
        Box(3.6, 2.6, 0.5, 0.4, 0.35, yaw_rad=0.3),
        Box(9.2, 7.4, 0.5, 0.5, 0.3),
        Box(9.8, 3.0, 0.6, 0.4, 0.5, yaw_rad=-0.4),
        Box(13.6, 3.2, 0.5, 0.5, 0.4),
        # Region 1: the stack of boxes on the far side of the passage.
        Box(12.65, 6.6, 0.7, 1.2, 0.6),
    ]
    # Region 1: a cable ramp, climbable along its length (about 18 deg), 0.3 m high at its top,
    # so its sides and its far end are walls the robot must keep off.
    features.append(
        Ramp(x=10.6, y=6.0, yaw_rad=math.pi / 2.0, length_m=0.9, width_m=1.2, rise_m=0.3, top_length_m=0.5)
    )
    # Region 2: the black cloth across the short route.
    features.append(Cloth(x=7.0, y=5.0, length_m=1.2, width_m=3.4, wrinkle_amplitude_m=0.02, seed=5))
    return WorldSpec(
        size_m=(15.0, 10.0), features=tuple(features), start=Pose2D(1.5, 5.0, 0.0), name="highbay"
    )


def flat_spec() -> WorldSpec:
    """An empty 10 m x 10 m floor with slight unevenness; the robot starts at its centre."""
    return WorldSpec(
        size_m=(10.0, 10.0),
        features=(FloorNoise(amplitude_m=0.002, wavelength_m=0.4, seed=1),),
        start=Pose2D(5.0, 5.0, 0.0),
        name="flat",
    )


PRESETS: dict[str, Callable[[], WorldSpec]] = {"highbay": highbay_spec, "flat": flat_spec}
"""Named worlds a world file can start from (``preset: highbay``)."""


# --------------------------------------------------------------------------- parsing

_WORLD_KEYS = ("preset", "size_m", "resolution_m", "origin_m", "start", "features", "generate")


def _start_from_yaml(value: Any, where: Location) -> Pose2D:
    data = _mapping(value, where, "'start'")
    where = _own_loc(data, where)
    _check_keys(data, ["x", "y", "yaw_rad"], where, "'start'")
    for key in ("x", "y"):
        if key not in data:
            raise WorldError.at(where, f"'start' needs {bounded_repr(key)}")
    return Pose2D(
        _number(data["x"], _loc_of(data, "x", where), "start.x"),
        _number(data["y"], _loc_of(data, "y", where), "start.y"),
        _number(data.get("yaw_rad", 0.0), _loc_of(data, "yaw_rad", where), "start.yaw_rad"),
    )


def _preset_from_yaml(data: Mapping[str, Any], where: Location, file_name: str) -> WorldSpec:
    if "preset" not in data:
        return WorldSpec(size_m=(0.0, 0.0), name=Path(file_name).stem)
    preset = data["preset"]
    if not isinstance(preset, str) or preset not in PRESETS:
        raise WorldError.at(
            _loc_of(data, "preset", where),
            f"unknown world preset {bounded_repr(preset)}",
            expected="one of " + ", ".join(PRESETS),
            suggestions=difflib.get_close_matches(str(preset), PRESETS, n=3, cutoff=0.6),
        )
    return PRESETS[preset]()


def _size_from_yaml(data: Mapping[str, Any], where: Location) -> tuple[float, float]:
    size_where = _loc_of(data, "size_m", where)
    size = _pair(data["size_m"], size_where, "size_m")
    if not (size[0] > 0 and size[1] > 0):
        raise WorldError.at(size_where, f"size_m must be positive, found {list(size)}")
    return size


def _resolution_from_yaml(data: Mapping[str, Any], where: Location, size_m: tuple[float, float]) -> float:
    resolution_where = _loc_of(data, "resolution_m", where)
    resolution = _number(data["resolution_m"], resolution_where, "resolution_m")
    if not 0.0 < resolution <= min(size_m):
        raise WorldError.at(
            resolution_where,
            f"resolution_m must be positive and at most the world's size, found {resolution}",
        )
    return resolution


def _features_from_yaml(data: Mapping[str, Any], where: Location, problems: _Problems) -> list[Feature]:
    entries = data["features"]
    entries_where = _loc_of(data, "features", where)
    if not isinstance(entries, list):
        raise WorldError.at(entries_where, f"'features' must be a list, found {type(entries).__name__}")
    if len(entries) > MAX_WORLD_FEATURES:
        raise WorldError.at(
            entries_where,
            f"'features' lists {len(entries)} features",
            expected=f"at most {MAX_WORLD_FEATURES}",
        )
    features = []
    for i, entry in enumerate(entries):
        try:
            features.append(feature_from_yaml(entry, _loc_of(entries, i, entries_where)))
        except WorldError as error:
            problems.errors += error.errors
    return features


def world_spec_from_yaml(data: Any, file_name: str = "world") -> tuple[WorldSpec, Location]:
    """The :class:`WorldSpec` of a parsed ``world:`` mapping, and where its start is written (for the
    error of an unusable start). Raises :class:`WorldError` with every problem found."""
    top = Location(file_name)
    data = _mapping(data, top, "'world'")
    where = _own_loc(data, top)
    problems = _Problems()
    problems.errors += _unknown_keys(data, _WORLD_KEYS, where, "'world'")
    preset = problems.check(lambda: _preset_from_yaml(data, where, file_name))
    if preset is None:
        problems.raise_any()
    spec: WorldSpec = preset or WorldSpec(size_m=(0.0, 0.0))
    if "size_m" in data:
        size = problems.check(lambda: _size_from_yaml(data, where))
        spec = dataclasses.replace(spec, size_m=size or spec.size_m)
    elif "preset" not in data:
        problems.errors.append(TreeError.at(where, "a world needs 'size_m' ([x, y] in metres) or a 'preset'"))
    size_m = spec.size_m
    if "resolution_m" in data and size_m[0] > 0:
        resolution = problems.check(lambda: _resolution_from_yaml(data, where, size_m))
        spec = dataclasses.replace(spec, resolution_m=resolution or spec.resolution_m)
    resolution_m = spec.resolution_m
    cells = (spec.size_m[0] / resolution_m) * (spec.size_m[1] / resolution_m)
    if cells > MAX_WORLD_CELLS:
        key = "resolution_m" if "resolution_m" in data else "size_m"
        problems.errors.append(
            TreeError.at(
                _loc_of(data, key, where),
                f"this world needs {cells:.3g} height-field cells "
                f"({spec.size_m[0]:g} m x {spec.size_m[1]:g} m at {resolution_m:g} m)",
                expected=f"at most {MAX_WORLD_CELLS} cells: a smaller world or a coarser resolution_m",
            )
        )
    if "origin_m" in data:
        origin = problems.check(lambda: _pair(data["origin_m"], _loc_of(data, "origin_m", where), "origin_m"))
        spec = dataclasses.replace(spec, origin_m=origin or spec.origin_m)
    start_where = _loc_of(data, "start", where)
    if "start" in data:
        start = problems.check(lambda: _start_from_yaml(data["start"], start_where))
        spec = dataclasses.replace(spec, start=start or spec.start)
    features = list(spec.features)
    if "features" in data:
        features += problems.check(lambda: _features_from_yaml(data, where, problems)) or []
    recipe = None
    if "generate" in data:
        recipe = problems.check(lambda: recipe_from_yaml(data["generate"], _loc_of(data, "generate", where)))
    problems.raise_any()
    if recipe is not None:
        x0, y0 = spec.origin_m
        features += generate_features(recipe, (x0, x0 + spec.size_m[0], y0, y0 + spec.size_m[1]))
    return dataclasses.replace(spec, features=tuple(features)), start_where


def world_from_yaml(data: Any, file_name: str = "world", config: M4Config | None = None) -> World:
    """Build the world described by a parsed ``world:`` mapping (see the module docstring)."""
    spec, start_where = world_spec_from_yaml(data, file_name)
    return build_world(spec, config, start_where)


def load_world(path: str | Path, config: M4Config | None = None) -> World:
    """Load the world of a mission file (its ``world:`` key) or of a file that is only a world.

    Raises :class:`WorldError` with every problem, each naming file, line and column (a missing
    or unreadable file, YAML syntax, duplicate keys, and everything :func:`world_from_yaml` checks).
    """
    path = Path(path)
    try:
        root = load_yaml_file(path, what="world file")
    except TreeLoadError as error:
        raise WorldError(error.errors) from None
    name = root.loc.file
    if "world" in root:
        return world_from_yaml(root["world"], name, config)
    return world_from_yaml(root, name, config)


def goal_errors(
    mission_file: str | Path, goals: Sequence[tuple[float, float]], world: World
) -> list[TreeError]:
    """A problem, at the goal's line of ``mission_file``, for every goal outside the world or
    where the robot can neither stand nor land."""
    data = load_yaml_file(Path(mission_file), what="mission file")
    listed = data.get("goals")
    errors = []
    x_min, x_max, y_min, y_max = world.extent_m
    for index, (x, y) in enumerate(goals):
        where = listed.item_loc(index) if isinstance(listed, YamlList) else data.loc
        if not world.contains(x, y):
            errors.append(
                TreeError.at(
                    where,
                    f"goal {index + 1} ({x:g}, {y:g}) lies outside the world",
                    expected=f"x in [{x_min:g}, {x_max:g}), y in [{y_min:g}, {y_max:g})",
                )
            )
        elif not world.is_free(x, y):
            nearest = world.nearest_free(x, y)
            hint = f"; the nearest free point is ({nearest[0]:.2f}, {nearest[1]:.2f})" if nearest else ""
            errors.append(
                TreeError.at(
                    where,
                    f"goal {index + 1} ({x:g}, {y:g}) is not free ground: the robot's footprint would "
                    f"touch an obstacle, a gap or the world's edge there{hint}",
                )
            )
    return errors


def mission_world_errors(
    mission_file: str | Path, goals: Sequence[tuple[float, float]], config: M4Config | None = None
) -> list[TreeError]:
    """Every problem of a simulated mission's world and of its goals in that world (empty when
    both are fine); what ``m4bt validate`` reports for a ``backend: sim`` mission."""
    try:
        world = load_world(mission_file, config)
    except WorldError as error:
        return list(error.errors)
    return goal_errors(mission_file, goals, world)
