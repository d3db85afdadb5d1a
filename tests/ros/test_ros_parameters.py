"""The configuration as ROS parameters, and the command line shared by the nodes."""

from __future__ import annotations

import os

import pytest

from m4bt.config import ConfigError, M4Config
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
