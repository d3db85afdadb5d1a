"""Transforms and flights over ROS: a request topic and a feedback topic, both JSON in ``std_msgs/String``.

The ROS 2 wheels have neither ``std_srvs`` nor an action type for these, so the robot's
``transform(mode)`` and ``fly_to(x, y)`` (futures, see :class:`~m4bt.hardware.interfaces.Robot`)
travel as two reliable topics:

* ``/m4bt/robot/command``: ``{"id": 7, "action": "transform", "mode": "aerial"}`` or
  ``{"id": 8, "action": "fly_to", "x": 4.0, "y": 0.0}``;
* ``/m4bt/robot/feedback``: ``{"id": 7, "ok": true, "mode": "aerial", "error": ""}`` once
  the robot side has finished (``ok`` false: it failed or refused). A failure that carries a
  reason code (a :class:`~m4bt.types.ReasonCode` value, e.g. ``TRANSFORM_REFUSED`` or a
  flight failsafe) adds ``"reason"``; the client's future then fails with a
  :class:`RobotRequestError` carrying it, which the leaves report.

Each server serves some of the actions (``m4bt ros sim`` both; on the robot ``m4bt ros
drive`` the transforms and ``m4bt ros flight`` the flights); a server ignores the others.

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
from collections.abc import Collection
from concurrent.futures import CancelledError, Future
from typing import Any, Protocol

from rclpy.node import Node
from std_msgs.msg import String

from m4bt.config import RosConfig
from m4bt.ros import topics
from m4bt.ros.qos import state_qos
from m4bt.types import Mode, ReasonCode

log = logging.getLogger(__name__)

ACTIONS = ("transform", "fly_to")


class RobotRequestError(RuntimeError):
    """A request that the robot side failed with a reason code (``reason``)."""

    def __init__(self, reason: ReasonCode, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class CommandTarget(Protocol):
    """What a :class:`RobotCommandServer` carries requests out on (a part of the Robot protocol)."""

    def mode(self) -> Mode: ...

    def transform(self, to_mode: Mode) -> Future[bool]: ...

    def fly_to(self, x: float, y: float) -> Future[bool]: ...


def failure_reason(future: Future[bool]) -> ReasonCode | None:
    """The reason code of a finished future's exception (None: no exception, or none carried)."""
    try:
        error = future.exception(timeout=0)
    except CancelledError:
        return None
    reason = getattr(error, "reason", None)
    return reason if isinstance(reason, ReasonCode) else None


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
            log.warning("robot request %d failed: %s", request_id, feedback.get("error", ""))
            reason = feedback.get("reason")
            if reason in ReasonCode._value2member_map_:
                future.set_exception(RobotRequestError(ReasonCode(reason), str(feedback.get("error", ""))))
                return
        future.set_result(ok)


class RobotCommandServer:
    """Carries out the requests on ``robot`` (its futures) and publishes each result as feedback.

    Only ``actions`` are served; requests for the others are left to another server. Feedback
    is published from :meth:`poll`, which the owner calls in its node's thread (a request's
    future may finish in any thread).
    """

    def __init__(
        self, node: Node, config: RosConfig, robot: CommandTarget, actions: Collection[str] = ACTIONS
    ) -> None:
        self._robot = robot
        self._actions = frozenset(actions)
        self._publisher = node.create_publisher(String, topics.ROBOT_FEEDBACK, state_qos(config))
        node.create_subscription(String, topics.ROBOT_COMMAND, self._on_command, state_qos(config))
        self._running: list[tuple[int, Future[bool]]] = []
        self.malformed_commands = 0

    def _on_command(self, msg: String) -> None:
        try:
            command = json.loads(msg.data)
            request_id, action = int(command["id"]), command["action"]
            if action in ACTIONS and action not in self._actions:
                return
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
            elif (error := future.exception()) is not None:
                self._reply(request_id, False, f"{type(error).__name__}: {error}", failure_reason(future))
            else:
                self._reply(request_id, future.result() is True, "")
        self._running = still_running

    def _reply(self, request_id: int, ok: bool, error: str, reason: ReasonCode | None = None) -> None:
        feedback: dict[str, Any] = {
            "id": request_id,
            "ok": ok,
            "mode": self._robot.mode().value,
            "error": error,
        }
        if reason is not None:
            feedback["reason"] = reason.value
        self._publisher.publish(String(data=json.dumps(feedback)))


def _loaded(text: str) -> Any:
    try:
        return json.loads(text)
    except ValueError:
        return None
