"""The flight bridge against the MAVLink autopilot emulator, over UDP on 127.0.0.1 (pymavlink both ends)."""

from __future__ import annotations

import dataclasses
import math
import socket
import time
from collections.abc import Callable, Iterator

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from m4bt.clock import WallClock
from m4bt.config import M4Config
from m4bt.hardware.mavlink_bridge import FlightBridge, FlightError, map_to_local
from m4bt.hardware.mavlink_emulator import AutopilotFault, MavlinkAutopilotEmulator
from m4bt.types import ReasonCode

FLIGHT_TIMEOUT_S = 20.0


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def fast_config(port: int) -> M4Config:
    """Short flights: 0.5 m clearance at 1 m/s vertical speed, short timeouts."""
    config = M4Config()
    flight = dataclasses.replace(
        config.flight,
        connection=f"udpin:127.0.0.1:{port}",
        clearance_m=0.5,
        heartbeat_timeout_s=2.5,
        command_timeout_s=1.5,
        link_timeout_s=1.0,
    )
    emulator = dataclasses.replace(config.mavlink_emulator, vertical_speed_mps=1.0, gcs_failsafe_s=3.0)
    return dataclasses.replace(config, flight=flight, mavlink_emulator=emulator)


@pytest.fixture
def port() -> int:
    return free_udp_port()


@pytest.fixture
def config(port: int) -> M4Config:
    return fast_config(port)


@pytest.fixture
def emulator(port: int, config: M4Config) -> Iterator[MavlinkAutopilotEmulator]:
    with MavlinkAutopilotEmulator(port, config) as running:
        yield running


@pytest.fixture
def bridge(config: M4Config) -> Iterator[FlightBridge]:
    flying = FlightBridge(config.flight, config.energy.flight_speed_mps, WallClock())
    flying.start()
    yield flying
    flying.close()


def wait(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def failure(future: object) -> FlightError:
    with pytest.raises(FlightError) as failed:
        future.result(timeout=FLIGHT_TIMEOUT_S)  # type: ignore[attr-defined]
    return failed.value


def test_map_frame_becomes_local_ned() -> None:
    flight = M4Config().flight
    assert map_to_local(flight, 3.0, 1.0) == pytest.approx((1.0, 3.0))  # map y is north, x east
    turned = dataclasses.replace(flight, local_origin_x_m=1.0, local_north_yaw_rad=0.0)
    assert map_to_local(turned, 3.0, 1.0) == pytest.approx((2.0, -1.0))


def test_a_flight_takes_off_flies_lands_disarms_and_measures_its_energy(
    emulator: MavlinkAutopilotEmulator, bridge: FlightBridge, config: M4Config, port: int
) -> None:
    # Malformed bytes and another system's heartbeat reach the bridge's port: dropped and counted.
    wait(lambda: math.isfinite(bridge.telemetry().heartbeat_s), 5.0, "the first heartbeat")
    stranger = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=42, source_component=1)
    stranger.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0)
    stranger.write(b"\xfd\x09garbage that is no MAVLink frame\xfe\x00\x01")
    wait(lambda: bridge.dropped["other_system"] >= 1 and bridge.dropped["bad_data"] >= 1, 5.0, "the drops")
    started = time.monotonic()
    future = bridge.fly_to(3.0, 1.0)
    assert not future.done()
    wait(lambda: emulator.state().in_air, 10.0, "the take-off")
    assert future.result(timeout=FLIGHT_TIMEOUT_S) is True
    state = emulator.state()
    assert (state.north_m, state.east_m) == pytest.approx((1.0, 3.0), abs=config.flight.arrival_tolerance_m)
    assert not state.in_air and not state.armed and state.down_m == pytest.approx(0.0)
    assert bridge.first_setpoint_s is not None and bridge.first_setpoint_s - started < 0.5
    # 600 W in the air, measured through BATTERY_STATUS (hJ, 2 Hz) against the emulator's own count.
    assert state.energy_used_j > 0.0
    assert bridge.energy_used_j == pytest.approx(state.energy_used_j, abs=config.energy.flight_power_w * 0.6)
    assert bridge.flights["landed"] == 1
    stranger.close()


def test_no_heartbeat_fails_before_anything_is_sent(
    emulator: MavlinkAutopilotEmulator, bridge: FlightBridge, config: M4Config
) -> None:
    emulator.inject(AutopilotFault.NO_HEARTBEAT)
    timeout_s = config.flight.heartbeat_timeout_s
    wait(lambda: not time.monotonic() - bridge.telemetry().heartbeat_s <= timeout_s, 2 * timeout_s, "silence")
    error = failure(bridge.fly_to(1.0, 1.0))
    assert error.reason is ReasonCode.FLIGHT_NO_HEARTBEAT and "system 1" in str(error)
    assert not emulator.state().armed


def test_arming_refused_names_the_autopilots_reason(
    emulator: MavlinkAutopilotEmulator, bridge: FlightBridge
) -> None:
    emulator.inject(AutopilotFault.ARMING_REFUSED)
    error = failure(bridge.fly_to(1.0, 1.0))
    assert error.reason is ReasonCode.FLIGHT_ARMING_REFUSED and "PreArm: Battery below" in str(error)
    assert not emulator.state().in_air


@pytest.mark.parametrize("fault", [AutopilotFault.MODE_REFUSED, AutopilotFault.MODE_STUCK])
def test_a_mode_refused_or_never_reached_fails_on_the_ground(
    emulator: MavlinkAutopilotEmulator, bridge: FlightBridge, fault: AutopilotFault
) -> None:
    emulator.inject(fault)
    error = failure(bridge.fly_to(1.0, 1.0))
    assert error.reason is ReasonCode.FLIGHT_MODE_REFUSED
    assert not emulator.state().armed


@pytest.mark.parametrize("target", [(math.nan, 0.0), (0.0, 31.0)])
def test_a_target_outside_the_geofence_or_not_finite_is_refused(
    emulator: MavlinkAutopilotEmulator, bridge: FlightBridge, target: tuple[float, float]
) -> None:
    error = failure(bridge.fly_to(*target))
    assert error.reason is ReasonCode.FLIGHT_GEOFENCE
    assert not emulator.state().armed


def test_a_low_battery_in_the_air_lands_at_once_and_a_second_request_is_refused(
    emulator: MavlinkAutopilotEmulator, bridge: FlightBridge
) -> None:
    future = bridge.fly_to(0.0, 20.0)
    second = bridge.fly_to(1.0, 1.0)
    assert failure(second).reason is ReasonCode.FLIGHT_REFUSED
    wait(lambda: emulator.state().landed_state == mavlink.MAV_LANDED_STATE_IN_AIR, 10.0, "cruise")
    emulator.inject(AutopilotFault.LOW_BATTERY)
    error = failure(future)
    assert error.reason is ReasonCode.FLIGHT_LOW_BATTERY
    state = emulator.state()
    assert not state.in_air and not state.armed and state.north_m < 15.0


def test_a_cancel_in_the_air_lands_first(emulator: MavlinkAutopilotEmulator, bridge: FlightBridge) -> None:
    future = bridge.fly_to(0.0, 20.0)
    wait(lambda: emulator.state().landed_state == mavlink.MAV_LANDED_STATE_IN_AIR, 10.0, "cruise")
    bridge.cancel()
    assert failure(future).reason is ReasonCode.CANCELED
    assert not emulator.state().in_air and not emulator.state().armed


def test_link_loss_in_flight_is_reported_and_the_autopilot_lands_by_itself(
    emulator: MavlinkAutopilotEmulator, bridge: FlightBridge
) -> None:
    future = bridge.fly_to(0.0, 20.0)
    wait(lambda: emulator.state().landed_state == mavlink.MAV_LANDED_STATE_IN_AIR, 10.0, "cruise")
    emulator.inject(AutopilotFault.LINK_DROP)
    error = failure(future)
    assert error.reason is ReasonCode.FLIGHT_LINK_LOST
    wait(lambda: not emulator.state().in_air, 10.0, "the emulator's own failsafe landing")
    assert "Failsafe: GCS lost, landing" in emulator.statustexts_sent


def test_a_flight_over_a_serial_line(tmp_path: object) -> None:
    """The bridge on a serial device (pyserial on a pty) flies the emulator at the line's other end."""
    link = f"{tmp_path}/autopilot"
    config = fast_config(0)
    config = dataclasses.replace(config, flight=dataclasses.replace(config.flight, connection=link))
    with MavlinkAutopilotEmulator(None, config, serial_link=link) as emulator:
        bridge = FlightBridge(config.flight, config.energy.flight_speed_mps, WallClock())
        bridge.start()
        try:
            assert bridge.fly_to(1.0, 0.0).result(timeout=FLIGHT_TIMEOUT_S) is True
        finally:
            bridge.close()
        state = emulator.state()
        assert state.east_m == pytest.approx(1.0, abs=config.flight.arrival_tolerance_m)
        assert not state.in_air and not state.armed
