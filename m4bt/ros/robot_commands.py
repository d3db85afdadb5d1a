"""Transforms and flights over ROS: a request topic and a feedback topic, both JSON in ``std_msgs/String``.

The ROS 2 wheels have neither ``std_srvs`` nor an action type for these, so the robot's
``transform(mode)`` and ``fly_to(x, y)`` (futures, see :class:`~m4bt.hardware.interfaces.Robot`)
travel as two reliable topics:

* ``/m4bt/robot/command``: ``{"id": 7, "action": "transform", "mode": "aerial"}`` or
  ``{"id": 8, "action": "fly_to", "x": 4.0, "y": 0.0}``;
* ``/m4bt/robot/feedback``: ``{"id": 7, "ok": true, "mode": "aerial", "error": ""}`` once
  the robot side has finished (``ok`` false: it failed or refused).

:class:`RobotCommandClient` is the executive's side, :class:`RobotCommandServer` the robot's
(``m4bt ros sim`` serves it with the simulated robot). A request with no server listening
fails at once (the future resolves False, so the leaf reports TRANSFORM_TIMEOUT or
FLIGHT_FAILED at its next tick). A cancelled future is not passed on: the robot side finishes
what it started.
"""

from __future__ import annotations

import json
import logging
import math
import threading
from concurrent.futures import Future
from typing import Any

from rclpy.node import Node
from std_msgs.msg import String

from m4bt.config import RosConfig
from m4bt.hardware.interfaces import Robot
from m4bt.ros import topics
from m4bt.ros.qos import state_qos
from m4bt.types import Mode

log = logging.getLogger(__name__)

ACTIONS = ("transform", "fly_to")


class RobotCommandClient:
    """Sends transform and flight requests; each returns a future resolved by the robot's feedback.

    Callbacks run in the node's executor; the futures may be polled from any thread.
    """

    def __init__(self, node: Node, config: RosConfig, initial_mode: Mode = Mode.GROUND) -> None:
        self._publisher = node.create_publisher(String, topics.ROBOT_COMMAND, state_qos(config))
        node.create_subscription(String, topics.ROBOT_FEEDBACK, self._on_feedback, state_qos(config))
        self._lock = threading.Lock()
        self._pending: dict[int, Future[bool]] = {}
        self._next_id = 1
        self._mode = initial_mode
        self.malformed_feedback = 0

    def mode(self) -> Mode:
        """The mode the robot last reported (``initial_mode`` before any report)."""
        return self._mode

    def busy(self) -> bool:
        """True while a request sent has had no feedback yet (a transform or flight in progress)."""
        with self._lock:
            return any(not future.done() for future in self._pending.values())

    def transform(self, to_mode: Mode) -> Future[bool]:
        return self._request({"action": "transform", "mode": to_mode.value})

    def fly_to(self, x: float, y: float) -> Future[bool]:
        return self._request({"action": "fly_to", "x": float(x), "y": float(y)})

    def _request(self, body: dict[str, Any]) -> Future[bool]:
        future: Future[bool] = Future()
        future.set_running_or_notify_cancel()
        if self._publisher.get_subscription_count() == 0:
            log.error("no robot listens on %s: %s refused", topics.ROBOT_COMMAND, body["action"])
            future.set_result(False)
            return future
        with self._lock:
            request_id = self._next_id
            self._next_id += 1
            self._pending[request_id] = future
        self._publisher.publish(String(data=json.dumps({"id": request_id, **body})))
        return future

    def _on_feedback(self, msg: String) -> None:
        try:
            feedback = json.loads(msg.data)
            request_id, ok = int(feedback["id"]), feedback["ok"]
            mode = Mode(feedback["mode"])
            if not isinstance(ok, bool):
                raise TypeError(f"ok is {ok!r}")
        except (ValueError, KeyError, TypeError) as error:
            self.malformed_feedback += 1
            log.warning("robot feedback dropped (%s): %.200s", error, msg.data)
            return
        self._mode = mode
        with self._lock:
            future = self._pending.pop(request_id, None)
        if future is None or future.done():
            return
        if not ok:
            log.warning("robot request %d failed: %s", request_id, feedback.get("error") or "no reason given")
        future.set_result(ok)


class RobotCommandServer:
    """Carries out the requests on ``robot`` (its futures) and publishes each result as feedback.

    Feedback is published from :meth:`poll`, which the owner calls in its node's thread (a
    request's future may finish in any thread).
    """

    def __init__(self, node: Node, config: RosConfig, robot: Robot) -> None:
        self._robot = robot
        self._publisher = node.create_publisher(String, topics.ROBOT_FEEDBACK, state_qos(config))
        node.create_subscription(String, topics.ROBOT_COMMAND, self._on_command, state_qos(config))
        self._running: list[tuple[int, Future[bool]]] = []
        self.malformed_commands = 0

    def _on_command(self, msg: String) -> None:
        try:
            command = json.loads(msg.data)
            request_id, action = int(command["id"]), command["action"]
            if action == "transform":
                future = self._robot.transform(Mode(command["mode"]))
            elif action == "fly_to":
                x, y = float(command["x"]), float(command["y"])
                if not (math.isfinite(x) and math.isfinite(y)):
                    raise ValueError(f"target ({x}, {y}) is not finite")
                future = self._robot.fly_to(x, y)
            else:
                raise ValueError(f"unknown action {action!r} (known: {', '.join(ACTIONS)})")
        except (ValueError, KeyError, TypeError) as error:
            self.malformed_commands += 1
            log.warning("robot command dropped (%s): %.200s", error, msg.data)
            if isinstance(command := _loaded(msg.data), dict) and isinstance(command.get("id"), int):
                self._reply(command["id"], False, str(error))
            return
        self._running.append((request_id, future))

    def poll(self) -> None:
        """Publish the feedback of every request that has finished since the last call."""
        still_running = []
        for request_id, future in self._running:
            if not future.done():
                still_running.append((request_id, future))
                continue
            if future.cancelled():
                self._reply(request_id, False, "cancelled by the robot")
            elif future.exception() is not None:
                self._reply(request_id, False, f"{type(future.exception()).__name__}: {future.exception()}")
            elif future.result() is True:
                self._reply(request_id, True, "")
            else:  # the robot refused or failed: say why when it tells (the simulator does)
                self._reply(
                    request_id, False, getattr(self._robot, "last_refusal", "") or "refused by the robot"
                )
        self._running = still_running

    def _reply(self, request_id: int, ok: bool, error: str) -> None:
        feedback = {"id": request_id, "ok": ok, "mode": self._robot.mode().value, "error": error}
        self._publisher.publish(String(data=json.dumps(feedback)))


def _loaded(text: str) -> Any:
    try:
        return json.loads(text)
    except ValueError:
        return None
