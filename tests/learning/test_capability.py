"""The capability model of M4 in ground mode (training labels) and the geometric baseline."""

import math

import numpy as np
import pytest

from m4bt.config import M4Config
from m4bt.learning.capability import CapabilityLabels, capability_labels, geometric_baseline
from m4bt.perception.steps import CapabilityLimits, disc
from m4bt.sim.terrain import Box, Cloth, Gap, Ramp, Rubble, Terrain

CONFIG = M4Config()
LIMITS = CapabilityLimits.of(
    CONFIG.traversability.capability, CONFIG.robot.track_width_m, CONFIG.robot.ground_clearance_m
)


def labels_of(features: list, size_m: float = 6.0) -> CapabilityLabels:
    return capability_labels(Terrain.flat(size_m, size_m, 0.02).apply(features), LIMITS)


def test_limits_come_from_the_track_and_the_clearance() -> None:
    assert LIMITS.footprint_radius_m == pytest.approx(0.47 / 2 + 0.05)
    assert LIMITS.step_limit_m == pytest.approx(0.075)
    low_clearance = CapabilityLimits.of(CONFIG.traversability.capability, 0.47, ground_clearance_m=0.05)
    assert low_clearance.step_limit_m == 0.05  # an edge may never exceed the clearance


def test_steps_against_the_limit_and_the_footprint() -> None:
    labels = labels_of([Box(1.0, 0.0, 0.4, 0.4, 0.12), Box(-1.5, 0.0, 1.2, 1.2, 0.05)])
    assert labels.at(0.0, 1.5) == 1.0  # open floor
    assert labels.at(1.0, 0.0) == 0.0  # on the 12 cm box
    assert labels.at(1.0, 0.2 + 0.26) == 0.0  # footprint still over its edge
    assert labels.at(1.0, 0.2 + 0.32) == 1.0  # clear of it
    assert labels.at(-1.5, 0.0) == 1.0 and labels.at(-2.1, 0.0) == 1.0  # on and over a 5 cm step
    assert labels.step[labels.terrain.cell_index(1.0, 0.4)[:2]]


def test_slope_roughness_cloth_and_gap() -> None:
    gentle = Ramp(-2.0, -1.5, 0.0, 1.0, 1.2, math.tan(math.radians(15.0)), top_length_m=0.8)
    steep = Ramp(-2.0, 1.5, 0.0, 1.0, 1.2, math.tan(math.radians(25.0)), top_length_m=0.8)
    labels = labels_of(
        [
            gentle,
            steep,
            Rubble(1.5, -1.5, 0.6, 0.16, 150, seed=2),
            Cloth(1.5, 1.5, 1.0, 1.0),
            Gap(0.0, 0.0, 0.6, 0.3, 0.3),
        ]
    )
    assert labels.at(-1.5, -1.5) == 1.0 and labels.slope_rad[
        labels.terrain.cell_index(-1.5, -1.5)[:2]
    ] == pytest.approx(math.radians(15.0), abs=1e-3)
    assert labels.at(-1.5, 1.5) == 0.0 and labels.slope[labels.terrain.cell_index(-1.5, 1.5)[:2]]
    assert labels.at(1.5, -1.5) == 0.0 and labels.roughness[labels.terrain.cell_index(1.5, -1.5)[:2]]
    assert labels.at(1.5, 1.5) == 0.0 and labels.loose_cover[labels.terrain.cell_index(1.5, 1.5)[:2]]
    assert labels.at(1.5, 1.5 - 0.5 - 0.27) == 0.0 and labels.at(1.5, 1.5 - 0.5 - 0.3) == 1.0
    assert labels.at(0.0, 0.0) == 0.0 and labels.at(0.0, 0.6) == 1.0  # a gap's rim is an edge


def test_labels_are_undefined_where_the_footprint_leaves_the_terrain() -> None:
    labels = labels_of([], size_m=2.0)
    assert labels.at(0.0, 0.0) == 1.0
    assert np.isnan(labels.at(0.9, 0.0)) and np.isnan(labels.at(5.0, 0.0))
    assert labels.at(np.zeros((2, 3)), np.zeros((2, 3))).shape == (2, 3)


def test_geometric_baseline_scores_slope_and_steps_on_a_map() -> None:
    res = 0.04
    n = 60
    centres = (np.arange(n) + 0.5) * res
    x, _ = np.meshgrid(centres, centres)
    ramp = (np.tan(math.radians(10.0)) * x).astype(np.float32)
    valid = np.ones((n, n), bool)
    score = geometric_baseline(ramp, valid, res, LIMITS)
    assert score[30, 30] == pytest.approx(math.radians(10.0) / LIMITS.slope_limit_rad, rel=0.02)
    stepped = np.where(x > 1.2, 0.1, 0.0).astype(np.float32)
    stepped_score = geometric_baseline(stepped, valid, res, LIMITS)
    assert stepped_score[30, 30] > 1.0 and stepped_score[30, 5] < 0.2
    holes = valid.copy()
    holes[30, 30] = False
    assert np.isnan(geometric_baseline(stepped, holes, res, LIMITS)[30, 30])
    assert np.isfinite(geometric_baseline(stepped, holes, res, LIMITS)[30, 31])


def test_disc_kernel_holds_the_cells_within_the_radius() -> None:
    kernel = disc(0.1, 0.04)
    assert kernel.shape == (5, 5) and kernel[2, 2] == 1 and kernel[0, 0] == 0 and kernel[0, 2] == 1
