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
Each request carries its client's ``"client"`` token, which its feedback repeats. DDS
discovery is not symmetric: a request sent as soon as the publisher sees the robot's
subscription can be lost, so the client sends a request again every
``ros.robot_request_retry_s`` until its feedback comes; a server carries out a (client, id)
once and answers a repeat with the same feedback.
A server that does not know the joints' mode (the flight node) leaves ``"mode"`` out. Once a
flight node has been heard on ``/m4bt/flight/status``, a flight whose node then falls silent
for ``ros.flight_status_timeout_s`` fails with FLIGHT_LINK_LOST (the node died in the air; the
autopilot's own failsafe lands).

:class:`RobotCommandClient` is the executive's side, :class:`RobotCommandServer` the robot's
(``m4bt ros sim`` serves it with the simulated robot). A request made while no server
listens (not started, or not yet discovered: the executive and the robot nodes start
together) waits up to ``ros.robot_discovery_timeout_s`` for one, then fails (the future
resolves False, so the leaf reports TRANSFORM_TIMEOUT or FLIGHT_FAILED at its next tick).
A cancelled flight future (a halted leaf) is passed on as ``{"id": 8, "client": ..., "action":
"cancel"}``, the flight's id: the server lands the robot where it is
(``CommandTarget.cancel_flight``) and answers the flight's id with its feedback (reason
CANCELED) once landed; the client sends the cancel again until that feedback comes and stays
:meth:`RobotCommandClient.busy` till then. A cancel for a request the server has not started is
answered CANCELED at once, and the request is then never carried out. A transform that has
started always finishes: a cancelled transform future is not passed on.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import uuid
from collections import OrderedDict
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
"""The requests; a ``"cancel"`` of a flight's id goes to the servers of ``fly_to``."""
ANSWERS_KEPT = 256
"""Feedback of this many finished requests is kept by a server, to answer their repeats."""
COMMAND_PERIOD_S = 0.02
"""How often a robot-side node publishes the feedback of finished requests (``RobotCommandServer.poll``)."""
DISCOVERY_CHECK_PERIOD_S = 0.05
"""How often a client looks for a robot to send the requests made before one listened (s)."""


class RobotRequestError(RuntimeError):
    """A request that the robot side failed with a reason code (``reason``)."""

    def __init__(self, reason: ReasonCode, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class CommandTarget(Protocol):
    """What a :class:`RobotCommandServer` carries requests out on (a part of the Robot protocol)."""

    def mode(self) -> Mode | None:
        """The joints' mode; None: this server does not know it (the feedback leaves it out)."""
        ...

    def transform(self, to_mode: Mode) -> Future[bool]: ...

    def fly_to(self, x: float, y: float) -> Future[bool]: ...

    def cancel_flight(self) -> bool:
        """Land the flight in progress where the robot is; its future then fails with CANCELED.
        Returns whether a flight was cut short."""
        ...


def _awaits_feedback(future: Future[bool]) -> bool:
    """A request still in a client's pending set waits for its feedback: one in progress, or a
    cancelled flight still landing (its entry leaves the set when the feedback comes)."""
    return not future.done() or future.cancelled()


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
        node.create_subscription(String, topics.FLIGHT_STATUS, self._on_flight_status, state_qos(config))
        self._clock = node.get_clock()
        self._flight_timeout_ns = round(config.flight_status_timeout_s * 1e9)
        node.create_timer(config.flight_status_period_s, self._check_flight_node)
        node.create_timer(config.robot_request_retry_s, self._send_again)
        node.create_timer(DISCOVERY_CHECK_PERIOD_S, self._send_undelivered)
        self._discovery_timeout_ns = round(config.robot_discovery_timeout_s * 1e9)
        self._token = uuid.uuid4().hex
        self._lock = threading.Lock()
        self._pending: dict[int, Future[bool]] = {}
        self._requests: dict[int, str] = {}
        self._undelivered: dict[int, int] = {}
        """Requests made while no robot listened, not yet published: id -> clock time made (ns)."""
        self._flights: set[int] = set()
        self._flight_status_ns: int | None = None
        self._next_id = 1
        self._mode = initial_mode
        self.malformed_feedback = 0
        self.flight_status: dict[str, Any] = {}
        """The flight node's latest status (empty until one is heard)."""

    def mode(self) -> Mode:
        """The mode the robot last reported (``initial_mode`` before any report)."""
        return self._mode

    def busy(self) -> bool:
        """True while a request sent has had no feedback yet (a transform or flight in progress,
        or a cancelled flight still landing)."""
        with self._lock:
            return any(_awaits_feedback(future) for future in self._pending.values())

    def transform(self, to_mode: Mode) -> Future[bool]:
        return self._request({"action": "transform", "mode": to_mode.value})

    def fly_to(self, x: float, y: float) -> Future[bool]:
        """A flight request; cancelling its future lands the robot where it is (the module docstring)."""
        return self._request({"action": "fly_to", "x": float(x), "y": float(y)})

    def _cancel_flight(self, request_id: int) -> None:
        """Pass a cancelled flight future on: the cancel is sent (again every retry) until the
        flight's feedback comes. A flight never sent is just dropped."""
        with self._lock:
            if request_id not in self._pending:
                return  # its feedback came first
            if request_id in self._undelivered:
                del self._undelivered[request_id]
                self._pending.pop(request_id)
                self._requests.pop(request_id, None)
                self._flights.discard(request_id)
                return
            text = json.dumps({"id": request_id, "client": self._token, "action": "cancel"})
            self._requests[request_id] = text
        self._publisher.publish(String(data=text))

    def measured_flight_energy_j(self) -> float | None:
        """The flight node's measured energy of its flights so far (BATTERY_STATUS), J; None: no node."""
        energy = self.flight_status.get("energy_used_j")
        return float(energy) if isinstance(energy, int | float) else None

    def _on_flight_status(self, msg: String) -> None:
        try:
            status = json.loads(msg.data)
        except ValueError:
            self.malformed_feedback += 1
            return
        if isinstance(status, dict):
            self.flight_status = status
            self._flight_status_ns = self._clock.now().nanoseconds

    def _check_flight_node(self) -> None:
        """Fail the flights of a flight node that has gone silent (FLIGHT_LINK_LOST)."""
        heard_ns = self._flight_status_ns
        if heard_ns is None or self._clock.now().nanoseconds - heard_ns <= self._flight_timeout_ns:
            return
        with self._lock:
            lost = [
                self._pending.pop(request_id) for request_id in self._flights if request_id in self._pending
            ]
            for request_id in self._flights:
                self._requests.pop(request_id, None)
                self._undelivered.pop(request_id, None)
            self._flights.clear()
        for future in lost:
            if not future.done():
                future.set_exception(
                    RobotRequestError(
                        ReasonCode.FLIGHT_LINK_LOST,
                        f"the flight node sent no {topics.FLIGHT_STATUS} for "
                        f"{self._flight_timeout_ns * 1e-9:.1f} s: the autopilot's failsafe lands",
                    )
                )

    def _request(self, body: dict[str, Any]) -> Future[bool]:
        future: Future[bool] = Future()
        flight = body["action"] == "fly_to"
        if not flight:
            future.set_running_or_notify_cancel()  # a transform cannot be cancelled
        listened = self._publisher.get_subscription_count() > 0
        with self._lock:
            request_id = self._next_id
            self._next_id += 1
            self._pending[request_id] = future
            if flight:
                self._flights.add(request_id)
                future.add_done_callback(
                    lambda done: self._cancel_flight(request_id) if done.cancelled() else None
                )
            text = json.dumps({"id": request_id, "client": self._token, **body})
            self._requests[request_id] = text
            if not listened:
                self._undelivered[request_id] = self._clock.now().nanoseconds
        if listened:
            self._publisher.publish(String(data=text))
        else:
            log.info("no robot listens on %s yet: the %s waits for one", topics.ROBOT_COMMAND, body["action"])
        return future

    def _send_undelivered(self) -> None:
        """Publish the requests made before any robot listened, or fail those that waited too long."""
        if not self._undelivered:
            return
        listened = self._publisher.get_subscription_count() > 0
        now_ns = self._clock.now().nanoseconds
        with self._lock:
            if listened:
                ready = [self._requests[i] for i in self._undelivered if i in self._requests]
                expired = []
                self._undelivered.clear()
            else:
                ready = []
                expired = [
                    i
                    for i, made_ns in self._undelivered.items()
                    if now_ns - made_ns > self._discovery_timeout_ns
                ]
                for request_id in expired:
                    del self._undelivered[request_id]
                    self._requests.pop(request_id, None)
                    self._flights.discard(request_id)
            failed = [self._pending.pop(i) for i in expired if i in self._pending]
        for text in ready:
            self._publisher.publish(String(data=text))
        for future in failed:
            log.error(
                "no robot listened on %s within %.1f s: request refused",
                topics.ROBOT_COMMAND,
                self._discovery_timeout_ns * 1e-9,
            )
            if not future.done():
                future.set_result(False)

    def _send_again(self) -> None:
        """Send every request still without feedback again (the server answers a repeat once)."""
        with self._lock:
            waiting = [
                self._requests[i]
                for i, future in self._pending.items()
                if _awaits_feedback(future) and i not in self._undelivered
            ]
        for text in waiting:
            self._publisher.publish(String(data=text))

    def _on_feedback(self, msg: String) -> None:
        try:
            feedback = json.loads(msg.data)
            request_id, ok = int(feedback["id"]), feedback["ok"]
            if feedback.get("client", self._token) != self._token:
                return  # another executive's request
            mode = Mode(feedback["mode"]) if "mode" in feedback else None
            if not isinstance(ok, bool):
                raise TypeError(f"ok is {ok!r}")
        except (ValueError, KeyError, TypeError) as error:
            self.malformed_feedback += 1
            log.warning("robot feedback dropped (%s): %.200s", error, msg.data)
            return
        if mode is not None:
            self._mode = mode
        with self._lock:
            future = self._pending.pop(request_id, None)
            self._requests.pop(request_id, None)
            self._flights.discard(request_id)
        if future is None or future.done():
            return
        if not ok:
            log.warning("robot request %d failed: %s", request_id, feedback.get("error") or "no reason given")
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
        self._running: list[tuple[tuple[str, int], Future[bool]]] = []
        self._answers: OrderedDict[tuple[str, int], dict[str, Any]] = OrderedDict()
        self.malformed_commands = 0
        self.repeats = 0
        """Requests received again (the client had no feedback yet): answered once, carried out once."""
        self.cancels = 0
        """Cancels of flights received (each copy of one counts)."""

    def _on_command(self, msg: String) -> None:
        try:
            command = json.loads(msg.data)
            request_id, action = int(command["id"]), command["action"]
            key = (str(command.get("client", "")), request_id)
            if action == "cancel":
                if "fly_to" in self._actions:
                    self._cancel(key)
                return
            if action in ACTIONS and action not in self._actions:
                return
            if key in self._answers or any(key == running for running, _ in self._running):
                self.repeats += 1
                if key in self._answers:
                    self._publisher.publish(String(data=json.dumps(self._answers[key])))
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
                self._reply((str(command.get("client", "")), command["id"]), False, str(error))
            return
        self._running.append((key, future))

    def _cancel(self, key: tuple[str, int]) -> None:
        """A cancelled flight: land the one running (its feedback follows once landed); answer
        the cancel of one finished with its feedback again, and of one not started with CANCELED
        (so that a late copy of its request is answered, not carried out)."""
        self.cancels += 1
        if any(key == running for running, _ in self._running):
            self._robot.cancel_flight()
        elif key in self._answers:
            self._publisher.publish(String(data=json.dumps(self._answers[key])))
        else:
            self._reply(key, False, "flight canceled before it started", ReasonCode.CANCELED)

    def poll(self) -> None:
        """Publish the feedback of every request that has finished since the last call."""
        still_running = []
        for key, future in self._running:
            if not future.done():
                still_running.append((key, future))
                continue
            if future.cancelled():
                self._reply(key, False, "cancelled by the robot")
            elif (error := future.exception()) is not None:
                reason = failure_reason(future)  # a refusal or failsafe says why; anything else is named
                self._reply(key, False, str(error) if reason else f"{type(error).__name__}: {error}", reason)
            elif future.result() is True:
                self._reply(key, True, "")
            else:  # a robot that refuses says why in its exception (RequestRefusedError)
                self._reply(key, False, "refused by the robot")
        self._running = still_running

    def _reply(self, key: tuple[str, int], ok: bool, error: str, reason: ReasonCode | None = None) -> None:
        client, request_id = key
        feedback: dict[str, Any] = {"id": request_id, "ok": ok, "error": error}
        if client:
            feedback["client"] = client
        mode = self._robot.mode()
        if mode is not None:
            feedback["mode"] = mode.value
        if reason is not None:
            feedback["reason"] = reason.value
        self._answers[key] = feedback
        while len(self._answers) > ANSWERS_KEPT:
            self._answers.popitem(last=False)
        self._publisher.publish(String(data=json.dumps(feedback)))


def _loaded(text: str) -> Any:
    try:
        return json.loads(text)
    except ValueError:
        return None


class RobotModeListener:
    """The joints' mode as the robot last reported it to any client, on ``/m4bt/robot/feedback``.

    A node that sends no requests (the perception node) learns the mode this way: each finished
    transform's feedback carries it. ``initial_mode`` stands until the first report; feedback
    that cannot be read is counted and ignored.
    """

    def __init__(self, node: Node, config: RosConfig, initial_mode: Mode = Mode.GROUND) -> None:
        self._mode = initial_mode
        self.malformed_feedback = 0
        node.create_subscription(String, topics.ROBOT_FEEDBACK, self._on_feedback, state_qos(config))

    def mode(self) -> Mode:
        return self._mode

    def on_ground(self) -> bool:
        """True while the robot reports ground mode (the perception pipeline's ``on_ground``)."""
        return self._mode is Mode.GROUND

    def _on_feedback(self, msg: String) -> None:
        try:
            feedback = json.loads(msg.data)
            mode = Mode(feedback["mode"]) if isinstance(feedback, dict) and "mode" in feedback else None
        except ValueError as error:
            self.malformed_feedback += 1
            log.warning("robot feedback dropped (%s): %.200s", error, msg.data)
            return
        if mode is not None:
            self._mode = mode
