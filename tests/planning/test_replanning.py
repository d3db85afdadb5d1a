"""PathKeeper: the current path is kept while valid and not clearly worse, so it does not flap."""

from __future__ import annotations

import numpy as np
import pytest

from m4bt.config import EnergyConfig, PlannerConfig
from m4bt.planning.astar import GroundPlanner
from m4bt.planning.energy import path_metrics
from m4bt.planning.replanning import PathKeeper
from m4bt.types import CostGrid, PlanResult, ReasonCode

ENERGY = EnergyConfig()
PLANNER = PlannerConfig()


def two_routes(upper_cost: int, lower_cost: int) -> CostGrid:
    """A block in the middle, one corridor above it and one below, each with a 0.5 m patch of
    the given cost."""
    data = np.zeros((21, 40), dtype=np.int8)
    data[5:16, 10:30] = 100
    data[16:, 18:23] = upper_cost
    data[:5, 18:23] = lower_cost
    return CostGrid(data, 0.1, 0.0, 0.0)


START, GOAL = (0.25, 1.05), (3.85, 1.05)


def plan(grid: CostGrid, start: tuple[float, float] = START) -> PlanResult:
    return GroundPlanner(PLANNER, ENERGY).plan(grid, start, GOAL)


def above(result: PlanResult) -> bool:
    return bool(result.waypoints[:, 1].max() > 1.6)


def test_without_a_current_path_the_new_one_is_taken() -> None:
    new = plan(two_routes(0, 1))
    assert PathKeeper(PLANNER, ENERGY).choose(None, new, two_routes(0, 1)) is new


def test_keeps_the_current_path_within_the_hysteresis() -> None:
    keeper = PathKeeper(PLANNER, ENERGY)
    first_grid, second_grid = two_routes(0, 1), two_routes(1, 0)
    current = plan(first_grid)
    new = plan(second_grid)
    assert above(current) and not above(new)
    current_now = path_metrics(second_grid, current.waypoints, ENERGY, PLANNER).energy_j
    assert new.energy_j < current_now <= new.energy_j * (1 + PLANNER.replan_hysteresis)
    kept = keeper.choose(current, new, second_grid)
    assert above(kept)
    assert kept.energy_j == pytest.approx(current_now)
    assert kept.terrain_cost > current.terrain_cost  # measured on the latest grid


def test_switches_when_the_new_path_is_clearly_cheaper() -> None:
    keeper = PathKeeper(PLANNER, ENERGY)
    current = plan(two_routes(0, 30))
    grid = two_routes(30, 0)
    new = plan(grid)
    assert keeper.choose(current, new, grid) is new


def test_switches_when_the_current_path_is_blocked() -> None:
    keeper = PathKeeper(PLANNER, ENERGY)
    current = plan(two_routes(0, 1))
    blocked = two_routes(0, 1)
    blocked.data[16:, 20] = 100
    new = plan(blocked)
    assert not above(new)
    assert keeper.choose(current, new, blocked) is new


def test_follows_the_robot_along_the_kept_path() -> None:
    keeper = PathKeeper(PLANNER, ENERGY)
    grid = two_routes(0, 0)
    current = plan(grid)
    robot = tuple(current.waypoints[1] + 0.3 * (current.waypoints[2] - current.waypoints[1]))
    new = plan(grid, start=robot)
    kept = keeper.choose(current, new, grid)
    assert kept.waypoints[0] == pytest.approx(new.waypoints[0])
    assert kept.length_m < current.length_m
    np.testing.assert_allclose(kept.waypoints[-1], current.waypoints[-1])


def test_drops_the_current_path_when_the_robot_left_it_or_the_goal_moved() -> None:
    keeper = PathKeeper(PLANNER, ENERGY)
    grid = two_routes(0, 0)
    current = plan(grid)
    away = GroundPlanner(PLANNER, ENERGY).plan(grid, (0.25, 0.15), GOAL)
    assert keeper.choose(current, away, grid) is away
    elsewhere = GroundPlanner(PLANNER, ENERGY).plan(grid, START, (3.85, 0.15))
    assert keeper.choose(current, elsewhere, grid) is elsewhere


def test_a_failed_new_plan_keeps_a_valid_current_path() -> None:
    keeper = PathKeeper(PLANNER, ENERGY)
    grid = two_routes(0, 0)
    current = plan(grid)
    timeout = PlanResult(reason=ReasonCode.TIMEOUT, waypoints=np.zeros((0, 2)))
    assert keeper.choose(current, timeout, grid).found
    walled = two_routes(0, 0)
    walled.data[:, 35] = 100
    assert keeper.choose(current, timeout, walled) is timeout


def test_turning_round_onto_a_slightly_cheaper_path_needs_the_reversal_hysteresis() -> None:
    """Robot just before the block, on the upper route: a lower route 5-25 % cheaper would turn it
    round, so the upper one is kept (a flat 5 % would have swapped); one cheaper by more than
    25 % is taken."""
    keeper = PathKeeper(PLANNER, ENERGY)
    start = (0.85, 1.05)
    current = plan(two_routes(0, 1), start)
    assert above(current)
    grid = two_routes(7, 0)
    new = plan(grid, start)
    assert not above(new)
    current_now = path_metrics(grid, current.waypoints, ENERGY, PLANNER).energy_j
    ratio = current_now / new.energy_j - 1.0
    assert PLANNER.replan_hysteresis < ratio <= PLANNER.replan_reversal_hysteresis
    assert above(keeper.choose(current, new, grid))
    dear_grid = two_routes(40, 0)
    dear_new = plan(dear_grid, start)
    assert path_metrics(dear_grid, current.waypoints, ENERGY, PLANNER).energy_j > dear_new.energy_j * (
        1 + PLANNER.replan_reversal_hysteresis
    )
    assert keeper.choose(current, dear_new, dear_grid) is dear_new


def test_after_turning_round_the_robot_does_not_turn_round_again_within_the_commit_distance() -> None:
    """The upper route closes (a noisy label on a narrow way), so the robot turns round onto the
    lower one; the upper route opens again, far cheaper. Within ``replan_reversal_commit_m`` of
    where it turned the robot keeps the lower route (a keeper that saw no turn would swap back);
    the lower route blocked is still dropped at once."""
    keeper = PathKeeper(PLANNER, ENERGY)
    start = (0.85, 1.05)
    upper = plan(two_routes(0, 1), start)
    assert above(upper)
    closed = two_routes(100, 40)
    lower = keeper.choose(upper, plan(closed, start), closed)
    assert not above(lower)
    reopened = two_routes(0, 40)
    upper_again = plan(reopened, start)
    assert above(upper_again)
    assert above(PathKeeper(PLANNER, ENERGY).choose(lower, upper_again, reopened))
    assert not above(keeper.choose(lower, upper_again, reopened))
    lower_blocked = two_routes(0, 100)
    assert keeper.choose(lower, plan(lower_blocked, start), lower_blocked).found
    assert above(keeper.choose(lower, plan(lower_blocked, start), lower_blocked))


def test_a_robot_that_cut_a_corner_of_its_path_is_not_sent_back_to_it() -> None:
    """The kept path turns a corner the robot has already cut (it drove an arc): its rest joins the
    path beyond the corner instead of stepping back to the nearest point behind the robot, so it
    never starts backwards and is not held by the reversal hysteresis."""
    grid = CostGrid(np.zeros((40, 100), dtype=np.int8), 0.1, 0.0, 0.0)
    goal = (9.05, 2.95)  # far enough that the step back costs less than the hysteresis
    current = PlanResult(
        reason=ReasonCode.NONE,
        waypoints=np.array([[1.15, 2.65], [1.07, 2.69], [1.15, 2.85], [1.25, 2.95], [1.65, 2.95], goal]),
    )
    robot = (1.25, 2.75)  # east of the corner at (1.15, 2.85), which the nearest point lies behind
    new = GroundPlanner(PLANNER, ENERGY).plan(grid, robot, goal)
    chosen = PathKeeper(PLANNER, ENERGY).choose(current, new, grid)
    assert np.all(np.diff(chosen.waypoints[:, 0]) >= -1e-9)  # never west, back to the passed corner
