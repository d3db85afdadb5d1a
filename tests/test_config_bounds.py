"""Every config field declares its unit and valid values; a bad value is refused once, when the
configuration is made or a mission loads, at the override's file:line:col with its dotted path."""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from m4bt.config import (
    BOUNDS,
    ConfigError,
    ControllerConfig,
    M4Config,
    PlannerConfig,
    apply_overrides,
    bounds_of,
    override_problems,
)

ROOT = Path(__file__).resolve().parents[1]
TREE = ROOT / "trees" / "default.yaml"


def leaf_fields(section: Any, prefix: str = "") -> list[tuple[str, dataclasses.Field[Any], Any]]:
    """(dotted path, field, value) of every non-section field of ``section``."""
    leaves = []
    for item in dataclasses.fields(section):
        value = getattr(section, item.name)
        dotted = f"{prefix}{item.name}"
        if dataclasses.is_dataclass(value):
            leaves += leaf_fields(value, f"{dotted}.")
        else:
            leaves.append((dotted, item, value))
    return leaves


def test_every_field_but_a_flag_declares_its_unit_and_bounds_and_its_default_obeys_them() -> None:
    leaves = leaf_fields(M4Config())
    assert len(leaves) > 250
    for dotted, item, value in leaves:
        if isinstance(value, bool):
            assert BOUNDS not in item.metadata, dotted
            continue
        bounds = item.metadata.get(BOUNDS)
        assert bounds is not None, f"{dotted} declares no unit and bounds"
        assert bounds.unit, dotted
        assert bounds.holds(value), f"{dotted}: default {value!r} outside {bounds.describe()}"
    assert bounds_of(M4Config().executive, "tick_rate_hz").describe() == "a number > 0 and <= 1000 (Hz)"


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        # One field out of its declared bounds (the checks that the services used to repeat).
        ({"energy": {"drive_speed_mps": 0.0}}, "'energy.drive_speed_mps': expected a number > 0 (m/s)"),
        ({"energy": {"terrain_weight": -1.0}}, "'energy.terrain_weight': expected a number >= 0"),
        ({"modes": {"hysteresis_gamma": 1.5}}, "'modes.hysteresis_gamma': expected a number > 0 and <= 1"),
        ({"planner": {"replan_hysteresis": -0.1}}, "'planner.replan_hysteresis'"),
        (
            {"planner": {"unknown_policy": "maybe"}},
            "'planner.unknown_policy': expected one of 'cost', 'lethal'",
        ),
        ({"planner": {"inflation_radius_m": -0.1}}, "'planner.inflation_radius_m'"),
        ({"planner": {"inflation_radius_m": math.nan}}, "'planner.inflation_radius_m'"),
        ({"planner": {"inflation_cost": -1}}, "'planner.inflation_cost'"),
        ({"planner": {"inflation_decay_per_m": -1.0}}, "'planner.inflation_decay_per_m'"),
        ({"planner": {"expansions_per_clock_check": 0}}, "'planner.expansions_per_clock_check'"),
        ({"controller": {"sim_time_s": 0.0}}, "'controller.sim_time_s'"),
        ({"controller": {"min_speed_mps": -0.1}}, "'controller.min_speed_mps'"),
        ({"controller": {"alignment_distance_m": 0.0}}, "'controller.alignment_distance_m'"),
        ({"sim": {"lio_position_noise_m": -0.1}}, "'sim.lio_position_noise_m'"),
        ({"sim": {"lio_rate_hz": 0.0}}, "'sim.lio_rate_hz'"),
        ({"sim": {"lidar_points_per_scan": 0}}, "'sim.lidar_points_per_scan'"),
        ({"sim": {"wheel_accel_limit_mps2": 0.0}}, "'sim.wheel_accel_limit_mps2'"),
        ({"sim": {"cloth_slip_fraction": 1.5}}, "'sim.cloth_slip_fraction'"),
        ({"robot": {"track_width_m": 0.0}}, "'robot.track_width_m'"),
        ({"elevation_map": {"fusion_backend": "cupy"}}, "'elevation_map.fusion_backend': expected one of"),
        # A zero measurement variance is an infinite Kalman weight (fusion divided by zero).
        (
            {"elevation_map": {"sensor_noise_factor": 0.0}},
            "'elevation_map.sensor_noise_factor': expected a number > 0",
        ),
        (
            {"elevation_map": {"min_point_distance_m": 0.0}},
            "'elevation_map.min_point_distance_m': expected a number > 0",
        ),
        ({"drive": {"motor_directions": [1, 1, 0, 1]}}, "'drive.motor_directions': expected one of -1, 1"),
        ({"morphology": {"ground_angles_deg": [0, 0, 0, 400]}}, "'morphology.ground_angles_deg'"),
        ({"morphology": {"position_tolerance_deg": 0.0}}, "'morphology.position_tolerance_deg'"),
        ({"ros": {"executive_controller": "ros1"}}, "'ros.executive_controller': expected one of"),
        ({"ros": {"map_frame": ""}}, "'ros.map_frame': expected a non-empty string"),
        # Values that are each valid but do not work together.
        (
            {"controller": {"min_speed_mps": 0.4, "max_speed_mps": 0.3}},
            "'controller.min_speed_mps': 0.4 m/s is above",
        ),
        ({"controller": {"trajectory_step_s": 1e-4}}, "'controller.trajectory_step_s': 17000 steps"),
        (
            {"planner": {"inflation_cost": 100}},
            "'planner.inflation_cost': 100 must be below planner.lethal_cost",
        ),
        ({"planner": {"lethal_cost": 40}}, "'planner.unknown_cost': 50 must be below planner.lethal_cost"),
        ({"elevation_map": {"min_height_m": 1.0, "max_height_m": 0.5}}, "'elevation_map.min_height_m'"),
        ({"elevation_map": {"resolution_m": 6.0}}, "do not fit in a 5 m map"),
        ({"elevation_map": {"resolution_m": 1e-6}}, "'elevation_map.length_m': 5e+06 cells per side"),
        ({"costmap": {"size_m": 1e6}}, "'costmap.size_m': 1e+07 cells per side"),
        (
            {"costmap": {"size_m": 409.6}, "elevation_map": {"resolution_m": 0.02}},
            "'costmap.size_m': 2.05e+04 cells per side of the costmap's detail",
        ),
        ({"costmap": {"critical_threshold": 0.9}}, "'costmap.critical_threshold': 0.9 must be below"),
        (
            {"costmap": {"edge_buffer_m": 2.5}},
            "'costmap.edge_buffer_m': two edge buffers of 2.5 m leave nothing",
        ),
        ({"traversability": {"patch_cells": 8}}, "'traversability.patch_cells': 8 cells vanish"),
        (
            {"traversability": {"training": {"scans_per_map": [9, 3]}}},
            "scans_per_map': [9, 3] is not [low, high]",
        ),
        ({"traversability": {"training": {"terrain_resolution_m": 1e-4}}}, "terrain_size_m': 7e+04 cells"),
        (
            {"sim": {"lidar_elevation_min_rad": 1.0, "lidar_elevation_max_rad": 0.5}},
            "'sim.lidar_elevation_min_rad'",
        ),
        ({"sim": {"lidar_min_range_m": 50.0}}, "'sim.lidar_min_range_m': must be below"),
        (
            {"drive": {"bus_watchdog_ms": 10}},
            "'drive.bus_watchdog_ms': expected a number >= 20 and <= 2540 (ms)",
        ),
        ({"drive": {"bus_watchdog_ms": 30}}, "'drive.bus_watchdog_ms': 30 is not a multiple of 20"),
        ({"drive": {"bus_watchdog_ms": 20}}, "must exceed one loop period (20.0 ms)"),
        (
            {"drive": {"motor_ids": [9, 9, 11, 12]}},
            "'drive.motor_ids': (9, 9, 11, 12) are not four distinct IDs",
        ),
        ({"morphology": {"joint_ids": [13, 13, 15, 16]}}, "'morphology.joint_ids'"),
        (
            {"morphology": {"aerial_angles_deg": [90, 90]}},
            "'morphology.aerial_angles_deg': 2 angles for 4 joints",
        ),
        ({"report": {"dpi": 600, "figure_width_in": 100}}, "report.png would be 60000 px wide"),
    ],
)
def test_a_bad_value_is_refused_with_its_dotted_path(overrides: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError) as refused:
        apply_overrides(M4Config(), overrides)
    assert message in str(refused.value)
    config, problems = override_problems(overrides)
    assert config == M4Config() and problems
    first_section = next(iter(overrides))
    assert problems[0].paths[0].startswith(first_section)


def test_every_bad_entry_of_a_mission_is_reported_not_only_the_first() -> None:
    _, problems = override_problems(
        {"energy": {"drive_speed_mps": -1}, "executive": {"tick_rate_hz": 0, "x": 1}}
    )
    assert [(p.paths[0], p.unknown_key) for p in problems] == [
        ("energy.drive_speed_mps", False),
        ("executive.tick_rate_hz", False),
        ("executive.x", True),
    ]


def test_values_that_only_work_together_may_be_given_together() -> None:
    config = apply_overrides(M4Config(), {"elevation_map": {"min_height_m": 2.0, "max_height_m": 3.0}})
    assert (config.elevation_map.min_height_m, config.elevation_map.max_height_m) == (2.0, 3.0)


def test_a_configuration_built_in_code_obeys_the_same_rules() -> None:
    with pytest.raises(ConfigError, match=r"'ControllerConfig\.sim_time_s': expected a number > 0 \(s\)"):
        ControllerConfig(sim_time_s=0.0)
    with pytest.raises(ConfigError, match=r"'planner\.inflation_cost': 100 must be below"):
        dataclasses.replace(M4Config(), planner=PlannerConfig(inflation_cost=100))
    with pytest.raises(ConfigError, match=r"'controller\.min_speed_mps'"):
        M4Config(controller=ControllerConfig(min_speed_mps=0.6))


def test_a_missing_weights_file_is_refused_and_an_existing_one_accepted(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"'traversability\.weights_path': no such file"):
        apply_overrides(M4Config(), {"traversability": {"weights_path": str(tmp_path / "none.pt")}})
    weights = tmp_path / "w.pt"
    weights.write_bytes(b"")
    config = apply_overrides(M4Config(), {"traversability": {"weights_path": str(weights)}})
    assert config.traversability.weights_path == str(weights)


def m4bt(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "m4bt", *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=120
    )


BAD_ENTRIES = [
    ("energy: {drive_speed_mps: -0.3}", "energy.drive_speed_mps", "expected a number > 0 (m/s), found -0.3"),
    ("controller: {max_speed_mps: -0.5}", "controller.max_speed_mps", "expected a number > 0 (m/s)"),
    ("executive: {tick_rate_hz: 0}", "executive.tick_rate_hz", "expected a number > 0 and <= 1000 (Hz)"),
    ("executive: {tick_rate_hz: .nan}", "executive.tick_rate_hz", "found nan"),
    ("costmap: {resolution_m: 0}", "costmap.resolution_m", "expected a number > 0 (m), found 0.0"),
    ("elevation_map: {resolution_m: 0.0}", "elevation_map.resolution_m", "expected a number > 0 (m)"),
    ("costmap: {size_m: 1000000}", "costmap.size_m", "1e+07 cells per side (size_m / resolution_m)"),
    ("elevation_map: {length_m: 1000000}", "elevation_map.length_m", "2.5e+07 cells per side"),
    ("traversability: {weights_path: missing.pt}", "traversability.weights_path", "no such file: missing.pt"),
    ("controller: {max_speed_mps: 0.3, min_speed_mps: 0.4}", "controller.min_speed_mps", "is above"),
]


def bad_mission(folder: Path, entry: str, dotted: str) -> str:
    """Write ``m.yaml`` with the config ``entry`` on line 6; the file:line:col of ``dotted``'s value."""
    line = f"  {entry}"
    (folder / "m.yaml").write_text(
        f"tree: {TREE}\n"
        "world: {size_m: [6.0, 3.0], start: {x: 1.0, y: 1.5, yaw_rad: 0.0}}\n"
        "goals: [[5.0, 1.5]]\n"
        "backend: sim\n"
        f"config:\n{line}\n"
    )
    key = dotted.rsplit(".", 1)[1]
    column = line.index(":", line.index(key)) + 3  # the value after "key: ", 1-based
    return f"m.yaml:6:{column}"


@pytest.mark.parametrize(("entry", "dotted", "message"), BAD_ENTRIES)
def test_validate_reports_a_bad_value_at_its_line(
    tmp_path: Path, entry: str, dotted: str, message: str
) -> None:
    where = bad_mission(tmp_path, entry, dotted)
    validated = m4bt("validate", "m.yaml", cwd=tmp_path)
    assert validated.returncode == 2  # bad input (docs/trees.md)
    assert f"{where}: config: '{dotted}': " in validated.stderr, validated.stderr
    assert message in validated.stderr and "Traceback" not in validated.stderr


@pytest.mark.parametrize(("entry", "dotted", "message"), [BAD_ENTRIES[3], BAD_ENTRIES[7], BAD_ENTRIES[8]])
def test_run_refuses_a_bad_value_before_anything_runs(
    tmp_path: Path, entry: str, dotted: str, message: str
) -> None:
    where = bad_mission(tmp_path, entry, dotted)
    run = m4bt("run", "m.yaml", "--quiet", cwd=tmp_path)
    assert run.returncode == 2  # bad input
    assert f"{where}: config: '{dotted}': " in run.stderr and message in run.stderr
    assert "Traceback" not in run.stderr and not (tmp_path / "runs").exists()
