"""``m4bt ros drive`` transforms the joints on the Dynamixel emulator, asked over DDS from another process.

The test process is the executive's side (:class:`~m4bt.ros.robot_commands.RobotCommandClient`,
as the ROS backend uses it); the drive node and the emulated servos (wheels and joints on one
pty) run in their own processes.
"""

from __future__ import annotations

import json
import math
import subprocess
import time
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path
from typing import Any

import pytest
from conftest import NodeProcess
from ros_system import ServoLog
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from m4bt.config import M4Config
from m4bt.ros import topics
from m4bt.ros.qos import state_qos
from m4bt.ros.robot_commands import RobotCommandClient, RobotRequestError
from m4bt.ros.runtime import RosRuntime
from m4bt.types import Mode, ReasonCode

WaitFor = Callable[[Callable[[], bool], float, str | Callable[[], str]], None]
StartM4bt = Callable[..., NodeProcess]
StartPeer = Callable[..., subprocess.Popen[bytes]]
START_TIMEOUT_S = 30.0
"""Bound on a node's start-up (Python, rclpy and discovery on a loaded 2-core machine)."""
PROFILE_RPM = 30.0
"""Joint Profile Velocity for the tests: 90 deg in 0.5 s."""


def _start(
    start_m4bt: StartM4bt,
    start_peer: StartPeer,
    wait_for: WaitFor,
    tmp_path: Path,
    *peer: str,
    timeout_s: float,
) -> tuple[NodeProcess, ServoLog]:
    link = str(tmp_path / "dxl")
    servos = ServoLog(tmp_path / "goal-velocity.log")
    start_peer("emulate-servos", "--link", link, "--log", str(servos.path), "--timeout-s", "60", *peer)
    wait_for(lambda: Path(link).exists(), START_TIMEOUT_S, "the emulator's pty")
    drive = start_m4bt(
        *("ros", "drive", "--port", link, "--ros-args"),
        *("-p", f"morphology.profile_velocity_rpm:={PROFILE_RPM}"),
        *("-p", f"morphology.transform_timeout_s:={timeout_s}"),
    )
    return drive, servos


def _settled(future: Future[bool], wait_for: WaitFor, what: str, drive: NodeProcess) -> Future[bool]:
    wait_for(
        lambda: future.done() or drive.process.poll() is not None,
        START_TIMEOUT_S,
        lambda: f"{what} (pending: {future})\n{drive.output()}",
    )
    assert future.done(), drive.output()
    return future


def _reason(future: Future[bool]) -> ReasonCode:
    with pytest.raises(RobotRequestError) as failed:
        future.result(timeout=0)
    return failed.value.reason


def test_the_joints_reach_their_angles_and_a_transform_while_driving_is_refused(
    start_m4bt: StartM4bt, start_peer: StartPeer, wait_for: WaitFor, tmp_path: Path
) -> None:
    config = M4Config()
    drive, servos = _start(start_m4bt, start_peer, wait_for, tmp_path, timeout_s=5.0)
    joints: list[JointState] = []
    health: list[dict[str, Any]] = []
    with RosRuntime("test_transform_executive") as ros:
        qos = state_qos(config.ros)
        ros.node.create_subscription(JointState, topics.JOINT_STATES, joints.append, qos)
        ros.node.create_subscription(
            String, topics.DRIVE_HEALTH, lambda msg: health.append(json.loads(msg.data)), qos
        )
        client = RobotCommandClient(ros.node, config.ros)
        wait_for(lambda: bool(joints) or drive.process.poll() is not None, START_TIMEOUT_S, "/joint_states")
        assert drive.process.poll() is None, drive.output()
        for mode, angles in (
            (Mode.AERIAL, config.morphology.aerial_angles_deg),
            (Mode.GROUND, config.morphology.ground_angles_deg),
        ):
            asked_s = time.monotonic()
            done = _settled(client.transform(mode), wait_for, f"the transform to {mode.value}", drive)
            assert done.result(timeout=0) is True, drive.output()
            took_s = time.monotonic() - asked_s
            assert took_s <= config.morphology.transform_timeout_s, took_s
            assert client.mode() is mode
            # The angles read back from the emulated servos reach the configured goals.
            received = len(joints)
            wait_for(
                lambda count=received: len(joints) > count + 1,  # type: ignore[misc]
                2.0,
                "a joint state published after the transform",
            )
            latest = joints[-1]
            tolerance = math.radians(config.morphology.position_tolerance_deg)
            assert latest.name == [
                "front_left_fold_joint",
                "front_right_fold_joint",
                "back_left_fold_joint",
                "back_right_fold_joint",
            ]
            assert list(latest.position) == pytest.approx([math.radians(a) for a in angles], abs=tolerance)
        wait_for(
            lambda: bool(health) and health[-1]["joints"]["mode"] == "ground", 5.0, "health of the joints"
        )
        assert health[-1]["joints"]["angles_deg"] == {
            str(i): pytest.approx(a, abs=config.morphology.position_tolerance_deg)
            for i, a in zip(config.morphology.joint_ids, config.morphology.ground_angles_deg, strict=True)
        }

        # The wheels turn: a transform asked now is refused, and the wheels keep their command.
        start_peer("publish-cmd-vel", "--v", "0.2", "--w", "0.0", "--rate-hz", "20", "--timeout-s", "60")
        ids = config.drive.motor_ids
        wait_for(lambda: all(servos.speeds(ids)), START_TIMEOUT_S, "the wheels driving")
        refused = _settled(client.transform(Mode.AERIAL), wait_for, "the refused transform", drive)
        assert _reason(refused) is ReasonCode.TRANSFORM_REFUSED
        assert client.mode() is Mode.GROUND and all(servos.speeds(ids))


def test_a_stalled_joint_times_out_with_the_wheels_stopped(
    start_m4bt: StartM4bt, start_peer: StartPeer, wait_for: WaitFor, tmp_path: Path
) -> None:
    config = M4Config()
    stalled = config.morphology.joint_ids[2]
    drive, servos = _start(start_m4bt, start_peer, wait_for, tmp_path, "--stall", str(stalled), timeout_s=1.5)
    health: list[dict[str, Any]] = []
    with RosRuntime("test_transform_stall") as ros:
        ros.node.create_subscription(
            String,
            topics.DRIVE_HEALTH,
            lambda msg: health.append(json.loads(msg.data)),
            state_qos(config.ros),
        )
        client = RobotCommandClient(ros.node, config.ros)
        wait_for(
            lambda: bool(health) or drive.process.poll() is not None, START_TIMEOUT_S, "the drive's health"
        )
        assert drive.process.poll() is None, drive.output()
        failed = _settled(client.transform(Mode.AERIAL), wait_for, "the stalled transform", drive)
        assert _reason(failed) is ReasonCode.TRANSFORM_TIMEOUT
        with pytest.raises(RobotRequestError, match=f"{stalled}: "):
            failed.result(timeout=0)
        assert servos.speeds(config.drive.motor_ids) == (0, 0, 0, 0)
        count = len(health)
        wait_for(lambda: len(health) > count, 5.0, "a health report after the timeout")
        assert health[-1]["state"] == "ok" and health[-1]["joints"]["transforming"] is False
        assert health[-1]["joints"]["mode"] is None
