"""Figures of the robot's aerial subtree over DDS (part of ``m4bt bench ros``: ``--parts transform flight``).

* ``transform_request_to_done_s``: from the executive's transform request (``RobotCommandClient``)
  to its feedback, ``m4bt ros drive`` moving the joints on the Dynamixel emulator at the
  configured Profile Velocity; median and max over alternating aerial / ground transforms
  (after an untimed one from the emulator's 0 deg start to ground).
  ``transform_budget_s`` is the configured transform time (``sim.transform_duration_s``) + 0.5 s,
  ``transform_joint_travel_s`` the joints' own travel time at ``morphology.profile_velocity_rpm``.
* ``flight_command_latency_ms``: from the executive's flight request to the first
  SET_POSITION_TARGET_LOCAL_NED that reaches the MAVLink autopilot emulator through ``m4bt ros
  flight`` (both ends read the machine's monotonic clock), median and p95 over short hops.
* ``failsafes_injected`` / ``failsafes_survived``: one flight per fault (no heartbeat, arming
  refused, mode refused, target outside the geofence, link drop in the air, low battery in the
  air); survived: the flight failed with the fault's own reason code and the vehicle ended on
  the ground disarmed (after a link drop: landed by the autopilot's own failsafe).
"""

from __future__ import annotations

import dataclasses
import socket
import statistics
import time
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from benchmarks.ros_nodes import m4bt_process
from m4bt.config import M4Config
from m4bt.types import Mode, ReasonCode

if TYPE_CHECKING:
    from m4bt.ros.environment import DdsEnvironment

_START_TIMEOUT_S = 90.0
_FLIGHT_TIMEOUT_S = 60.0
_HOP_M = 1.0
"""Length of each timed flight."""


def _wait(condition: Callable[[], bool], timeout_s: float, what: str, log: Path) -> None:
    deadline_s = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline_s:
            raise RuntimeError(
                f"timed out waiting for {what}; log:\n{log.read_text(errors='replace')[-2000:]}"
            )
        time.sleep(0.01)


def _settle(future: Future[bool], timeout_s: float, what: str, log: Path) -> BaseException | None:
    """Wait for ``future``; its exception (None when it succeeded)."""
    _wait(future.done, timeout_s, what, log)
    return future.exception(timeout=0)


def transform_figures(environment: DdsEnvironment, folder: Path, samples: int) -> dict[str, Any]:
    from m4bt.hardware.emulator import DynamixelEmulator
    from m4bt.ros.robot_commands import RobotCommandClient
    from m4bt.ros.runtime import RosRuntime

    config = M4Config()
    morphology = config.morphology
    link = str(folder / "dxl")
    log = folder / "drive.log"
    durations_s: list[float] = []
    with (
        DynamixelEmulator(config=config, link_path=link),
        m4bt_process(environment, log, "ros", "drive", "--port", link),
        RosRuntime("m4bt_bench_transform") as ros,
    ):
        client = RobotCommandClient(ros.node, config.ros)
        publisher_matched = ros.node.count_subscribers
        _wait(lambda: publisher_matched("m4bt/robot/command") > 0, _START_TIMEOUT_S, "the drive node", log)
        # Untimed: the emulated joints start at 0 deg, in neither mode; bring them to ground first.
        warm_up = client.transform(Mode.GROUND)
        if _settle(warm_up, morphology.transform_timeout_s + 5.0, "the warm-up transform", log) is not None:
            raise RuntimeError(f"the warm-up transform failed: {warm_up.exception()}")
        for index in range(samples):
            mode = Mode.AERIAL if index % 2 == 0 else Mode.GROUND
            asked_s = time.monotonic()
            future = client.transform(mode)
            error = _settle(future, morphology.transform_timeout_s + 5.0, f"transform {index}", log)
            if error is not None or future.result(timeout=0) is not True:
                raise RuntimeError(f"transform to {mode.value} failed: {error}")
            durations_s.append(time.monotonic() - asked_s)
    travel_deg = max(
        abs(a - g) for a, g in zip(morphology.aerial_angles_deg, morphology.ground_angles_deg, strict=True)
    )
    return {
        "transform_request_to_done_s": round(statistics.median(durations_s), 3),
        "transform_request_to_done_max_s": round(max(durations_s), 3),
        "transform_budget_s": config.sim.transform_duration_s + 0.5,
        "transform_joint_travel_s": round(travel_deg / 360.0 / (morphology.profile_velocity_rpm / 60.0), 3),
        "transforms_timed": len(durations_s),
    }


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def flight_figures(environment: DdsEnvironment, folder: Path, samples: int) -> dict[str, Any]:
    from pymavlink.dialects.v20 import common as mavlink

    from m4bt.hardware.mavlink_emulator import AutopilotFault, MavlinkAutopilotEmulator
    from m4bt.ros.robot_commands import RobotCommandClient
    from m4bt.ros.runtime import RosRuntime

    base = M4Config()
    port = _free_udp_port()
    config = dataclasses.replace(
        base,
        flight=dataclasses.replace(
            base.flight, connection=f"udpin:127.0.0.1:{port}", clearance_m=0.5, heartbeat_timeout_s=1.5
        ),
        mavlink_emulator=dataclasses.replace(
            base.mavlink_emulator, vertical_speed_mps=1.0, gcs_failsafe_s=3.0
        ),
    )
    flight = config.flight
    log = folder / "flight.log"
    latencies_ms: list[float] = []
    survived: dict[str, bool] = {}
    with (
        MavlinkAutopilotEmulator(port, config) as autopilot,
        m4bt_process(
            environment,
            log,
            "ros",
            "flight",
            "--connection",
            flight.connection,
            "--ros-args",
            "-p",
            f"flight.clearance_m:={flight.clearance_m}",
            "-p",
            f"flight.heartbeat_timeout_s:={flight.heartbeat_timeout_s}",
        ),
        RosRuntime("m4bt_bench_flight") as ros,
    ):
        client = RobotCommandClient(ros.node, config.ros)
        _wait(
            lambda: client.flight_status.get("telemetry", {}).get("heartbeat_s") is not None,
            _START_TIMEOUT_S,
            "the flight node's status",
            log,
        )

        def grounded() -> bool:
            state = autopilot.state()
            return not state.in_air and not state.armed

        def in_cruise() -> bool:
            return autopilot.state().landed_state == mavlink.MAV_LANDED_STATE_IN_AIR

        east = 0.0
        for index in range(samples):
            east = _HOP_M * (1 - index % 2)  # there and back
            asked_s = time.monotonic()
            future = client.fly_to(east, 0.0)
            error = _settle(future, _FLIGHT_TIMEOUT_S, f"flight {index}", log)
            if error is not None:
                raise RuntimeError(f"flight {index} failed: {error}")
            first = next((t for t in autopilot.setpoint_times_s if t >= asked_s), None)
            if first is None:
                raise RuntimeError(f"flight {index}: no setpoint reached the autopilot")
            latencies_ms.append((first - asked_s) * 1e3)

        def failsafe(
            name: str,
            reason: ReasonCode,
            fault: AutopilotFault | None,
            target: tuple[float, float],
            in_air: bool = False,
        ) -> None:
            if fault is not None and not in_air:
                autopilot.inject(fault)
            if fault is AutopilotFault.NO_HEARTBEAT:
                time.sleep(flight.heartbeat_timeout_s + 0.5)  # the last heartbeat grows old
            future = client.fly_to(*target)
            if in_air:
                _wait(in_cruise, _FLIGHT_TIMEOUT_S, f"{name}: the cruise", log)
                assert fault is not None
                autopilot.inject(fault)
            error = _settle(future, _FLIGHT_TIMEOUT_S, name, log)
            deadline_s = time.monotonic() + _FLIGHT_TIMEOUT_S
            while not grounded() and time.monotonic() < deadline_s:
                time.sleep(0.05)
            survived[name] = getattr(error, "reason", None) is reason and grounded()
            autopilot.clear_faults()
            _wait(
                lambda: client.flight_status.get("flying") is False, _FLIGHT_TIMEOUT_S, f"{name}: idle", log
            )

        far = (0.0, 10.0)
        failsafe("no_heartbeat", ReasonCode.FLIGHT_NO_HEARTBEAT, AutopilotFault.NO_HEARTBEAT, (east, 1.0))
        failsafe(
            "arming_refused", ReasonCode.FLIGHT_ARMING_REFUSED, AutopilotFault.ARMING_REFUSED, (east, 1.0)
        )
        failsafe("mode_refused", ReasonCode.FLIGHT_MODE_REFUSED, AutopilotFault.MODE_REFUSED, (east, 1.0))
        failsafe("geofence", ReasonCode.FLIGHT_GEOFENCE, None, (0.0, flight.geofence_radius_m + 5.0))
        failsafe("link_drop", ReasonCode.FLIGHT_LINK_LOST, AutopilotFault.LINK_DROP, far, True)
        failsafe("low_battery", ReasonCode.FLIGHT_LOW_BATTERY, AutopilotFault.LOW_BATTERY, far, True)
    return {
        "flight_command_latency_ms": round(statistics.median(latencies_ms), 2),
        "flight_command_latency_p95_ms": round(float(np.percentile(latencies_ms, 95)), 2),
        "flights_timed": len(latencies_ms),
        "failsafes_injected": len(survived),
        "failsafes_survived": sum(survived.values()),
        "failsafes": survived,
    }
