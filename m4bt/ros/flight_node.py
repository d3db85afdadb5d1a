"""``m4bt ros flight``: the flight bridge as a ROS 2 node, serving the executive's flight requests.

Runs a :class:`~m4bt.hardware.mavlink_bridge.FlightBridge` on ``flight.connection`` (UDP or
serial, pymavlink) and serves the ``fly_to`` requests of :mod:`m4bt.ros.robot_commands`
(the drive node serves the transforms). Each flight fails with the bridge's reason code
(a failsafe) or succeeds once landed and disarmed. Every ``ros.flight_status_period_s`` it
publishes ``/m4bt/flight/status`` (JSON): the autopilot's telemetry, the flights by outcome,
the measured flight energy (BATTERY_STATUS) and the dropped MAVLink messages; the executive
fails a flight whose node falls silent. SIGINT or SIGTERM during a flight lands first.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import threading
from concurrent.futures import Future
from typing import Any

from rclpy.node import Node
from std_msgs.msg import String

from m4bt.clock import WallClock
from m4bt.config import M4Config
from m4bt.hardware.mavlink_bridge import FlightBridge, FlightError
from m4bt.ros import topics
from m4bt.ros.node_main import add_node_arguments, run_node, split_ros_arguments
from m4bt.ros.qos import state_qos
from m4bt.ros.robot_commands import COMMAND_PERIOD_S, RobotCommandServer
from m4bt.ros.runtime import RosRuntime
from m4bt.types import Mode, ReasonCode

CONFIG_SECTIONS = ("flight", "energy", "ros")
"""Configuration sections that the flight node declares as ROS parameters."""


class BridgeTarget:
    """The flight requests' target: the bridge. It knows no joint mode (the drive node reports it)."""

    def __init__(self, bridge: FlightBridge) -> None:
        self._bridge = bridge

    def mode(self) -> Mode | None:
        return None

    def transform(self, to_mode: Mode) -> Future[bool]:
        future: Future[bool] = Future()
        future.set_exception(FlightError(ReasonCode.TRANSFORM_REFUSED, "the flight node does not transform"))
        return future

    def fly_to(self, x: float, y: float) -> Future[bool]:
        return self._bridge.fly_to(x, y)

    def cancel_flight(self) -> bool:
        """Land at once (the bridge lands and disarms; the flight fails with CANCELED)."""
        flying = self._bridge.busy
        self._bridge.cancel()
        return flying


class FlightNode:
    """The ROS side of a started :class:`FlightBridge`: flight requests in, status out."""

    def __init__(self, node: Node, bridge: FlightBridge, config: M4Config) -> None:
        self._bridge = bridge
        self._target = BridgeTarget(bridge)
        server = RobotCommandServer(node, config.ros, self._target, actions=("fly_to",))
        node.create_timer(COMMAND_PERIOD_S, server.poll)
        self._status = node.create_publisher(String, topics.FLIGHT_STATUS, state_qos(config.ros))
        node.create_timer(config.ros.flight_status_period_s, self.publish_status)

    def status(self) -> dict[str, Any]:
        """Telemetry, flights, measured energy and drops as JSON data (NaN as null)."""
        telemetry = {
            name: (None if isinstance(value, float) and not math.isfinite(value) else value)
            for name, value in dataclasses.asdict(self._bridge.telemetry()).items()
        }
        first, asked = self._bridge.first_setpoint_s, self._bridge.requested_s
        return {
            "flying": self._bridge.busy,
            "telemetry": telemetry,
            "flights": dict(self._bridge.flights),
            "energy_used_j": round(self._bridge.energy_used_j, 1),
            "mavlink_dropped": dict(self._bridge.dropped),
            "request_to_first_setpoint_ms": (
                None if first is None or asked is None else round((first - asked) * 1e3, 2)
            ),
        }

    def publish_status(self) -> None:
        self._status.publish(String(data=json.dumps(self.status())))


def main(argv: list[str]) -> int:
    """``m4bt ros flight``: run the flight bridge node until SIGINT or SIGTERM; returns the exit status."""
    own, ros_arguments = split_ros_arguments(argv)
    parser = argparse.ArgumentParser(
        prog="m4bt ros flight",
        description="The flight bridge as a ROS 2 node: the executive's flight requests fly a MAVLink "
        "autopilot (take off, fly to the target, land, disarm); publishes /m4bt/flight/status (JSON).",
    )
    parser.add_argument(
        "--connection",
        default=None,
        help="pymavlink connection, udpin:HOST:PORT or a serial device (default: flight.connection)",
    )
    parser.add_argument("--baud", type=int, default=None, help="serial baud rate (default: flight.baud_rate)")
    add_node_arguments(parser)
    args = parser.parse_args(own)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")

    def serve(ros: RosRuntime, config: M4Config, stop: threading.Event) -> int:
        given = {"connection": args.connection, "baud_rate": args.baud}
        flight = dataclasses.replace(
            config.flight, **{name: value for name, value in given.items() if value is not None}
        )
        config = dataclasses.replace(config, flight=flight)
        bridge = FlightBridge(flight, config.energy.flight_speed_mps, WallClock())
        try:
            bridge.start()
        except (OSError, ValueError) as error:
            print(f"m4bt ros flight: error: cannot open {flight.connection}: {error}", flush=True)
            return 1
        node = FlightNode(ros.node, bridge, config)
        print(json.dumps({"event": "started", "connection": flight.connection}), flush=True)
        try:
            while not stop.wait(0.5):
                pass
        finally:
            bridge.close()
            node.publish_status()
        return 0

    return run_node("m4bt ros flight", "m4bt_flight", args.mission, ros_arguments, CONFIG_SECTIONS, serve)
