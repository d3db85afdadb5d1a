"""``m4bt ros drive`` on the Dynamixel emulator, commanded over real DDS from another process."""

from __future__ import annotations

import json
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from conftest import NodeProcess
from nav_msgs.msg import Odometry
from ros_system import ServoLog
from std_msgs.msg import String

from m4bt.clock import ManualClock
from m4bt.config import M4Config
from m4bt.hardware.emulator import FIELDS as EMULATED_FIELDS
from m4bt.hardware.kinematics import DifferentialKinematics
from m4bt.ros import topics
from m4bt.ros.conversions import Odometry2D, odometry_to_2d
from m4bt.ros.drops import DropCounter, DropReason
from m4bt.ros.qos import state_qos
from m4bt.ros.runtime import RosRuntime
from m4bt.ros.tf import HAS_TF2_MSGS
from m4bt.types import Twist2D

WaitFor = Callable[[Callable[[], bool], float, str | Callable[[], str]], None]
StartM4bt = Callable[..., NodeProcess]
StartPeer = Callable[..., subprocess.Popen[bytes]]
START_TIMEOUT_S = 30.0
"""Bound on a node's start-up (Python, rclpy and discovery on a loaded 2-core machine)."""
COMMAND = Twist2D(0.15, 0.3)
NAN_EVERY = 4
"""Every 4th command of the source is NaN: dropped and counted, the one held before still counts."""


def test_cmd_vel_drives_the_wheels_and_a_dead_command_source_stops_them_within_the_timeout(
    start_m4bt: StartM4bt, start_peer: StartPeer, wait_for: WaitFor, tmp_path: Path
) -> None:
    config = M4Config()
    ids = config.drive.motor_ids
    link = str(tmp_path / "dxl")
    kinematics = DifferentialKinematics(config.drive, config.robot)
    drops = DropCounter("test", ManualClock(), config.ros.drop_warning_period_s)
    odometry: list[Odometry2D] = []
    health: list[dict[str, Any]] = []
    servos = ServoLog(tmp_path / "goal-velocity.log")
    start_peer("emulate-servos", "--link", link, "--log", str(servos.path), "--timeout-s", "60")
    wait_for(lambda: Path(link).exists(), START_TIMEOUT_S, "the emulator's pty")
    # The drive limits the wheels to the servos' Velocity Limit register (factory value here).
    limit = next(item.default for item in EMULATED_FIELDS if item.name == "velocity_limit")
    expected = kinematics.to_velocity_units(
        kinematics.wheel_command(COMMAND, kinematics.rpm_limit_of_register(limit)), limit
    )
    assert expected[0] != expected[1], "a turn: the two sides differ"
    drive = start_m4bt("ros", "drive", "--port", link)
    with RosRuntime("test_drive_observer") as ros:
        qos = state_qos(config.ros)

        def on_odometry(msg: Odometry) -> None:
            converted = odometry_to_2d(msg, drops)
            if converted is not None:
                odometry.append(converted)

        ros.node.create_subscription(Odometry, topics.ODOM, on_odometry, qos)
        ros.node.create_subscription(
            String, topics.DRIVE_HEALTH, lambda msg: health.append(json.loads(msg.data)), qos
        )
        source = start_peer(
            "publish-cmd-vel",
            *("--v", str(COMMAND.v_mps), "--w", str(COMMAND.w_rad_s)),
            *("--rate-hz", "20", "--nan-every", str(NAN_EVERY), "--timeout-s", "60"),
        )
        wait_for(
            lambda: servos.speeds(ids) == expected or drive.process.poll() is not None,
            START_TIMEOUT_S,
            "the commanded Goal Velocity on all four servos",
        )
        assert drive.process.poll() is None, drive.output()

        # The robot turns left on the emulated wheels, and /odom says so.
        def turning_as_commanded() -> bool:
            twist = odometry[-1].twist if odometry else Twist2D(0.0, 0.0)
            return twist.v_mps == pytest.approx(COMMAND.v_mps, abs=0.01) and twist.w_rad_s == (
                pytest.approx(COMMAND.w_rad_s, abs=0.03)
            )

        wait_for(turning_as_commanded, 10.0, "odometry of the robot turning as commanded")
        latest = odometry[-1]
        assert (latest.frame_id, latest.child_frame_id) == ("odom", "base_link")
        assert latest.pose.yaw > 0.0 and latest.pose_covariance is not None and drops.total == 0

        # The NaN commands were dropped and counted, not driven. Checked while the source still
        # publishes: a health report can come seconds late on a loaded machine, and after the kill
        # only the reports already in flight would be left to count them.
        wait_for(
            lambda: bool(health) and DropReason.NONFINITE_TWIST.value in health[-1]["cmd_vel_dropped"],
            START_TIMEOUT_S,
            lambda: f"a health report counting the NaN commands (last: {health[-1:]})\n{drive.output()}",
        )
        counted = health[-1]
        assert counted["cmd_vel_dropped"][DropReason.NONFINITE_TWIST.value] < counted["cmd_vel_received"]

        # SIGKILL the source: the drive's 300 ms command timeout stops the wheels, within
        # one drive cycle of reaction (the source's last command may leave just before).
        wait_for(lambda: servos.speeds(ids) == expected, 5.0, "the wheels driving before the kill")
        killed_s = time.monotonic()
        source.kill()
        wait_for(lambda: servos.speeds(ids) == (0, 0, 0, 0), 2.0, "the wheels to stop")
        stopped_after_s = servos.all_stopped_since(ids, killed_s) - killed_s
        reaction_s = 1.0 / config.drive.loop_rate_hz
        assert stopped_after_s <= config.drive.command_timeout_s + reaction_s, stopped_after_s

        report = health[-1]
        assert report["state"] == "ok", report
        assert report["odometry_published"] > 0 and report["tf_published"] is HAS_TF2_MSGS


def test_drive_node_names_the_missing_port_and_exits(start_m4bt: StartM4bt, tmp_path: Path) -> None:
    drive = start_m4bt("ros", "drive", "--port", str(tmp_path / "no-such-port"))
    assert drive.process.wait(timeout=START_TIMEOUT_S) == 1
    assert f"cannot open {tmp_path / 'no-such-port'}" in drive.output()


def test_drive_node_rejects_a_parameter_of_the_wrong_type(start_m4bt: StartM4bt) -> None:
    drive = start_m4bt("ros", "drive", "--ros-args", "-p", "drive.baud_rate:=fast")
    assert drive.process.wait(timeout=START_TIMEOUT_S) == 2
    assert "'drive.baud_rate': expected int, found str 'fast'" in drive.output()
