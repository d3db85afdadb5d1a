"""ModeSelector: energies in joules, hysteresis gamma, the impassable check."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from m4bt.config import EnergyConfig, FlightConfig, ModeConfig
from m4bt.planning.energy import path_metrics as energy_path_metrics
from m4bt.planning.modes import ModeSelector
from m4bt.types import CostGrid, Mode, PlanResult, ReasonCode

SELECTOR = ModeSelector(ModeConfig(), EnergyConfig())


def test_aerial_energy_is_400_j_per_m_plus_two_transformations_and_the_climb() -> None:
    climb_and_descent_j = 2 * 1.0 / 0.5 * 600.0  # 1 m of clearance at 0.5 m/s, up and down, at 600 W
    assert SELECTOR.aerial_energy_j((0.0, 0.0), (3.0, 4.0)) == pytest.approx(
        5.0 * 400.0 + 2 * 300.0 + climb_and_descent_j
    )
    assert SELECTOR.aerial_energy_j((1.0, 1.0), (1.0, 1.0)) == pytest.approx(600.0 + climb_and_descent_j)
    higher = ModeSelector(ModeConfig(), EnergyConfig(), FlightConfig(clearance_m=2.0, vertical_speed_mps=1.0))
    assert higher.aerial_energy_j((1.0, 1.0), (1.0, 1.0)) == pytest.approx(600.0 + 2 * 2.0 / 1.0 * 600.0)
    thesis = ModeSelector(ModeConfig(count_climb=False), EnergyConfig())
    assert thesis.aerial_energy_j((0.0, 0.0), (3.0, 4.0)) == pytest.approx(5.0 * 400.0 + 2 * 300.0)


def test_a_hop_whose_cruise_is_cheaper_than_the_ground_but_not_with_the_climb_drives() -> None:
    ground_j = 20.0 * 150.0  # a 20 m ground route round an obstacle: 3,000 J
    start, goal = (0.0, 0.0), (5.0, 0.0)  # the hop: 2,600 J without the climb, 5,000 J with it
    assert not SELECTOR.prefer_aerial(Mode.GROUND, ground_j, SELECTOR.aerial_energy_j(start, goal))
    thesis = ModeSelector(ModeConfig(count_climb=False), EnergyConfig())
    assert thesis.prefer_aerial(Mode.GROUND, ground_j, thesis.aerial_energy_j(start, goal))


def test_hysteresis_gamma() -> None:
    aerial = 1000.0
    assert SELECTOR.prefer_aerial(Mode.GROUND, 1001.0, aerial)
    assert not SELECTOR.prefer_aerial(Mode.GROUND, 999.0, aerial)
    # Once aerial, ground must be cheaper than 0.8 * aerial to go back.
    assert SELECTOR.prefer_aerial(Mode.AERIAL, 900.0, aerial)
    assert SELECTOR.prefer_aerial(Mode.AERIAL, 800.0, aerial)
    assert not SELECTOR.prefer_aerial(Mode.AERIAL, 799.0, aerial)


def test_no_ground_path_prefers_aerial_and_nan_keeps_the_mode() -> None:
    assert SELECTOR.prefer_aerial(Mode.GROUND, math.inf, 5000.0)
    assert SELECTOR.prefer_aerial(Mode.AERIAL, math.inf, 5000.0)
    assert not SELECTOR.prefer_aerial(Mode.GROUND, math.nan, 5000.0)
    assert SELECTOR.prefer_aerial(Mode.AERIAL, 100.0, math.nan)


def test_free_floor_ground_is_cheaper_than_flying_the_same_hop() -> None:
    distance = 5.0
    ground = distance * 150.0
    assert not SELECTOR.prefer_aerial(
        Mode.GROUND, ground, SELECTOR.aerial_energy_j((0.0, 0.0), (distance, 0.0))
    )


def plan_with_max_cost(max_cost: int, reason: ReasonCode = ReasonCode.NONE) -> PlanResult:
    return PlanResult(reason=reason, waypoints=np.zeros((2, 2)), max_cost=max_cost)


def test_impassable_when_the_max_cost_exceeds_80() -> None:
    assert not SELECTOR.impassable(plan_with_max_cost(80))
    assert SELECTOR.impassable(plan_with_max_cost(81))
    assert not SELECTOR.impassable(plan_with_max_cost(99, ReasonCode.NO_PATH))


def test_impassable_ahead_leaves_out_the_ground_under_the_robot() -> None:
    """Read on the costmap, the path's first metres (the robot's own ring of unseen, dear ground)
    and unknown cells are not judged; a dear cell farther on is."""
    data = np.zeros((10, 40), dtype=np.int8)
    data[:, 0:5] = 95  # the ring round the robot at x < 0.5
    data[:, 20:22] = -1  # unknown at x in [2.0, 2.2)
    grid = CostGrid(data, 0.1, 0.0, 0.0)
    path = PlanResult(ReasonCode.NONE, np.array([[0.05, 0.5], [3.95, 0.5]]), max_cost=95)
    assert SELECTOR.impassable(path)  # the plan's own maximum counts the ring
    assert not SELECTOR.impassable(path, grid, skip_m=0.66)
    data[5, 30] = 85
    assert SELECTOR.impassable(path, grid, skip_m=0.66)
    assert not SELECTOR.impassable(PlanResult(ReasonCode.NO_PATH, np.zeros((0, 2))), grid, 0.66)


def test_the_decision_can_judge_unseen_ground_as_free_floor() -> None:
    """With modes.unknown_ground_cost 0 the ground side of the decision counts unseen cells as
    free floor (150 J/m), the least they can cost; -1 keeps the plan's own cells."""
    data = np.full((10, 60), -1, dtype=np.int8)
    data[:, :10] = 20  # 1 m of seen ground at cost 20, then 5 m unseen
    grid = CostGrid(data, 0.1, 0.0, 0.0)
    plan = PlanResult(ReasonCode.NONE, np.array([[0.05, 0.5], [5.95, 0.5]]), length_m=5.9, energy_j=1234.0)
    thesis = ModeSelector(dataclasses.replace(ModeConfig(), terrain_energy_weight=None), EnergyConfig())
    assert thesis.ground_energy_j(plan, grid) == 1234.0
    optimistic = ModeSelector(dataclasses.replace(ModeConfig(), unknown_ground_cost=0), EnergyConfig())
    per_m = 150.0
    expected = per_m * 0.95 * (1 + 1.0 * 0.2) + per_m * (5.9 - 0.95)
    assert optimistic.ground_energy_j(plan, grid) == pytest.approx(expected, rel=0.03)
    assert math.isinf(optimistic.ground_energy_j(PlanResult(ReasonCode.NO_PATH, np.zeros((0, 2))), grid))


def test_the_decision_counts_terrain_as_drive_energy_not_as_the_planners_preference() -> None:
    """The plan's objective weighs terrain by w_t (20); the decision rescales that share to w_e
    (modes.terrain_energy_weight, 1): 10 m at cost 50 is 150 * 10 * (1 + 0.5) J, not 150 * 10 * 11."""
    grid = CostGrid(np.full((10, 110), 50, dtype=np.int8), 0.1, 0.0, 0.0)
    waypoints = np.array([[0.05, 0.5], [10.05, 0.5]])
    plan_energy = EnergyConfig()
    metrics = energy_path_metrics(grid, waypoints, plan_energy)
    assert metrics.energy_j == pytest.approx(150.0 * 10 * 11, rel=1e-6)
    plan = PlanResult(ReasonCode.NONE, waypoints, length_m=metrics.length_m, energy_j=metrics.energy_j)
    assert SELECTOR.ground_energy_j(plan) == pytest.approx(150.0 * 10 * 1.5, rel=1e-6)
    assert SELECTOR.ground_energy_j(plan, grid) == pytest.approx(150.0 * 10 * 1.5, rel=1e-6)
    aerial = SELECTOR.aerial_energy_j((0.05, 0.5), (10.05, 0.5))  # 7,000 J
    assert not SELECTOR.prefer_aerial(Mode.GROUND, SELECTOR.ground_energy_j(plan), aerial)
    thesis = ModeSelector(dataclasses.replace(ModeConfig(), terrain_energy_weight=None), plan_energy)
    assert thesis.prefer_aerial(Mode.GROUND, thesis.ground_energy_j(plan), aerial)
