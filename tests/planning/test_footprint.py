"""The footprint module: the obstacle estimate of a lethal band, the search that keeps the robot's
rectangle clear of it, and the rectangle checks themselves."""

from __future__ import annotations

import math

import numpy as np
import pytest

from m4bt.config import EnergyConfig, M4Config, PlannerConfig
from m4bt.planning.astar import GroundPlanner
from m4bt.planning.footprint import (
    FootprintSearch,
    footprint_clearance_m,
    footprint_hits,
    obstacle_mask,
)
from m4bt.planning.shape import Footprint, label_radius_m
from m4bt.types import CostGrid, ReasonCode

CONFIG = M4Config()
RES = 0.1
PLANNER = PlannerConfig(lethal_cost=81, unknown_cost=5)


def test_the_footprint_and_the_labels_radius_come_from_the_robots_geometry() -> None:
    footprint = Footprint.from_config(CONFIG)
    assert footprint.length_m == pytest.approx(0.36 + 2 * 0.076)
    assert footprint.width_m == pytest.approx(0.47 + 0.06)
    assert footprint.half_width_m == pytest.approx(0.265 + CONFIG.controller.footprint_padding_m)
    assert footprint.circumscribed_radius_m > footprint.inscribed_radius_m
    assert label_radius_m(CONFIG) == pytest.approx(0.285)


def test_the_obstacle_estimate_of_a_band_is_its_core_and_thin_lines_stay() -> None:
    lethal = np.zeros((30, 30), dtype=bool)
    lethal[5:12, 5:25] = True  # a band 0.7 m thick round something
    lethal[20, 5:25] = True  # a one-cell line (no core explains it)
    estimate = obstacle_mask(lethal, RES, label_radius_m(CONFIG))
    # The core starts three cells in (0.3 m; the labels' radius is 0.285 m).
    assert estimate[7:10, 7:23].all() and not estimate[6, 10].any() and not estimate[10, 10].any()
    assert estimate[20, 5:25].all()  # kept
    assert not (estimate & ~lethal).any()  # never more than the lethal cells


def test_a_band_whose_far_side_is_unseen_is_eroded_from_its_seen_edge() -> None:
    """A wall seen from the room: a lethal band 0.4 m thick (the wall and the labels' disc) with
    nothing mapped behind it. Unseen cells count towards the core, so the estimate starts 0.2 m
    in from the band's seen edge; without them the whole band would stay (no disc fits in it),
    counting the label radius twice and closing a passage beside it."""
    lethal = np.zeros((30, 30), dtype=bool)
    unknown = np.zeros((30, 30), dtype=bool)
    unknown[:6, :] = True  # behind the wall
    lethal[6:10, :] = True  # the band, seen edge at row 10
    radius = label_radius_m(CONFIG)
    assert obstacle_mask(lethal, RES, radius)[6:10, 5:25].all()  # kept whole
    estimate = obstacle_mask(lethal, RES, radius, unknown)
    assert estimate[6:8, 5:25].all() and not estimate[8:10, :].any()
    assert not (estimate & ~lethal).any()  # unseen cells are never obstacles themselves
    line = np.zeros((30, 30), dtype=bool)
    line[15, 5:25] = True  # a bare line in the open stays, unseen ground beside it or not
    assert obstacle_mask(line, RES, radius, unknown)[15, 5:25].all()


def wall_with_gap(gap_m: float, thickness_cells: int = 6) -> CostGrid:
    """A lethal band across x from 2.0 m (a C-space band round a thin wall, or with one cell a
    bare line of another costmap's kind), with a gap in it centred at y = 2.0."""
    data = np.zeros((40, 60), dtype=np.int8)
    data[:, 20 : 20 + thickness_cells] = 100
    half = round(gap_m / RES / 2)
    data[20 - half : 20 + half, 20 : 20 + thickness_cells] = 0
    return CostGrid(data, RES, 0.0, 0.0)


@pytest.mark.parametrize(("gap_m", "thickness_cells", "found"), [(0.4, 1, False), (1.2, 6, True)])
def test_the_search_keeps_the_rectangle_off_the_obstacle_estimate(
    gap_m: float, thickness_cells: int, found: bool
) -> None:
    """A 0.4 m gap in a bare lethal line: the point planner takes it, but the rectangle (0.57 m
    wide with its padding) cannot pass, so the footprint search finds no path (the robot must fly,
    not scrape). A wide gap in a band it takes, keeping the half-width from the estimate."""
    grid = wall_with_gap(gap_m, thickness_cells)
    planner = GroundPlanner(PLANNER, EnergyConfig())
    search = FootprintSearch.from_config(CONFIG)
    assert planner.plan(grid, (0.5, 2.0), (5.5, 2.0)).found  # the point planner goes through both
    result = planner.plan(search.apply(grid, (0.5, 2.0)), (0.5, 2.0), (5.5, 2.0))
    assert result.found is found
    if found:
        obstacles = np.argwhere(obstacle_mask(grid.data >= 81, RES, label_radius_m(CONFIG)))
        centres = (obstacles[:, ::-1] + 0.5) * RES
        cells = (result.cells[:, ::-1] + 0.5) * RES
        gaps = np.hypot(*(cells[:, None, :] - centres[None, :, :]).transpose(2, 0, 1)).min(axis=1)
        assert gaps.min() >= search.footprint.half_width_m - 1e-9


def test_the_robot_standing_close_to_an_obstacle_can_still_leave() -> None:
    data = np.zeros((40, 40), dtype=np.int8)
    data[:, 20:26] = 100
    grid = CostGrid(data, RES, 0.0, 0.0)
    start = (1.75, 2.0)  # 0.25 m from the band's core: within the half-width
    searched = FootprintSearch.from_config(CONFIG).apply(grid, start)
    result = GroundPlanner(PLANNER, EnergyConfig()).plan(searched, start, (0.5, 2.0))
    assert result.found


def test_a_goal_the_footprint_cannot_occupy_is_refused() -> None:
    """A goal 0.2 m from a thin lethal line: free for the point planner, but the rectangle centred
    there would hold the line, so the search refuses it (the tree then flies, NO_PATH)."""
    data = np.zeros((40, 60), dtype=np.int8)
    data[:, 30] = 100  # x in [3.0, 3.1)
    grid = CostGrid(data, RES, 0.0, 0.0)
    planner = GroundPlanner(PLANNER, EnergyConfig())
    assert planner.plan(grid, (0.5, 2.0), (2.85, 2.0)).found
    searched = FootprintSearch.from_config(CONFIG).apply(grid, (0.5, 2.0))
    assert planner.plan(searched, (0.5, 2.0), (2.85, 2.0)).reason is ReasonCode.GOAL_LETHAL


def test_hits_and_clearance_of_the_rectangle() -> None:
    footprint = Footprint(length_m=0.5, width_m=0.3)
    obstacle = np.array([[0.4, 0.0]])
    assert footprint_hits(footprint, 0.0, 0.0, 0.0, obstacle) == 0
    assert footprint_hits(footprint, 0.2, 0.0, 0.0, obstacle) == 1
    assert footprint_hits(footprint, 0.3, 0.0, math.pi / 2, obstacle) == 1  # turned: 0.15 wide
    assert footprint_hits(footprint, 0.0, 0.0, math.pi / 2, obstacle) == 0
    assert footprint_clearance_m(footprint, 0.0, 0.0, 0.0, obstacle) == pytest.approx(0.15)
    assert footprint_clearance_m(footprint, 0.0, 0.0, 0.0, np.zeros((0, 2))) == math.inf


def test_a_band_wider_than_its_lethal_cells_explains_the_lethal_tongue_at_a_corner() -> None:
    """The network's lethal cells lie inside the labels' edge (where T crosses 0.5), and round an
    obstacle's corner they can run out in a thin tongue. Eroded from the lethal cells alone, the
    core shrinks away from the corner and the tongue is left unexplained: an obstacle of its own,
    in the way. Eroded from the band, the core sits on the obstacle and explains it."""
    fine = 0.04
    radius = label_radius_m(CONFIG)
    lethal = np.zeros((60, 60), dtype=bool)
    band = np.zeros((60, 60), dtype=bool)
    band[10:40, 10:40] = True  # the obstacle and the labels' disc round it (1.2 m a side)
    lethal[16:34, 16:34] = True  # the lethal cells, 0.24 m inside the band's edge ...
    lethal[34:40, 24:26] = True  # ... but for a tongue out to the edge
    without = obstacle_mask(lethal, fine, radius)
    with_band = obstacle_mask(lethal, fine, radius, band=band)
    assert without[36:40, 24:26].all()  # the tongue's tip stays an obstacle
    assert not with_band[34:40, 24:26].any()  # explained by the core
    assert with_band[20:30, 20:30].all() and not (with_band & ~lethal).any()


def test_a_band_cell_a_quantised_edge_beyond_the_labels_radius_is_explained_and_a_speck_stays() -> None:
    """The band's edge and the core's are both cells: the band's tip round a corner can lie a cell
    more than the labels' radius from the core and is still the band, while a speck two cells
    farther is an obstacle of its own."""
    fine = 0.04
    radius = label_radius_m(CONFIG)
    band = np.zeros((60, 60), dtype=bool)
    band[10:40, 10:40] = True  # the obstacle and the labels' disc round it
    core_edge_row = 39 - math.floor((radius - fine / 2) / fine + 1e-9)  # the core's last row
    lethal = band.copy()
    tip_row = core_edge_row + math.floor(radius / fine) + 1  # 0.32 m past the core: one cell beyond
    lethal[40 : tip_row + 1, 25] = True  # a tongue of lethal cells out to the tip
    lethal[tip_row + 3, 25] = True  # a speck two cells past the tip
    estimate = obstacle_mask(lethal, fine, radius, band=band | lethal)
    assert not estimate[40 : tip_row + 1, 25].any()  # the tongue and its tip: explained
    assert estimate[tip_row + 3, 25]  # the speck: an obstacle of its own


def test_a_thin_band_before_unseen_cells_keeps_its_far_edge_as_the_obstacle() -> None:
    """On the 0.04 m detail: a lethal band only 0.16 m thick (less than the labels' radius) with
    unseen cells right behind it, as the map holds a wall whose foot it cannot see. No seen cell
    has a core, and the unseen ones just behind the band do not either (their disc reaches the
    free floor): the band's far edge, beside the unseen cells, is where the obstacle may begin, so
    it is in the estimate; the free floor never is. [!] Without it the estimate began 0.1 m behind
    the band, and a robot turning on the spot beside the wall in generated world 14 (in a trial of
    narrower passages) swept a corner into it."""
    fine = 0.04
    lethal = np.zeros((40, 40), dtype=bool)
    unknown = np.zeros((40, 40), dtype=bool)
    lethal[21:25, :] = True
    unknown[25:, :] = True
    estimate = obstacle_mask(lethal, fine, label_radius_m(CONFIG), unknown, band=lethal.copy())
    assert estimate[24, :].all()  # the band's far edge
    assert not estimate[:21, :].any()  # the free floor in front of it
