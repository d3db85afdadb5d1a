"""``m4bt ros flight`` flies the MAVLink autopilot emulator, asked over DDS from another process.

The emulator runs in this process (its state is observed directly) and talks UDP on
127.0.0.1 with the flight node's pymavlink; the test is the executive's side
(:class:`~m4bt.ros.robot_commands.RobotCommandClient`).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from conftest import NodeProcess
from pymavlink.dialects.v20 import common as mavlink

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "hardware"))
from test_mavlink_bridge import fast_config, free_udp_port

from m4bt.config import M4Config
from m4bt.hardware.mavlink_emulator import MavlinkAutopilotEmulator
from m4bt.ros.robot_commands import RobotCommandClient, RobotRequestError
from m4bt.ros.runtime import RosRuntime
from m4bt.types import ReasonCode

WaitFor = Callable[[Callable[[], bool], float, str | Callable[[], str]], None]
StartM4bt = Callable[..., NodeProcess]
START_TIMEOUT_S = 30.0
FLIGHT_TIMEOUT_S = 30.0


@pytest.fixture
def autopilot() -> Iterator[tuple[MavlinkAutopilotEmulator, M4Config]]:
    port = free_udp_port()
    config = fast_config(port)
    with MavlinkAutopilotEmulator(port, config) as emulator:
        yield emulator, config


def _flight_node(start_m4bt: StartM4bt, config: M4Config) -> NodeProcess:
    return start_m4bt(
        *("ros", "flight", "--connection", config.flight.connection, "--ros-args"),
        *("-p", f"flight.clearance_m:={config.flight.clearance_m}"),
    )


def _client_once_heard(
    ros: RosRuntime, config: M4Config, flight: NodeProcess, wait_for: WaitFor
) -> RobotCommandClient:
    """The executive's side, once the flight node's status carries the autopilot's heartbeat."""
    client = RobotCommandClient(ros.node, config.ros)
    wait_for(
        lambda: client.flight_status.get("telemetry", {}).get("heartbeat_s") is not None,
        START_TIMEOUT_S,
        lambda: f"the flight node's status with a heartbeat\n{flight.output()}",
    )
    return client


def test_a_flight_request_flies_lands_and_reports_measured_energy_and_a_second_is_refused(
    start_m4bt: StartM4bt, wait_for: WaitFor, autopilot: tuple[MavlinkAutopilotEmulator, M4Config]
) -> None:
    emulator, config = autopilot
    flight = _flight_node(start_m4bt, config)
    with RosRuntime("test_flight_executive") as ros:
        client = _client_once_heard(ros, config, flight, wait_for)
        future = client.fly_to(3.0, 1.0)
        wait_for(lambda: emulator.state().in_air, START_TIMEOUT_S, "the take-off")
        second = client.fly_to(1.0, 1.0)
        wait_for(second.done, START_TIMEOUT_S, "the second request's answer")
        with pytest.raises(RobotRequestError) as refused:
            second.result(timeout=0)
        assert refused.value.reason is ReasonCode.FLIGHT_REFUSED
        wait_for(future.done, FLIGHT_TIMEOUT_S, lambda: f"the flight\n{flight.output()}")
        assert future.result(timeout=0) is True
        state = emulator.state()
        assert (state.north_m, state.east_m) == pytest.approx(
            (1.0, 3.0), abs=config.flight.arrival_tolerance_m
        )
        assert not state.in_air and not state.armed
        wait_for(
            lambda: client.flight_status.get("flights", {}).get("landed") == 1,
            5.0,
            "the status counting the landed flight",
        )
        measured = client.measured_flight_energy_j()
        assert measured is not None and measured > 0.0
        assert measured == pytest.approx(state.energy_used_j, abs=config.energy.flight_power_w * 0.6)
        assert client.flight_status["request_to_first_setpoint_ms"] is not None


def test_a_cancelled_flight_lands_where_it_is_and_the_executive_waits_for_the_landing(
    start_m4bt: StartM4bt, wait_for: WaitFor, autopilot: tuple[MavlinkAutopilotEmulator, M4Config]
) -> None:
    emulator, config = autopilot
    flight = _flight_node(start_m4bt, config)
    with RosRuntime("test_flight_cancel") as ros:
        client = _client_once_heard(ros, config, flight, wait_for)
        future = client.fly_to(0.0, 20.0)  # 20 m north
        wait_for(lambda: emulator.state().north_m > 2.0, START_TIMEOUT_S, "the cruise")
        assert future.cancel()  # what a halted FlyTo leaf does
        assert client.busy()  # landing: the executive must not fold the robot back yet
        wait_for(lambda: not client.busy(), FLIGHT_TIMEOUT_S, lambda: f"the landing\n{flight.output()}")
        state = emulator.state()
        assert not state.in_air and not state.armed
        assert 2.0 < state.north_m < 8.0  # landed about where the cancel came, far short of 20 m
        wait_for(
            lambda: client.flight_status.get("flights", {}).get(ReasonCode.CANCELED.value) == 1,
            5.0,
            "the status counting the canceled flight",
        )
        # A flight cancelled at once ends CANCELED on the ground (the bridge stops before arming).
        late = client.fly_to(0.0, 5.0)
        late.cancel()
        wait_for(lambda: not client.busy(), START_TIMEOUT_S, "the answer to the cancel")
        wait_for(
            lambda: client.flight_status.get("flights", {}).get(ReasonCode.CANCELED.value) == 2,
            5.0,
            "the status counting the second canceled flight",
        )
        assert not emulator.state().in_air and not emulator.state().armed
        assert client.flight_status["flights"].get("landed", 0) == 0


def test_the_bridge_killed_in_flight_leaves_the_landing_to_the_autopilot_and_the_executive_reports_it(
    start_m4bt: StartM4bt, wait_for: WaitFor, autopilot: tuple[MavlinkAutopilotEmulator, M4Config]
) -> None:
    emulator, config = autopilot
    flight = _flight_node(start_m4bt, config)
    with RosRuntime("test_flight_killed") as ros:
        client = _client_once_heard(ros, config, flight, wait_for)
        future = client.fly_to(0.0, 20.0)
        wait_for(
            lambda: emulator.state().landed_state == mavlink.MAV_LANDED_STATE_IN_AIR,
            START_TIMEOUT_S,
            "the cruise",
        )
        flight.process.kill()
        wait_for(future.done, config.ros.flight_status_timeout_s + 5.0, "the executive to notice")
        with pytest.raises(RobotRequestError) as lost:
            future.result(timeout=0)
        assert lost.value.reason is ReasonCode.FLIGHT_LINK_LOST
        wait_for(lambda: not emulator.state().in_air, 15.0, "the autopilot's own failsafe landing")
        assert "Failsafe: GCS lost, landing" in emulator.statustexts_sent
