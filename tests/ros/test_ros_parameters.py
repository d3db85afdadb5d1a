"""The configuration as ROS parameters, and the command line shared by the nodes."""

from __future__ import annotations

import os

import pytest

from m4bt.config import ConfigError, M4Config, apply_overrides
from m4bt.planning.geofence import mission_area
from m4bt.ros.commands import NODE_COMMANDS, cli_main
from m4bt.ros.node_main import prepare_dds, split_ros_arguments
from m4bt.ros.parameters import config_parameter_names, declare_config_parameters
from m4bt.ros.runtime import RosRuntime


def test_ros_parameters_override_the_mission_config_and_are_coerced_like_it() -> None:
    arguments = [
        "--ros-args",
        *("-p", "controller.max_speed_mps:=1"),  # an int for a float field
        *("-p", "drive.motor_ids:=[1, 2, 3, 4]"),  # a ROS array for a tuple
        *("-p", "drive.port:=/dev/ttyACM0"),
        *("-p", "planner.lethal_cost:=90"),  # a section this node does not declare: ignored
        *("-p", "traversability.capability.step_limit_m:=0.05"),  # a nested group
    ]
    with RosRuntime("test_parameters", arguments=arguments) as ros:
        config = declare_config_parameters(ros.node, M4Config(), ["controller", "drive", "traversability"])
        assert ros.node.has_parameter("drive.gear_ratio")
        assert not ros.node.has_parameter("planner.lethal_cost")
    assert config.controller.max_speed_mps == 1.0 and isinstance(config.controller.max_speed_mps, float)
    assert config.drive.motor_ids == (1, 2, 3, 4) and config.drive.port == "/dev/ttyACM0"
    assert config.planner == M4Config().planner and config.drive.baud_rate == M4Config().drive.baud_rate
    assert config.traversability.capability.step_limit_m == 0.05


def test_a_parameter_of_the_wrong_type_is_a_config_error_naming_it() -> None:
    arguments = ["--ros-args", "-p", "drive.motor_ids:=[1, 2]"]
    with (
        RosRuntime("test_bad_parameter", arguments=arguments) as ros,
        pytest.raises(ConfigError, match=r"'drive.motor_ids': expected 4 values, found 2"),
    ):
        declare_config_parameters(ros.node, M4Config(), ["drive"])


def test_polygons_are_string_parameters_in_nav2s_list_form() -> None:
    """No ROS parameter type holds a list of lists: a polygon is a string, as Nav2's footprint."""
    mission = apply_overrides(M4Config(), {"planner": {"keepout_zones_m": [[[0, 0], [1, 0], [1, 1]]]}})
    arguments = ["--ros-args", "-p", "planner.geofence_polygon_m:='[[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]]'"]
    with RosRuntime("test_polygon_parameters", arguments=arguments) as ros:
        config = declare_config_parameters(ros.node, mission, ["planner"])
        assert (
            ros.node.get_parameter("planner.keepout_zones_m").value
            == "[[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]]"
        )
    assert config.planner.geofence_polygon_m == ((0.0, 0.0), (2.0, 0.0), (2.0, 2.0))
    assert config.planner.keepout_zones_m == mission.planner.keepout_zones_m  # the mission's, kept


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("'[[0.0, 0.0], [2.0'", "expected a string holding a list"),  # not JSON
        ("'{\"a\": 1}'", "expected a string holding a list"),  # not a list
        ("'[[0.0, 0.0], [2.0, 0.0]]'", None),  # a list, but not a polygon: the fence's check says so
    ],
)
def test_a_malformed_polygon_parameter_is_a_config_error_naming_it(value: str, message: str | None) -> None:
    arguments = ["--ros-args", "-p", f"planner.geofence_polygon_m:={value}"]
    with RosRuntime("test_bad_polygon", arguments=arguments) as ros:
        if message is not None:
            with pytest.raises(ConfigError, match=rf"'planner.geofence_polygon_m': {message}"):
                declare_config_parameters(ros.node, M4Config(), ["planner"])
            return
        config = declare_config_parameters(ros.node, M4Config(), ["planner"])
    with pytest.raises(
        ConfigError, match=r"'planner.geofence_polygon_m': a polygon needs at least 3 vertices"
    ):
        mission_area(config)


def test_every_field_of_a_section_is_a_parameter_and_unknown_sections_are_refused() -> None:
    names = config_parameter_names(M4Config(), ["ros"])
    assert "ros.health_period_s" in names and "ros.cmd_vel_age_from_source_stamp" in names
    with pytest.raises(ConfigError, match="unknown configuration section 'rviz'"):
        config_parameter_names(M4Config(), ["rviz"])


def test_ros_arguments_start_at_ros_args() -> None:
    assert split_ros_arguments(["--port", "/dev/x", "--ros-args", "-r", "a:=b"]) == (
        ["--port", "/dev/x"],
        ["--ros-args", "-r", "a:=b"],
    )
    assert split_ros_arguments(["--port", "/dev/x"]) == (["--port", "/dev/x"], [])


def test_local_dds_keeps_the_given_domain_and_ros_home(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")
    home, domain = os.environ["ROS_HOME"], os.environ["ROS_DOMAIN_ID"]
    prepare_dds(["--port", "/dev/x", "--ros-args", "--dds", "network"])  # after --ros-args: not ours
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert (os.environ["ROS_HOME"], os.environ["ROS_DOMAIN_ID"]) == (home, domain)
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")
    prepare_dds(["--dds", "inherit"])
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"


def test_ros_help_lists_every_node(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        cli_main(["--help"])
    assert exit_info.value.code == 0
    listed = capsys.readouterr().out
    assert all(name in listed for name in NODE_COMMANDS)
