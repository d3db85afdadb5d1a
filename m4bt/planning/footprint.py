"""The robot's oriented footprint against the costmap (after Nav2's footprint collision checker).

What a lethal cell means. The costmap's cells are the traversability network's verdict on "the
robot *centred* here, in any heading": its labels judge a disc of radius
``robot.track_width_m / 2 + traversability.capability.footprint_margin_m`` (0.285 m,
:func:`label_radius_m`). A lethal cell is therefore the centre of such a disc that meets an
obstacle, and the obstacle itself lies about a label radius inside the lethal band's edge.
Checking the robot's rectangle against the lethal cells as they are would count that radius
twice, and checking the centre alone misses the rectangle's corners (0.371 m from the centre
against the disc's 0.285 m).

So the check runs against an **obstacle estimate** (:func:`obstacle_mask`): the lethal cells
whose whole disc of radius ``label_radius_m - resolution / 2`` is lethal or unseen (a binary
erosion; unseen cells count, so a band whose obstacle side is unmapped is eroded from its seen
edge and not kept whole, which would count the label radius twice).
Half a cell less than the label radius keeps the estimate on the safe side of the max-pooling
that builds the 0.1 m costmap from the 0.04 m map. Lethal cells that no such core explains (a thin
line, a geofence, a costmap from another source) are obstacles themselves, so the estimate never
drops a lethal cell unexplained. A pose collides when the centre of an obstacle cell lies inside
the rectangle grown by ``controller.footprint_padding_m`` on every side.

The search's side of it (``planner.footprint_search``, :class:`FootprintSearch`): the cells
whose centre lies within the padded half-width of the obstacle estimate are lethal for the
search, so every path the planner returns keeps the rectangle's sides clear of what the
controller checks; the rectangle's length is the controller's to align (it turns on the spot
where the inscribed disc is not enough). The robot's own surroundings (within the half-width of
the start) are left as they are, so that a robot standing close to an obstacle can still leave.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt
from scipy import ndimage

from m4bt.config import M4Config
from m4bt.planning.shape import Footprint, label_radius_m
from m4bt.types import CostGrid


def obstacle_mask(
    lethal: npt.NDArray[np.bool_],
    resolution_m: float,
    label_radius: float,
    unknown: npt.NDArray[np.bool_] | None = None,
    band: npt.NDArray[np.bool_] | None = None,
) -> npt.NDArray[np.bool_]:
    """The obstacle estimate of a lethal mask (cells beyond the mask's edge count as lethal).

    The core: the cells whose disc of radius ``label_radius - resolution_m / 2`` lies inside
    ``lethal``, or inside ``lethal`` and ``unknown`` together: a band whose far side is unseen
    (a wall seen from the room, with nothing mapped behind it) is eroded from its seen edge
    only, instead of being kept whole. A lethal cell farther than ``label_radius`` from every
    core cell is not the band round an obstacle but an obstacle of its own (a thin line, a speck,
    a costmap that is not the labels' kind, such as a geofence): it stays in the estimate, so that
    nothing lethal is ever dropped unexplained. The estimate holds lethal cells, and unseen ones
    only where the band implies the obstacle there: the unseen core cells within ``label_radius``
    of lethal cells that no seen core cell explains (a band thinner than the labels' radius, the
    obstacle's own cells unseen). [!] Without them the band was explained by unseen cells and the
    estimate held nothing: the controller, which counts unseen cells as free, saw no wall where
    the map's band stopped 0.24 m short of it, with the wall's cells unseen (generated world 14
    of the missions bench, 0.03-0.10 m of the north wall and of box sides left outside the
    estimate). A lethal cell beside an unseen one is in the estimate too: the obstacle may begin
    right there, where the map is blind (the unseen core cells lie deeper, 0.1 m behind a band
    0.16 m thick). ``lethal`` itself when the core's radius is under a cell.

    ``band`` (a superset of ``lethal``), when given, is what the core is eroded from instead of
    ``lethal``: the cells beyond the labels' edge, which lies wider than the lethal cells (the
    network's T crosses its 0.5 decision boundary there, and the lethal cost only further in).
    The core then sits on the obstacle, and the lethal tongues of the band round an obstacle's
    corner are explained by it, within ``label_radius`` and one cell: the band's edge and the
    core's are both quantised to cells. [!] Without the cell, the tip of the band round a box's
    corner, 0.288-0.291 m from the core (the radius is 0.285 m), stayed an obstacle of its own
    0.3 m outside the box, in the footprint of a robot passing the corner: it aborted (generated
    worlds 2 and 10 of the missions bench).
    """
    core_radius_cells = (label_radius - resolution_m / 2.0) / resolution_m
    if math.floor(core_radius_cells + 1e-9) < 1:
        return lethal
    edge = lethal if band is None else band | lethal
    solid = edge if unknown is None else edge | unknown
    core: npt.NDArray[np.bool_] = ndimage.binary_erosion(
        solid, structure=_disc(core_radius_cells), border_value=1
    )
    tolerance_cells = 0.0 if band is None else 1.0
    reach = _disc(label_radius / resolution_m + tolerance_cells)
    explained = ndimage.binary_dilation(core, structure=reach)
    seen_core = core & lethal
    result: npt.NDArray[np.bool_] = seen_core | (lethal & ~explained)
    if unknown is not None:
        # A lethal cell beside unseen ones: the obstacle may begin right past it.
        result |= lethal & ndimage.binary_dilation(unknown, structure=np.ones((3, 3), dtype=bool))
        # Lethal cells that only unseen core cells explain: the obstacle lies in the unseen cells.
        unseen_core = core & unknown
        if unseen_core.any():
            orphans = lethal & explained & ~ndimage.binary_dilation(seen_core, structure=reach)
            if orphans.any():
                result |= unseen_core & ndimage.binary_dilation(orphans, structure=reach)
    return result


def _disc(radius_cells: float) -> npt.NDArray[np.bool_]:
    """Boolean disc of cell offsets within ``radius_cells`` (centre to centre)."""
    reach = math.floor(radius_cells + 1e-9)
    offsets = np.arange(-reach, reach + 1)
    disc: npt.NDArray[np.bool_] = np.hypot(offsets[:, None], offsets[None, :]) <= radius_cells + 1e-9
    return disc


class FootprintSearch:
    """Makes a costmap the search's: lethal wherever the padded rectangle's sides would meet the
    obstacle estimate (see the module docstring). Works on the bounding box of the lethal cells."""

    def __init__(self, footprint: Footprint, label_radius: float, lethal_cost: int) -> None:
        self.footprint = footprint
        self.label_radius_m = label_radius
        self.lethal_cost = lethal_cost

    @classmethod
    def from_config(cls, config: M4Config) -> FootprintSearch:
        return cls(Footprint.from_config(config), label_radius_m(config), config.planner.lethal_cost)

    def apply(self, grid: CostGrid, start_xy: tuple[float, float]) -> CostGrid:
        """``grid`` (a copy) with the cells within the half-width of the obstacle estimate set to
        ``lethal_cost``, except those within the half-width of ``start_xy``; ``grid`` itself when
        nothing changes."""
        data = np.asarray(grid.data)
        res = grid.resolution_m
        lethal = (data >= self.lethal_cost) & (data <= 100)
        rows, cols = np.nonzero(lethal)
        if len(rows) == 0:
            return grid
        reach_m = self.footprint.half_width_m
        margin = math.ceil((self.label_radius_m + reach_m) / res) + 2
        r0, r1 = max(int(rows.min()) - margin, 0), min(int(rows.max()) + margin + 1, data.shape[0])
        c0, c1 = max(int(cols.min()) - margin, 0), min(int(cols.max()) + margin + 1, data.shape[1])
        window = data[r0:r1, c0:c1]
        obstacles = obstacle_mask(lethal[r0:r1, c0:c1], res, self.label_radius_m, window == -1)
        near = ndimage.binary_dilation(obstacles, structure=_disc(reach_m / res))
        centre_x = grid.origin_x_m + (np.arange(c0, c1) + 0.5) * res
        centre_y = grid.origin_y_m + (np.arange(r0, r1) + 0.5) * res
        near &= np.hypot(centre_x[None, :] - start_xy[0], centre_y[:, None] - start_xy[1]) > reach_m
        raise_to_lethal = near & (window >= 0) & (window < self.lethal_cost)
        if not raise_to_lethal.any():
            return grid
        result = data.copy()
        result[r0:r1, c0:c1][raise_to_lethal] = self.lethal_cost
        return CostGrid(result, res, grid.origin_x_m, grid.origin_y_m)


@numba.njit(cache=True, nogil=True)
def _hits(
    x: npt.NDArray[np.float64],
    y: npt.NDArray[np.float64],
    yaw: npt.NDArray[np.float64],
    obstacle_x: npt.NDArray[np.float64],
    obstacle_y: npt.NDArray[np.float64],
    half_length: float,
    half_width: float,
) -> npt.NDArray[np.int32]:
    hits = np.zeros(x.shape[0], dtype=np.int32)
    reach2 = half_length * half_length + half_width * half_width
    for i in range(x.shape[0]):
        c, s = math.cos(yaw[i]), math.sin(yaw[i])
        count = 0
        for k in range(obstacle_x.shape[0]):
            dx, dy = obstacle_x[k] - x[i], obstacle_y[k] - y[i]
            if dx * dx + dy * dy > reach2:
                continue
            if abs(c * dx + s * dy) <= half_length and abs(-s * dx + c * dy) <= half_width:
                count += 1
        hits[i] = count
    return hits


@numba.njit(cache=True, nogil=True)
def _clearance(
    x: float,
    y: float,
    yaw: float,
    obstacle_x: npt.NDArray[np.float64],
    obstacle_y: npt.NDArray[np.float64],
    half_length: float,
    half_width: float,
) -> float:
    c, s = math.cos(yaw), math.sin(yaw)
    best = np.inf
    for k in range(obstacle_x.shape[0]):
        dx, dy = obstacle_x[k] - x, obstacle_y[k] - y
        along = max(abs(c * dx + s * dy) - half_length, 0.0)
        across = max(abs(-s * dx + c * dy) - half_width, 0.0)
        best = min(best, math.hypot(along, across))
    return best


def footprint_hits(
    footprint: Footprint,
    x: npt.ArrayLike,
    y: npt.ArrayLike,
    yaw: npt.ArrayLike,
    obstacles_xy: npt.NDArray[np.float64],
) -> npt.NDArray[np.int32]:
    """Number of obstacle points (N, 2) inside the padded rectangle at each pose; poses of any shape
    (x, y in metres, yaw in radians, broadcast together)."""
    xs, ys, yaws = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (x, y, yaw)))
    points = np.ascontiguousarray(obstacles_xy, dtype=np.float64).reshape(-1, 2)
    hits = _hits(
        np.ascontiguousarray(xs).ravel(),
        np.ascontiguousarray(ys).ravel(),
        np.ascontiguousarray(yaws).ravel(),
        np.ascontiguousarray(points[:, 0]),
        np.ascontiguousarray(points[:, 1]),
        footprint.half_length_m,
        footprint.half_width_m,
    )
    return hits.reshape(xs.shape)


def footprint_clearance_m(
    footprint: Footprint, x: float, y: float, yaw: float, obstacles_xy: npt.NDArray[np.float64]
) -> float:
    """Distance (m) from the padded rectangle at one pose to the nearest obstacle point (0 inside;
    infinite when there is none)."""
    points = np.ascontiguousarray(obstacles_xy, dtype=np.float64).reshape(-1, 2)
    return float(
        _clearance(
            x,
            y,
            yaw,
            np.ascontiguousarray(points[:, 0]),
            np.ascontiguousarray(points[:, 1]),
            footprint.half_length_m,
            footprint.half_width_m,
        )
    )
