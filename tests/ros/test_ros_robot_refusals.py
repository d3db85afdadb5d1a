"""A refused robot request says why, in its feedback, its reason code and the requester's log (real DDS)."""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from conftest import NodeProcess
from std_msgs.msg import String

from m4bt.config import M4Config
from m4bt.ros import topics
from m4bt.ros.qos import state_qos
from m4bt.ros.robot_commands import RobotCommandClient, RobotRequestError
from m4bt.ros.runtime import RosRuntime
from m4bt.types import ReasonCode

WORLD = Path(__file__).resolve().parent / "missions" / "system_world.yaml"


def test_a_flight_on_the_ground_is_refused_with_its_reason(
    start_m4bt: Callable[..., NodeProcess], wait_for: Callable[..., None], caplog: pytest.LogCaptureFixture
) -> None:
    sim = start_m4bt("ros", "sim", "--world", str(WORLD))
    config = M4Config().ros
    feedback: list[dict[str, Any]] = []
    lock = threading.Lock()

    def on_feedback(msg: String) -> None:
        with lock:
            feedback.append(json.loads(msg.data))

    with RosRuntime("test_refusals") as ros:
        ros.node.create_subscription(String, topics.ROBOT_FEEDBACK, on_feedback, state_qos(config))
        client = RobotCommandClient(ros.node, config)
        publisher_ready = lambda: ros.node.count_subscribers(topics.ROBOT_COMMAND) > 0  # noqa: E731
        wait_for(publisher_ready, 60.0, lambda: f"the sim's command subscription\n{sim.output()}")
        # The feedback is volatile: this test's own subscription must have found the sim's
        # publisher before the request, or the answer can reach the client's and not this one.
        feedback_ready = lambda: ros.node.count_publishers(topics.ROBOT_FEEDBACK) > 0  # noqa: E731
        wait_for(feedback_ready, 60.0, lambda: f"the sim's feedback publisher\n{sim.output()}")
        with caplog.at_level(logging.WARNING, logger="m4bt.ros.robot_commands"):
            future = client.fly_to(2.0, 2.0)  # the robot is on the ground: a flight is refused
            wait_for(future.done, 30.0, lambda: f"the sim's feedback\n{sim.output()}")
        error = future.exception(timeout=0)
        assert isinstance(error, RobotRequestError) and error.reason is ReasonCode.FLIGHT_REFUSED
        why = "flight_outside_aerial_mode: the robot is not in aerial mode"
        assert str(error) == why

        def refused() -> bool:
            with lock:
                return bool(feedback) and (feedback[-1]["error"], feedback[-1].get("reason")) == (
                    why,
                    "FLIGHT_REFUSED",
                )

        wait_for(refused, 10.0, lambda: f"the refusal in this test's feedback: {feedback}")
        assert f"failed: {why}" in caplog.text
