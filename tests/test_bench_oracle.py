"""The missions bench's oracle on small true worlds: a ground route where one exists, at 150 J/m,
none through a wall or over cloth, flying at what the simulator charges for it, and the cheaper of
the ground route and flying per leg; no route over ground on which the simulator's wheels have
no grip."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import yaml

from benchmarks.oracle import oracle_legs
from m4bt.clock import ManualClock
from m4bt.config import M4Config
from m4bt.planning.energy import aerial_energy_j
from m4bt.sim.robot import SimRobot
from m4bt.sim.world import load_world
from m4bt.types import Mode

CONFIG = M4Config()


def world_file(tmp_path: Path, features: list[dict[str, object]]) -> Path:
    path = tmp_path / "world.yaml"
    world = {"size_m": [8.0, 4.0], "start": {"x": 1.0, "y": 2.0, "yaw_rad": 0.0}, "features": features}
    path.write_text(yaml.safe_dump({"world": world}), encoding="utf-8")
    return path


def test_open_floor_has_a_straight_ground_route_at_the_drive_energy(tmp_path: Path) -> None:
    world = load_world(world_file(tmp_path, []), CONFIG)
    (leg,) = oracle_legs(world, CONFIG, (1.0, 2.0), ((7.0, 2.0),))
    drive_j_per_m = CONFIG.energy.drive_power_w / CONFIG.energy.drive_speed_mps
    assert leg.ground_route and leg.ground_cheaper
    assert leg.ground_j == pytest.approx(6.0 * drive_j_per_m, rel=0.03)
    climb_s = CONFIG.flight.clearance_m / CONFIG.flight.vertical_speed_mps
    climb_and_descent_j = 2 * climb_s * CONFIG.energy.flight_power_w
    assert leg.aerial_j == pytest.approx(aerial_energy_j(6.0, CONFIG.energy) + climb_and_descent_j)
    assert leg.best_j == leg.ground_j


def test_flying_costs_what_the_simulator_charges_for_the_same_hop(tmp_path: Path) -> None:
    wall = {"type": "wall", "x0": 4.0, "y0": 0.0, "x1": 4.0, "y1": 4.0, "height_m": 0.6}
    world = load_world(world_file(tmp_path, [wall]), CONFIG)
    (leg,) = oracle_legs(world, CONFIG, (1.0, 2.0), ((7.0, 2.0),))
    robot = SimRobot(world, ManualClock(), CONFIG)
    robot.transform(Mode.AERIAL)
    robot.step(CONFIG.sim.transform_duration_s)
    landed = robot.fly_to(7.0, 2.0)
    while not landed.done():
        robot.step(0.1)
    robot.transform(Mode.GROUND)
    robot.step(CONFIG.sim.transform_duration_s)
    assert landed.result() is True
    charged_j = sum(robot.energy_by_mode_j().values())
    assert leg.aerial_j == pytest.approx(charged_j, rel=1e-3)
    assert leg.aerial_j > aerial_energy_j(6.0, CONFIG.energy) + 2000.0  # the climb over the wall counts


def test_a_wall_across_the_world_leaves_only_flying(tmp_path: Path) -> None:
    wall = {"type": "wall", "x0": 4.0, "y0": 0.0, "x1": 4.0, "y1": 4.0}
    world = load_world(world_file(tmp_path, [wall]), CONFIG)
    (leg,) = oracle_legs(world, CONFIG, (1.0, 2.0), ((7.0, 2.0),))
    assert not leg.ground_route and not leg.ground_cheaper
    assert math.isinf(leg.ground_j) and leg.best_j == leg.aerial_j


def test_a_gap_narrower_than_the_footprint_is_no_route_and_a_leg_past_it_drives(
    tmp_path: Path,
) -> None:
    walls = [
        {"type": "wall", "x0": 4.0, "y0": 0.0, "x1": 4.0, "y1": 1.8},
        {"type": "wall", "x0": 4.0, "y0": 2.25, "x1": 4.0, "y1": 4.0},  # a 0.35 m gap
    ]
    world = load_world(world_file(tmp_path, walls), CONFIG)
    legs = oracle_legs(world, CONFIG, (1.0, 2.0), ((7.0, 2.0), (7.0, 3.0)))
    assert not legs[0].ground_route
    assert legs[1].ground_route and legs[1].ground_cheaper  # the second leg starts past the wall


@pytest.mark.parametrize("centre_y", [2.0, 2.01, 2.02, 2.03])
def test_a_gap_a_little_wider_than_the_robot_is_a_ground_route(tmp_path: Path, centre_y: float) -> None:
    """A 0.65 m gap (0.12 m wider than the robot): the footprint disc's free band through it is two
    or three of the terrain's 0.02 m cells wide, wherever the gap lies on the grid (pooled onto the
    0.1 m costmap grid, or the 0.04 m one, the oracle closed it)."""
    half = 0.325
    walls = [  # wall boxes are 0.1 m thick and reach 0.05 m past their ends
        {"type": "wall", "x0": 4.0, "y0": 0.0, "x1": 4.0, "y1": centre_y - half - 0.05},
        {"type": "wall", "x0": 4.0, "y0": centre_y + half + 0.05, "x1": 4.0, "y1": 4.0},
    ]
    world = load_world(world_file(tmp_path, walls), CONFIG)
    (leg,) = oracle_legs(world, CONFIG, (1.0, 2.0), ((7.0, 2.0),))
    assert leg.ground_route and leg.ground_cheaper
    assert leg.ground_m == pytest.approx(6.0, abs=0.15)  # straight through the gap


@pytest.mark.parametrize(("slip_fraction", "drivable"), [(1.0, False), (0.4, True)])
def test_rubble_the_wheels_cannot_grip_is_no_ground_route(
    tmp_path: Path, slip_fraction: float, drivable: bool
) -> None:
    """Rubble of 3 cm stones across the world passes the capability rules; with the simulator's slip at 1.0
    (the shipped stuck_on_rubble mission's setting) a wheel on it moves nothing, so only flying is
    left; at the default slip (0.4) it is driven."""
    rubble = {
        "type": "rubble",
        "x": 4.0,
        "y": 2.0,
        "radius_m": 2.5,
        "stone_size_m": 0.03,
        "count": 8000,
        "seed": 1,
    }
    world = load_world(world_file(tmp_path, [rubble]), CONFIG)
    config = dataclasses.replace(
        CONFIG, sim=dataclasses.replace(CONFIG.sim, rubble_slip_fraction=slip_fraction)
    )
    (leg,) = oracle_legs(world, config, (1.0, 2.0), ((7.0, 2.0),))
    assert leg.ground_route is drivable
    if drivable:
        assert leg.ground_m == pytest.approx(6.0, abs=0.15)
