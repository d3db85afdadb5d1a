"""Procedural height fields with materials: the ground that the simulated LiDAR sees.

A :class:`Terrain` is a regular grid of heights (metres) and materials on the map-frame
plane, with the conventions of :class:`m4bt.types.CostGrid`: row = y and column = x from
the lower-left corner, cell (r, c) centred at ``(origin_x_m + (c + 0.5) resolution_m,
origin_y_m + (r + 0.5) resolution_m)``. The height is constant over a cell, so that box
edges are vertical walls and the ray caster in :mod:`m4bt.sim.lidar` is exact.

Features (:class:`FloorNoise`, :class:`Box`, :class:`Steps`, :class:`Ramp`, :class:`Plank`,
:class:`Rubble`, :class:`Cloth`, :class:`Gap`) are frozen dataclasses of plain numbers, so a
world file can list them (:func:`feature_from_mapping`). They are defined analytically in
world coordinates: the same feature gives the same ground at any resolution. They are
applied in order: solid features raise the ground to their top (``max``), a cloth drapes
over whatever lies below, a gap cuts down.

:func:`random_terrain` generates a terrain from a seed and a :class:`TerrainRecipe`.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


class Material(enum.IntEnum):
    """What a terrain cell is made of (``Terrain.material`` holds these codes as ``uint8``)."""

    FLOOR = 0
    RIGID = 1
    """Boxes, steps, ramps and planks."""
    RUBBLE = 2
    CLOTH = 3
    """A loose covering: wheels slip on it and can wind it up."""
    GAP = 4
    """The bottom of a trench or a hole."""


OUTSIDE_MATERIAL = 255
"""``Terrain.material_at`` of a point outside the grid."""


class TerrainError(ValueError):
    """A terrain or feature description is malformed (names the field and what was expected)."""


@dataclass
class Terrain:
    """Heights (m) and materials on a regular grid, row = y, column = x from the lower-left corner."""

    height_m: npt.NDArray[np.float32]
    """(rows, cols) ground height of each cell in metres."""
    material: npt.NDArray[np.uint8]
    """(rows, cols) :class:`Material` code of each cell."""
    resolution_m: float
    origin_x_m: float
    """World x of the grid's lower-left corner."""
    origin_y_m: float

    def __post_init__(self) -> None:
        if self.height_m.ndim != 2 or self.height_m.shape != self.material.shape:
            raise TerrainError(
                f"height {self.height_m.shape} and material {self.material.shape} must be equal 2-D shapes"
            )
        if not self.resolution_m > 0.0:
            raise TerrainError(f"resolution_m must be positive, found {self.resolution_m}")
        if not np.isfinite(self.height_m).all():
            raise TerrainError("terrain heights must be finite")

    @classmethod
    def flat(
        cls,
        size_x_m: float,
        size_y_m: float,
        resolution_m: float,
        origin_x_m: float | None = None,
        origin_y_m: float | None = None,
        height_m: float = 0.0,
    ) -> Terrain:
        """A level floor; the origin defaults to centring the terrain on (0, 0)."""
        if not (size_x_m > 0.0 and size_y_m > 0.0 and resolution_m > 0.0):
            raise TerrainError(
                f"sizes and resolution must be positive, found {size_x_m}, {size_y_m}, {resolution_m}"
            )
        cols = max(1, round(size_x_m / resolution_m))
        rows = max(1, round(size_y_m / resolution_m))
        return cls(
            height_m=np.full((rows, cols), height_m, dtype=np.float32),
            material=np.full((rows, cols), Material.FLOOR, dtype=np.uint8),
            resolution_m=resolution_m,
            origin_x_m=-cols * resolution_m / 2.0 if origin_x_m is None else origin_x_m,
            origin_y_m=-rows * resolution_m / 2.0 if origin_y_m is None else origin_y_m,
        )

    @property
    def shape(self) -> tuple[int, int]:
        rows, cols = self.height_m.shape
        return rows, cols

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the grid in metres."""
        rows, cols = self.shape
        return (
            self.origin_x_m,
            self.origin_x_m + cols * self.resolution_m,
            self.origin_y_m,
            self.origin_y_m + rows * self.resolution_m,
        )

    def cell_centres(self) -> tuple[FloatArray, FloatArray]:
        """x of each column's centre (cols,) and y of each row's centre (rows,), in metres."""
        rows, cols = self.shape
        x = self.origin_x_m + (np.arange(cols, dtype=np.float64) + 0.5) * self.resolution_m
        y = self.origin_y_m + (np.arange(rows, dtype=np.float64) + 0.5) * self.resolution_m
        return x.astype(np.float64), y.astype(np.float64)

    def cell_index(
        self, x: npt.ArrayLike, y: npt.ArrayLike
    ) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp], npt.NDArray[np.bool_]]:
        """Row and column of the cells holding the points (x, y), and whether each is inside."""
        xa, ya = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        rows, cols = self.shape
        col = np.floor((xa - self.origin_x_m) / self.resolution_m)
        row = np.floor((ya - self.origin_y_m) / self.resolution_m)
        inside = (col >= 0) & (col < cols) & (row >= 0) & (row < rows)
        col_i = np.where(inside, col, 0).astype(np.intp)
        row_i = np.where(inside, row, 0).astype(np.intp)
        return row_i, col_i, inside

    def height_at(self, x: npt.ArrayLike, y: npt.ArrayLike) -> FloatArray:
        """Ground height (m) at the points (x, y), any broadcastable shapes; NaN outside the grid."""
        row, col, inside = self.cell_index(x, y)
        return np.where(inside, self.height_m[row, col].astype(np.float64), np.nan)

    def material_at(self, x: npt.ArrayLike, y: npt.ArrayLike) -> npt.NDArray[np.uint8]:
        """:class:`Material` codes at the points (x, y); ``OUTSIDE_MATERIAL`` outside the grid."""
        row, col, inside = self.cell_index(x, y)
        return np.where(inside, self.material[row, col], np.uint8(OUTSIDE_MATERIAL)).astype(np.uint8)

    def apply(self, features: Sequence[Feature]) -> Terrain:
        """Apply ``features`` in order to this terrain's grids (in place); return ``self``."""
        x, y = self.cell_centres()
        grid_x, grid_y = np.meshgrid(x, y)
        height = self.height_m.astype(np.float64)
        for feature in features:
            feature.paint(height, self.material, grid_x, grid_y)
        self.height_m[...] = height.astype(np.float32)
        return self


class Feature(Protocol):
    """A terrain feature: it edits the height and material grids at the given cell centres."""

    kind: ClassVar[str]

    def paint(
        self, height: FloatArray, material: npt.NDArray[np.uint8], x: FloatArray, y: FloatArray
    ) -> None:
        """Edit ``height`` (m) and ``material`` in place; ``x``, ``y`` are the cells' centres (m)."""
        ...


def _local_frame(
    x: FloatArray, y: FloatArray, centre_x: float, centre_y: float, yaw: float
) -> tuple[FloatArray, FloatArray]:
    """Coordinates (u along ``yaw``, v to its left) of the points relative to a centre."""
    dx, dy = x - centre_x, y - centre_y
    cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
    return cos_yaw * dx + sin_yaw * dy, -sin_yaw * dx + cos_yaw * dy


def _wave_sum(
    u: FloatArray, v: FloatArray, wavelength_m: float, rng: np.random.Generator, waves: int, spread_rad: float
) -> FloatArray:
    """A smooth random field of unit RMS: ``waves`` plane waves of about ``wavelength_m``.

    Directions lie within ``spread_rad`` of the u axis (pi: isotropic), so a small spread
    gives elongated folds. Analytic in (u, v): independent of the grid resolution.
    """
    directions = rng.uniform(-spread_rad, spread_rad, waves)
    wavelengths = wavelength_m * rng.uniform(0.6, 1.6, waves)
    phases = rng.uniform(0.0, 2.0 * math.pi, waves)
    field = np.zeros_like(u)
    for direction, wavelength, phase in zip(directions, wavelengths, phases, strict=True):
        along = u * math.cos(direction) + v * math.sin(direction)
        field += np.cos(2.0 * math.pi * along / wavelength + phase)
    return field * math.sqrt(2.0 / waves)


@dataclass(frozen=True)
class FloorNoise:
    """Smooth unevenness of the whole floor: a random field of RMS ``amplitude_m``."""

    kind: ClassVar[str] = "floor_noise"
    amplitude_m: float = 0.003
    wavelength_m: float = 0.3
    seed: int = 0

    def paint(
        self, height: FloatArray, material: npt.NDArray[np.uint8], x: FloatArray, y: FloatArray
    ) -> None:
        rng = np.random.default_rng(self.seed)
        height += self.amplitude_m * _wave_sum(x, y, self.wavelength_m, rng, waves=24, spread_rad=math.pi)


@dataclass(frozen=True)
class Box:
    """A rigid block: a rectangle ``length_m`` (along ``yaw_rad``) by ``width_m``, top at
    ``base_m + height_m``."""

    kind: ClassVar[str] = "box"
    x: float
    y: float
    length_m: float
    width_m: float
    height_m: float
    yaw_rad: float = 0.0
    base_m: float = 0.0

    def paint(
        self, height: FloatArray, material: npt.NDArray[np.uint8], x: FloatArray, y: FloatArray
    ) -> None:
        u, v = _local_frame(x, y, self.x, self.y, self.yaw_rad)
        inside = (np.abs(u) <= self.length_m / 2.0) & (np.abs(v) <= self.width_m / 2.0)
        _raise_to(height, material, inside, np.full_like(u, self.base_m + self.height_m), Material.RIGID)


@dataclass(frozen=True)
class Steps:
    """A staircase rising along ``yaw_rad`` from the line through (x, y): ``count`` steps of
    ``rise_m`` and ``run_m``; the top step is ``top_run_m`` deep. ``count = 1`` is one step
    up onto a platform."""

    kind: ClassVar[str] = "steps"
    x: float
    y: float
    yaw_rad: float
    width_m: float
    rise_m: float
    run_m: float
    count: int = 1
    top_run_m: float = 0.5
    base_m: float = 0.0

    def paint(
        self, height: FloatArray, material: npt.NDArray[np.uint8], x: FloatArray, y: FloatArray
    ) -> None:
        u, v = _local_frame(x, y, self.x, self.y, self.yaw_rad)
        depth = (self.count - 1) * self.run_m + self.top_run_m
        inside = (u >= 0.0) & (u <= depth) & (np.abs(v) <= self.width_m / 2.0)
        level = np.minimum(np.floor(u / self.run_m) + 1.0, self.count) * self.rise_m
        _raise_to(height, material, inside, self.base_m + level, Material.RIGID)


@dataclass(frozen=True)
class Ramp:
    """An inclined plane rising ``rise_m`` over ``length_m`` along ``yaw_rad`` from the line
    through (x, y), then a flat top ``top_length_m`` deep that ends in a drop."""

    kind: ClassVar[str] = "ramp"
    x: float
    y: float
    yaw_rad: float
    length_m: float
    width_m: float
    rise_m: float
    top_length_m: float = 0.0
    base_m: float = 0.0

    def paint(
        self, height: FloatArray, material: npt.NDArray[np.uint8], x: FloatArray, y: FloatArray
    ) -> None:
        u, v = _local_frame(x, y, self.x, self.y, self.yaw_rad)
        inside = (u >= 0.0) & (u <= self.length_m + self.top_length_m) & (np.abs(v) <= self.width_m / 2.0)
        level = self.rise_m * np.clip(u / self.length_m, 0.0, 1.0)
        _raise_to(height, material, inside, self.base_m + level, Material.RIGID)


@dataclass(frozen=True)
class Plank:
    """A board lying on the floor: ``length_m`` along ``yaw_rad``, ``width_m``, ``thickness_m``."""

    kind: ClassVar[str] = "plank"
    x: float
    y: float
    yaw_rad: float
    length_m: float
    width_m: float
    thickness_m: float
    base_m: float = 0.0

    def paint(
        self, height: FloatArray, material: npt.NDArray[np.uint8], x: FloatArray, y: FloatArray
    ) -> None:
        Box(self.x, self.y, self.length_m, self.width_m, self.thickness_m, self.yaw_rad, self.base_m).paint(
            height, material, x, y
        )


@dataclass(frozen=True)
class Rubble:
    """``count`` stones scattered over a disc of ``radius_m``: half-ellipsoids up to
    ``stone_size_m`` across and half as high."""

    kind: ClassVar[str] = "rubble"
    x: float
    y: float
    radius_m: float
    stone_size_m: float
    count: int
    seed: int = 0
    base_m: float = 0.0

    def paint(
        self, height: FloatArray, material: npt.NDArray[np.uint8], x: FloatArray, y: FloatArray
    ) -> None:
        rng = np.random.default_rng(self.seed)
        distance = self.radius_m * np.sqrt(rng.uniform(0.0, 1.0, self.count))
        bearing = rng.uniform(0.0, 2.0 * math.pi, self.count)
        semi_axes = 0.5 * self.stone_size_m * rng.uniform(0.3, 1.0, (self.count, 2))
        tops = semi_axes.max(axis=1) * rng.uniform(0.5, 1.0, self.count)
        yaws = rng.uniform(0.0, math.pi, self.count)
        centre_x = self.x + distance * np.array([math.cos(b) for b in bearing])
        centre_y = self.y + distance * np.array([math.sin(b) for b in bearing])
        cos_yaw = np.array([math.cos(yaw) for yaw in yaws])[:, None, None]
        sin_yaw = np.array([math.sin(yaw) for yaw in yaws])[:, None, None]
        # Every stone at once, each in the window of cells its longer semi-axis can reach: the
        # ground takes the highest cap over it (the same as raising the stones one after another).
        columns, rows = x[0, :], y[:, 0]
        reach_cells = _cells_within(columns, rows, float(semi_axes.max()))
        offsets = np.arange(-reach_cells, reach_cells + 1)
        col = np.searchsorted(columns, centre_x)[:, None, None] + offsets[None, None, :]
        row = np.searchsorted(rows, centre_y)[:, None, None] + offsets[None, :, None]
        valid = (col >= 0) & (col < len(columns)) & (row >= 0) & (row < len(rows))
        col, row = np.broadcast_arrays(np.clip(col, 0, len(columns) - 1), np.clip(row, 0, len(rows) - 1))
        dx, dy = columns[col] - centre_x[:, None, None], rows[row] - centre_y[:, None, None]
        u, v = cos_yaw * dx + sin_yaw * dy, -sin_yaw * dx + cos_yaw * dy
        radial = (u / semi_axes[:, 0, None, None]) ** 2 + (v / semi_axes[:, 1, None, None]) ** 2
        inside = valid & (radial < 1.0)
        cap = self.base_m + tops[:, None, None] * np.sqrt(np.clip(1.0 - radial, 0.0, None))
        raised = height.copy()
        np.maximum.at(raised, (row[inside], col[inside]), cap[inside])
        higher = raised > height
        height[higher] = raised[higher]
        material[higher] = Material.RUBBLE


def _cells_within(columns: FloatArray, rows: FloatArray, reach_m: float) -> int:
    """How many cells either way along x or y a shape of radius ``reach_m`` round a cell can touch."""
    spacing = min(
        float(columns[1] - columns[0]) if len(columns) > 1 else math.inf,
        float(rows[1] - rows[0]) if len(rows) > 1 else math.inf,
    )
    return math.ceil(reach_m / spacing) + 1 if math.isfinite(spacing) else 1


@dataclass(frozen=True)
class Cloth:
    """A thin, wrinkled covering lying on the ground (a black cloth on the floor).

    It adds ``thickness_m`` plus folds up to ``wrinkle_amplitude_m`` (1-3 cm) high, about
    ``wrinkle_wavelength_m`` apart and elongated along ``yaw_rad``, to whatever lies below.
    """

    kind: ClassVar[str] = "cloth"
    x: float
    y: float
    length_m: float
    width_m: float
    yaw_rad: float = 0.0
    wrinkle_amplitude_m: float = 0.02
    wrinkle_wavelength_m: float = 0.15
    thickness_m: float = 0.004
    seed: int = 0

    def paint(
        self, height: FloatArray, material: npt.NDArray[np.uint8], x: FloatArray, y: FloatArray
    ) -> None:
        u, v = _local_frame(x, y, self.x, self.y, self.yaw_rad)
        inside = (np.abs(u) <= self.length_m / 2.0) & (np.abs(v) <= self.width_m / 2.0)
        rng = np.random.default_rng(self.seed)
        # Folds run along the cloth, so the waves vary across it (around the v axis).
        waves = _wave_sum(v, -u, self.wrinkle_wavelength_m, rng, waves=12, spread_rad=0.5)
        folds = self.wrinkle_amplitude_m * np.clip(0.5 + waves / 3.0, 0.0, 1.0)
        height[inside] += self.thickness_m + folds[inside]
        material[inside] = Material.CLOTH


@dataclass(frozen=True)
class Gap:
    """A trench or hole: a rectangle ``length_m`` (along ``yaw_rad``) by ``width_m``, floor at
    ``base_m - depth_m``."""

    kind: ClassVar[str] = "gap"
    x: float
    y: float
    length_m: float
    width_m: float
    depth_m: float
    yaw_rad: float = 0.0
    base_m: float = 0.0

    def paint(
        self, height: FloatArray, material: npt.NDArray[np.uint8], x: FloatArray, y: FloatArray
    ) -> None:
        u, v = _local_frame(x, y, self.x, self.y, self.yaw_rad)
        inside = (np.abs(u) <= self.length_m / 2.0) & (np.abs(v) <= self.width_m / 2.0)
        height[inside] = np.minimum(height[inside], self.base_m - self.depth_m)
        material[inside] = Material.GAP


def _raise_to(
    height: FloatArray,
    material: npt.NDArray[np.uint8],
    inside: npt.NDArray[np.bool_],
    top: FloatArray,
    kind: Material,
) -> None:
    """Raise the ground inside the mask to ``top`` where that is higher; those cells take ``kind``."""
    higher = inside & (top > height)
    height[higher] = top[higher]
    material[higher] = kind


FEATURE_TYPES: dict[str, type[Any]] = {
    cls.kind: cls for cls in (FloorNoise, Box, Steps, Ramp, Plank, Rubble, Cloth, Gap)
}
"""Feature classes by their ``kind`` (the ``type`` key of a world file's feature entry)."""


def feature_from_mapping(entry: Mapping[str, Any], where: str = "feature") -> Feature:
    """Build a feature from a mapping such as ``{"type": "box", "x": 1.0, ...}`` (a parsed YAML entry).

    Raises :class:`TerrainError` naming ``where``, the unknown type or field, or the missing
    field, and values of the wrong type.
    """
    if not isinstance(entry, Mapping):
        raise TerrainError(f"{where}: expected a mapping, found {type(entry).__name__}")
    kind = entry.get("type")
    if kind not in FEATURE_TYPES:
        raise TerrainError(f"{where}: unknown feature type {kind!r} (known: {', '.join(FEATURE_TYPES)})")
    cls = FEATURE_TYPES[kind]
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for key, value in entry.items():
        if key == "type":
            continue
        if key not in fields:
            raise TerrainError(f"{where}: {kind} has no field {key!r} (fields: {', '.join(fields)})")
        expected = hints[key]
        if expected is float and isinstance(value, int | float) and not isinstance(value, bool):
            values[key] = float(value)
        elif expected is int and isinstance(value, int) and not isinstance(value, bool):
            values[key] = value
        else:
            raise TerrainError(f"{where}: {kind}.{key} expects {expected.__name__}, found {value!r}")
    missing = [
        name
        for name, f in fields.items()
        if f.default is dataclasses.MISSING and name not in values and name != "kind"
    ]
    if missing:
        raise TerrainError(f"{where}: {kind} needs {', '.join(missing)}")
    feature: Feature = cls(**values)
    return feature


@dataclass(frozen=True)
class TerrainRecipe:
    """Ranges from which :func:`random_terrain` draws features; (low, high) pairs are uniform.

    The defaults are the training distribution; :data:`HELD_OUT_RECIPE` differs in every range
    so that held-out terrains have parameters never used in training.
    """

    floor_noise_m: tuple[float, float] = (0.001, 0.004)
    boxes: tuple[int, int] = (1, 4)
    box_size_m: tuple[float, float] = (0.15, 0.9)
    box_height_m: tuple[float, float] = (0.03, 0.5)
    steps: tuple[int, int] = (0, 1)
    step_rise_m: tuple[float, float] = (0.03, 0.2)
    ramps: tuple[int, int] = (0, 1)
    ramp_slope_rad: tuple[float, float] = (math.radians(5.0), math.radians(35.0))
    planks: tuple[int, int] = (0, 2)
    plank_thickness_m: tuple[float, float] = (0.015, 0.1)
    rubble: tuple[int, int] = (0, 1)
    stone_size_m: tuple[float, float] = (0.03, 0.2)
    cloths: tuple[int, int] = (0, 2)
    cloth_size_m: tuple[float, float] = (0.5, 1.6)
    wrinkle_amplitude_m: tuple[float, float] = (0.01, 0.03)
    gaps: tuple[int, int] = (0, 1)
    gap_width_m: tuple[float, float] = (0.05, 0.5)
    clear_radius_m: float = 0.35
    """No feature reaches closer than this to the robot's path, so that the robot drives on the floor."""


HELD_OUT_RECIPE = TerrainRecipe(
    floor_noise_m=(0.0005, 0.0045),
    boxes=(1, 5),
    box_size_m=(0.1, 1.1),
    box_height_m=(0.02, 0.6),
    steps=(0, 2),
    step_rise_m=(0.02, 0.25),
    ramps=(0, 2),
    ramp_slope_rad=(math.radians(3.0), math.radians(40.0)),
    planks=(0, 3),
    plank_thickness_m=(0.01, 0.12),
    rubble=(0, 2),
    stone_size_m=(0.02, 0.25),
    cloths=(1, 2),
    cloth_size_m=(0.4, 1.8),
    wrinkle_amplitude_m=(0.01, 0.032),
    gaps=(0, 2),
    gap_width_m=(0.04, 0.6),
)
"""Every range wider or shifted against the training recipe (the folds of a cloth stay 1-3 cm high,
as in the issue), and at least one cloth per terrain."""


def random_features(
    seed: int,
    recipe: TerrainRecipe,
    size_m: float,
    clear_path: tuple[tuple[float, float], tuple[float, float]] = ((0.0, 0.0), (0.0, 0.0)),
) -> list[Feature]:
    """Draw features for a ``size_m`` square terrain centred on (0, 0), deterministic in ``seed``.

    No feature comes within ``recipe.clear_radius_m`` of the segment ``clear_path`` (the
    robot's path, so that it drives on the floor); a feature that finds no room in 50 draws
    is left out.
    """
    rng = np.random.default_rng(seed)
    half = size_m / 2.0
    (x0, y0), (x1, y1) = clear_path

    def uniform(bounds: tuple[float, float]) -> float:
        return float(rng.uniform(bounds[0], bounds[1]))

    def count(bounds: tuple[int, int]) -> int:
        return int(rng.integers(bounds[0], bounds[1] + 1))

    def sub_seed() -> int:
        return int(rng.integers(0, 2**31 - 1))

    def place(reach_m: float) -> tuple[float, float, float] | None:
        """A centre and a yaw for a feature reaching ``reach_m`` from its centre, or None."""
        for _ in range(50):
            x, y = rng.uniform(-half, half, 2)
            along = np.clip(
                ((x - x0) * (x1 - x0) + (y - y0) * (y1 - y0)) / max(math.hypot(x1 - x0, y1 - y0) ** 2, 1e-12),
                0.0,
                1.0,
            )
            if (
                math.hypot(x - x0 - along * (x1 - x0), y - y0 - along * (y1 - y0))
                >= recipe.clear_radius_m + reach_m
            ):
                return float(x), float(y), float(rng.uniform(0.0, 2.0 * math.pi))
        return None

    features: list[Feature] = [FloorNoise(uniform(recipe.floor_noise_m), uniform((0.2, 0.6)), sub_seed())]
    for _ in range(count(recipe.gaps)):
        length, width, depth = uniform((0.5, 2.0)), uniform(recipe.gap_width_m), uniform((0.1, 0.6))
        if spot := place(math.hypot(length, width) / 2.0):
            features.append(Gap(spot[0], spot[1], length, width, depth, spot[2]))
    for _ in range(count(recipe.ramps)):
        length, width, top = uniform((0.6, 1.5)), uniform((0.5, 1.2)), uniform((0.0, 0.6))
        rise = length * math.tan(uniform(recipe.ramp_slope_rad))
        if spot := place(math.hypot(length + top, width / 2.0)):
            features.append(Ramp(spot[0], spot[1], spot[2], length, width, rise, top))
    for _ in range(count(recipe.steps)):
        width, rise, run = uniform((0.6, 1.5)), uniform(recipe.step_rise_m), uniform((0.25, 0.45))
        steps, top = int(rng.integers(1, 4)), uniform((0.3, 1.0))
        if spot := place(math.hypot((steps - 1) * run + top, width / 2.0)):
            features.append(Steps(spot[0], spot[1], spot[2], width, rise, run, steps, top))
    for _ in range(count(recipe.boxes)):
        length, width, height = (
            uniform(recipe.box_size_m),
            uniform(recipe.box_size_m),
            uniform(recipe.box_height_m),
        )
        if spot := place(math.hypot(length, width) / 2.0):
            features.append(Box(spot[0], spot[1], length, width, height, spot[2]))
    for _ in range(count(recipe.planks)):
        length, width, thickness = (
            uniform((0.8, 2.0)),
            uniform((0.15, 0.35)),
            uniform(recipe.plank_thickness_m),
        )
        if spot := place(math.hypot(length, width) / 2.0):
            features.append(Plank(spot[0], spot[1], spot[2], length, width, thickness))
    for _ in range(count(recipe.rubble)):
        radius, size = uniform((0.3, 0.8)), uniform(recipe.stone_size_m)
        stones = int(min(400.0, 3.0 * (radius / size) ** 2 * uniform((0.3, 1.0)))) + 1
        if spot := place(radius):
            features.append(Rubble(spot[0], spot[1], radius, size, stones, sub_seed()))
    for _ in range(count(recipe.cloths)):
        length, width = uniform(recipe.cloth_size_m), uniform(recipe.cloth_size_m)
        amplitude, wavelength, thickness = (
            uniform(recipe.wrinkle_amplitude_m),
            uniform((0.08, 0.25)),
            uniform((0.002, 0.006)),
        )
        if spot := place(math.hypot(length, width) / 2.0):
            features.append(
                Cloth(spot[0], spot[1], length, width, spot[2], amplitude, wavelength, thickness, sub_seed())
            )
    return features


def random_terrain(
    seed: int,
    recipe: TerrainRecipe | None = None,
    size_m: float = 7.0,
    resolution_m: float = 0.02,
    clear_path: tuple[tuple[float, float], tuple[float, float]] = ((0.0, 0.0), (0.0, 0.0)),
) -> Terrain:
    """A ``size_m`` square terrain centred on (0, 0) with features drawn by :func:`random_features`."""
    features = random_features(seed, recipe or TerrainRecipe(), size_m, clear_path)
    return Terrain.flat(size_m, size_m, resolution_m).apply(features)
