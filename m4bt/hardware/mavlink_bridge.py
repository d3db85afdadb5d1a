"""The flight bridge: M4's flights through a MAVLink autopilot (ArduCopter's GUIDED and LAND modes).

PX4 is not supported as it is: PX4 reads DO_SET_MODE's main and sub mode from param2 and param3
(the bridge sends ArduPilot's custom mode number in param2), and NAV_TAKEOFF switches PX4 to its
own TAKEOFF mode, out of OFFBOARD, where an offboard take-off raises the setpoint instead.

:meth:`FlightBridge.fly_to` returns a future at once; a worker thread flies:

1. wait for a HEARTBEAT of the autopilot not older than ``flight.heartbeat_timeout_s`` (at most
   that long);
2. check the target (finite, inside ``flight.geofence_radius_m`` of the local origin) and the
   battery (``flight.low_battery_percent``);
3. stream SET_POSITION_TARGET_LOCAL_NED at ``flight.setpoint_rate_hz`` from the start (holding
   where the vehicle is: PX4 takes offboard only with setpoints flowing), set the position
   mode (COMMAND_LONG DO_SET_MODE, confirmed by COMMAND_ACK and the heartbeat's custom mode),
   arm (COMPONENT_ARM_DISARM; a refusal names the autopilot's STATUSTEXT), take off to
   ``flight.clearance_m`` (NAV_TAKEOFF);
4. fly to the target, the map frame converted to the autopilot's local NED frame;
5. land (the land mode), wait for EXTENDED_SYS_STATE ON_GROUND, disarm.

Failsafes fail the future with a :class:`FlightError` whose ``reason`` is the code of the
cause (``m4bt.types.ReasonCode``: FLIGHT_NO_HEARTBEAT, FLIGHT_ARMING_REFUSED,
FLIGHT_MODE_REFUSED, FLIGHT_LINK_LOST, FLIGHT_GEOFENCE, FLIGHT_LOW_BATTERY, FLIGHT_REFUSED,
CANCELED, FLIGHT_FAILED). m4bt never leaves the robot in the air: any failure in the air
(a timeout, a low battery, :meth:`FlightBridge.cancel`) lands and disarms first; a cancel
before arming ends the flight on the ground. Only a lost
link cannot be landed from here: the autopilot's own failsafe lands (the bridge's heartbeat
stops with it), and the flight fails with FLIGHT_LINK_LOST at once; should the link come back
within ``landing_timeout_s``, the bridge lands and disarms then.

The energy of each flight is measured: the change of BATTERY_STATUS ``energy_consumed``
(hJ) between the start and the end (:attr:`FlightBridge.energy_used_j`).
Malformed MAVLink bytes and messages of another system id are dropped and counted.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from m4bt.clock import Clock
from m4bt.config import FlightConfig
from m4bt.types import ReasonCode

log = logging.getLogger(__name__)

POSITION_TYPE_MASK = 0b0000_1101_1111_1000
"""SET_POSITION_TARGET_LOCAL_NED type_mask: x, y, z used; velocity, acceleration, yaw ignored."""
_POLL_S = 0.02
"""How often the worker looks at the telemetry while it waits."""
_ALTITUDE_TOLERANCE_M = 0.1
"""Take-off has reached the clearance when within this of it."""


class FlightError(RuntimeError):
    """A flight that did not complete; ``reason`` reaches the mission result."""

    def __init__(self, reason: ReasonCode, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass
class Telemetry:
    """The autopilot's state as last heard (clock seconds; NaN: not heard yet)."""

    heard_s: float = math.nan
    heartbeat_s: float = math.nan
    custom_mode: int = -1
    armed: bool = False
    landed_state: int = mavlink.MAV_LANDED_STATE_UNDEFINED
    north_m: float = math.nan
    east_m: float = math.nan
    down_m: float = math.nan
    battery_percent: float = math.nan
    energy_consumed_j: float = math.nan


def map_to_local(config: FlightConfig, x_m: float, y_m: float) -> tuple[float, float]:
    """A map-frame (ENU) point as (north, east) in the autopilot's local NED frame, m."""
    dx, dy = x_m - config.local_origin_x_m, y_m - config.local_origin_y_m
    heading = config.local_north_yaw_rad
    north = dx * math.cos(heading) + dy * math.sin(heading)
    east = dx * math.sin(heading) - dy * math.cos(heading)
    return north, east


def mavlink_connection(config: FlightConfig) -> Any:
    """The pymavlink connection of ``flight.connection``: ``udpin:``/``udpout:`` or a serial device."""
    return mavutil.mavlink_connection(
        config.connection,
        baud=config.baud_rate,
        source_system=config.own_system_id,
        source_component=mavlink.MAV_COMP_ID_ONBOARD_COMPUTER,
        autoreconnect=True,
    )


class FlightBridge:
    """Flights through one MAVLink connection (see the module docstring). Thread-safe."""

    def __init__(self, config: FlightConfig, cruise_speed_mps: float, clock: Clock) -> None:
        self._config = config
        self._cruise_speed_mps = cruise_speed_mps
        self._clock = clock
        self._link: Any = None
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._telemetry = Telemetry()
        self._acks: dict[int, tuple[int, float]] = {}
        self._statustexts: deque[str] = deque(maxlen=20)
        self._setpoint: tuple[float, float, float] | None = None
        self._busy = False
        self._guided_since_s = math.inf
        """When the current flight's position mode was confirmed (clock s)."""
        self._cancel = threading.Event()
        self._stop = threading.Event()
        self._reader: threading.Thread | None = None
        self.dropped: Counter[str] = Counter()
        """Messages dropped: 'bad_data' (malformed bytes), 'other_system' (another system id)."""
        self.energy_used_j = 0.0
        """Measured energy of the completed or failed flights so far (BATTERY_STATUS), J."""
        self.flights = Counter[str]()
        """Flights by outcome: 'landed' or a reason code value."""
        self.requested_s: float | None = None
        """CLOCK_MONOTONIC time at which the current (or last) flight was accepted."""
        self.first_setpoint_s: float | None = None
        """CLOCK_MONOTONIC time at which the current (or last) flight sent its first setpoint."""

    # -- life cycle -------------------------------------------------------------------------
    def start(self) -> None:
        """Open the connection and start reading it (and sending the bridge's 1 Hz heartbeat)."""
        self._link = mavlink_connection(self._config)
        self._stop.clear()
        self._reader = threading.Thread(target=self._read, name="mavlink-reader", daemon=True)
        self._reader.start()

    def close(self) -> None:
        """Cancel a flight (it lands first), stop reading and close the connection."""
        self.cancel()
        deadline = time.monotonic() + self._config.landing_timeout_s
        while self.busy and time.monotonic() < deadline:
            time.sleep(_POLL_S)
        self._stop.set()
        if self._reader is not None:
            self._reader.join(timeout=2.0)
        if self._link is not None:
            self._link.close()

    @property
    def busy(self) -> bool:
        with self._lock:
            return self._busy

    def telemetry(self) -> Telemetry:
        with self._lock:
            return Telemetry(**vars(self._telemetry))

    def cancel(self) -> None:
        """Stop a flight: in the air it lands and disarms, then its future fails with CANCELED."""
        self._cancel.set()

    # -- flights ----------------------------------------------------------------------------
    def fly_to(self, x_m: float, y_m: float) -> Future[bool]:
        """Fly to (x, y) in the map frame and land there; never blocks (see the module docstring)."""
        future: Future[bool] = Future()
        future.set_running_or_notify_cancel()
        with self._lock:
            if self._busy:
                future.set_exception(FlightError(ReasonCode.FLIGHT_REFUSED, "a flight is in progress"))
                return future
            self._busy = True
            self._cancel.clear()
            self.requested_s, self.first_setpoint_s = time.monotonic(), None
        worker = threading.Thread(target=self._run, args=(future, x_m, y_m), name="flight", daemon=True)
        worker.start()
        return future

    def _run(self, future: Future[bool], x_m: float, y_m: float) -> None:
        start_energy_j = math.nan
        try:
            self._fence(x_m, y_m)
            self._wait(
                lambda t: self._clock.now() - t.heartbeat_s <= self._config.heartbeat_timeout_s,
                self._config.heartbeat_timeout_s,
                ReasonCode.FLIGHT_NO_HEARTBEAT,
                f"no heartbeat from system {self._config.autopilot_system_id} on {self._config.connection}",
            )
            start_energy_j = self.telemetry().energy_consumed_j
            self._fly(map_to_local(self._config, x_m, y_m))
            self.flights["landed"] += 1
            future.set_result(True)
        except FlightError as error:
            self.flights[error.reason.value] += 1
            log.warning("flight failed (%s): %s", error.reason.value, error)
            future.set_exception(error)
            if error.reason is ReasonCode.FLIGHT_LINK_LOST:
                self._land_when_heard()
        finally:
            end_energy_j = self.telemetry().energy_consumed_j
            if math.isfinite(start_energy_j) and math.isfinite(end_energy_j):
                self.energy_used_j += max(0.0, end_energy_j - start_energy_j)
            with self._lock:
                self._setpoint = None
                self._busy = False

    def _land_when_heard(self) -> None:
        """After a lost link: land and disarm as soon as the link is back (the autopilot's failsafe may
        already be landing), trying for ``landing_timeout_s``; no new flight starts meanwhile."""
        deadline_s = self._clock.now() + self._config.landing_timeout_s
        while self._clock.now() < deadline_s and not self._stop.is_set():
            telemetry = self.telemetry()
            if self._clock.now() - telemetry.heard_s <= self._config.link_timeout_s:
                if telemetry.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND and not telemetry.armed:
                    return
                try:
                    self._land_and_disarm()
                    return
                except FlightError as error:
                    log.warning("landing after the lost link: %s", error)
            time.sleep(self._config.command_retry_s)
        log.error(
            "the link stayed lost for %s s: the autopilot's failsafe has the vehicle",
            self._config.landing_timeout_s,
        )

    def _fence(self, x_m: float, y_m: float) -> None:
        if not (math.isfinite(x_m) and math.isfinite(y_m)):
            raise FlightError(ReasonCode.FLIGHT_GEOFENCE, f"target ({x_m}, {y_m}) is not finite")
        north, east = map_to_local(self._config, x_m, y_m)
        if math.hypot(north, east) > self._config.geofence_radius_m:
            raise FlightError(
                ReasonCode.FLIGHT_GEOFENCE,
                f"target ({x_m:.2f}, {y_m:.2f}) lies {math.hypot(north, east):.1f} m from the local origin, "
                f"outside the {self._config.geofence_radius_m} m geofence",
            )

    def _fly(self, target_ne: tuple[float, float]) -> None:
        config = self._config
        now = self.telemetry()
        if math.isfinite(now.battery_percent) and now.battery_percent < config.low_battery_percent:
            raise FlightError(
                ReasonCode.FLIGHT_LOW_BATTERY,
                f"battery at {now.battery_percent:.0f} %, below {config.low_battery_percent} %: "
                "not taking off",
            )
        north, east = (now.north_m, now.east_m) if math.isfinite(now.north_m) else (0.0, 0.0)
        ground_down = now.down_m if math.isfinite(now.down_m) else 0.0
        with self._lock:
            self._setpoint = (north, east, ground_down)
        self._send_setpoint()
        self._not_canceled("the mode change")
        self._set_mode(config.guided_mode, "position (guided/offboard)")
        self._guided_since_s = self._clock.now()
        self._not_canceled("arming")
        self._arm()
        try:
            cruise_down = ground_down - config.clearance_m
            with self._lock:
                self._setpoint = (north, east, cruise_down)
            self._command(mavlink.MAV_CMD_NAV_TAKEOFF, param7=config.clearance_m)
            self._wait_airborne(
                lambda t: (
                    t.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
                    or abs(t.down_m - cruise_down) <= _ALTITUDE_TOLERANCE_M
                ),
                config.takeoff_timeout_s,
                f"take-off to {config.clearance_m} m",
            )
            with self._lock:
                self._setpoint = (target_ne[0], target_ne[1], cruise_down)
            distance_m = math.hypot(target_ne[0] - north, target_ne[1] - east)
            self._wait_airborne(
                lambda t: (
                    math.hypot(t.north_m - target_ne[0], t.east_m - target_ne[1])
                    <= config.arrival_tolerance_m
                ),
                distance_m / self._cruise_speed_mps + config.cruise_timeout_margin_s,
                f"the cruise of {distance_m:.1f} m",
            )
        except FlightError as error:
            if error.reason is not ReasonCode.FLIGHT_LINK_LOST:
                self._land_and_disarm()
            raise
        self._land_and_disarm()

    def _not_canceled(self, what: str) -> None:
        """On the ground: a flight cancelled before ``what`` ends there (CANCELED), never armed."""
        if self._cancel.is_set():
            raise FlightError(ReasonCode.CANCELED, f"flight canceled before {what}: it did not take off")

    def _wait_airborne(self, done: Callable[[Telemetry], bool], timeout_s: float, what: str) -> None:
        """Wait for ``done`` in the air, watching the link, the battery and a cancel."""
        deadline_s = self._clock.now() + timeout_s
        config = self._config
        while True:
            telemetry = self.telemetry()
            now_s = self._clock.now()
            if not now_s - telemetry.heard_s <= config.link_timeout_s:
                raise FlightError(
                    ReasonCode.FLIGHT_LINK_LOST,
                    f"nothing heard from the autopilot for {config.link_timeout_s} s during {what}: "
                    "its own failsafe lands",
                )
            if telemetry.battery_percent < config.low_battery_percent:
                raise FlightError(
                    ReasonCode.FLIGHT_LOW_BATTERY,
                    f"battery at {telemetry.battery_percent:.0f} % during {what}: landed at once",
                )
            if self._cancel.is_set():
                raise FlightError(ReasonCode.CANCELED, f"flight canceled during {what}: landed first")
            if telemetry.custom_mode != config.guided_mode and telemetry.heartbeat_s > self._guided_since_s:
                raise FlightError(
                    ReasonCode.FLIGHT_FAILED,
                    f"the autopilot left the position mode (now {telemetry.custom_mode}) during {what}",
                )
            if done(telemetry):
                return
            if now_s >= deadline_s:
                raise FlightError(ReasonCode.FLIGHT_FAILED, f"{what} not done within {timeout_s:.1f} s")
            time.sleep(_POLL_S)

    def _land_and_disarm(self) -> None:
        """Land where the vehicle is, wait for ON_GROUND, disarm (best effort; failures are logged)."""
        config = self._config
        with self._lock:
            self._setpoint = None
        try:
            self._set_mode(config.land_mode, "land")
        except FlightError as error:
            log.error("land mode refused (%s): commanding NAV_LAND", error)
            self._command(mavlink.MAV_CMD_NAV_LAND)
        deadline_s = self._clock.now() + config.landing_timeout_s
        while self.telemetry().landed_state != mavlink.MAV_LANDED_STATE_ON_GROUND:
            if self._clock.now() > deadline_s:
                raise FlightError(
                    ReasonCode.FLIGHT_FAILED,
                    f"not ON_GROUND {config.landing_timeout_s} s after the land command: the autopilot lands",
                )
            time.sleep(_POLL_S)
        if self.telemetry().armed:
            self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, param1=0.0)
            self._wait(
                lambda t: not t.armed,
                config.command_timeout_s,
                ReasonCode.FLIGHT_FAILED,
                "disarm after landing",
            )

    def _set_mode(self, custom_mode: int, name: str) -> None:
        sent_s = self._clock.now()
        result = self._acked(
            lambda: self._command(
                mavlink.MAV_CMD_DO_SET_MODE,
                param1=float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                param2=float(custom_mode),
            ),
            mavlink.MAV_CMD_DO_SET_MODE,
            ReasonCode.FLIGHT_MODE_REFUSED,
            f"{name} mode",
        )
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise FlightError(
                ReasonCode.FLIGHT_MODE_REFUSED, f"{name} mode ({custom_mode}) refused: {_result_name(result)}"
            )
        self._wait(
            lambda t: t.custom_mode == custom_mode and t.heartbeat_s >= sent_s,
            self._config.command_timeout_s,
            ReasonCode.FLIGHT_MODE_REFUSED,
            f"the autopilot in {name} mode ({custom_mode})",
        )

    def _arm(self) -> None:
        sent_s = self._clock.now()
        result = self._acked(
            lambda: self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, param1=1.0),
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
            ReasonCode.FLIGHT_ARMING_REFUSED,
            "arming",
        )
        if result != mavlink.MAV_RESULT_ACCEPTED:
            time.sleep(0.1)  # the STATUSTEXT that says why may trail the ACK
            with self._lock:
                why = self._statustexts[-1] if self._statustexts else "no STATUSTEXT"
            raise FlightError(
                ReasonCode.FLIGHT_ARMING_REFUSED, f"arming refused ({_result_name(result)}): {why}"
            )
        self._wait(
            lambda t: t.armed and t.heartbeat_s >= sent_s,
            self._config.command_timeout_s,
            ReasonCode.FLIGHT_ARMING_REFUSED,
            "the armed flag in the heartbeat",
        )

    def _acked(self, send: Callable[[], None], command: int, reason: ReasonCode, what: str) -> int:
        """Send a command until its COMMAND_ACK comes (every ``command_retry_s``); the ACK's result."""
        sent_s = self._clock.now()
        deadline_s = sent_s + self._config.command_timeout_s
        next_send_s = sent_s
        while True:
            now_s = self._clock.now()
            if now_s >= next_send_s:
                send()
                next_send_s = now_s + self._config.command_retry_s
            with self._lock:
                ack = self._acks.get(command)
            if ack is not None and ack[1] >= sent_s:
                return ack[0]
            if now_s > deadline_s:
                raise FlightError(
                    reason, f"no COMMAND_ACK for {what} within {self._config.command_timeout_s} s"
                )
            time.sleep(_POLL_S)

    def _wait(
        self, done: Callable[[Telemetry], bool], timeout_s: float, reason: ReasonCode, what: str
    ) -> None:
        deadline_s = self._clock.now() + timeout_s
        while not done(self.telemetry()):
            if self._clock.now() > deadline_s:
                raise FlightError(reason, f"{what}: not within {timeout_s} s")
            time.sleep(_POLL_S)

    # -- the link ---------------------------------------------------------------------------
    def _sent(self, send: Callable[[], None]) -> bool:
        """Run ``send`` once more if the socket reports an earlier error (a UDP peer gone); False: lost."""
        with self._send_lock:
            for _ in range(2):
                try:
                    send()
                    return True
                except OSError as error:
                    last = error
            self.dropped["send_failed"] += 1
            log.debug("MAVLink send failed: %s", last)
            return False

    def _command(self, command: int, param1: float = 0.0, param2: float = 0.0, param7: float = 0.0) -> None:
        self._sent(
            lambda: self._link.mav.command_long_send(
                self._config.autopilot_system_id,
                mavlink.MAV_COMP_ID_AUTOPILOT1,
                command,
                0,
                param1,
                param2,
                0.0,
                0.0,
                0.0,
                0.0,
                param7,
            )
        )

    def _send_setpoint(self) -> None:
        with self._lock:
            setpoint = self._setpoint
        if setpoint is None:
            return
        sent = self._sent(
            lambda: self._link.mav.set_position_target_local_ned_send(
                int(self._clock.now() * 1000) & 0xFFFFFFFF,
                self._config.autopilot_system_id,
                mavlink.MAV_COMP_ID_AUTOPILOT1,
                mavlink.MAV_FRAME_LOCAL_NED,
                POSITION_TYPE_MASK,
                *setpoint,
                *(0.0,) * 8,
            )
        )
        if sent and self.first_setpoint_s is None:
            self.first_setpoint_s = time.monotonic()

    def _send_heartbeat(self) -> None:
        self._sent(
            lambda: self._link.mav.heartbeat_send(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink.MAV_STATE_ACTIVE,
            )
        )

    def _read(self) -> None:
        next_heartbeat_s = next_setpoint_s = -math.inf
        setpoint_period_s = 1.0 / self._config.setpoint_rate_hz
        while not self._stop.is_set():
            now_s = self._clock.now()
            try:
                if now_s >= next_heartbeat_s:
                    next_heartbeat_s = now_s + 1.0
                    self._send_heartbeat()
                if now_s >= next_setpoint_s:
                    next_setpoint_s = now_s + setpoint_period_s
                    self._send_setpoint()
                message = self._link.recv_match(blocking=True, timeout=_POLL_S)
            except OSError as error:  # a serial port gone, UDP refused: keep trying
                log.debug("MAVLink link: %s", error)
                time.sleep(_POLL_S)
                continue
            if message is not None:
                self._receive(message)

    def _receive(self, message: Any) -> None:
        kind = message.get_type()
        if kind == "BAD_DATA":
            self.dropped["bad_data"] += 1
            return
        if message.get_srcSystem() != self._config.autopilot_system_id:
            self.dropped["other_system"] += 1
            return
        now_s = self._clock.now()
        with self._lock:
            telemetry = self._telemetry
            telemetry.heard_s = now_s
            if kind == "HEARTBEAT" and message.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1:
                telemetry.heartbeat_s = now_s
                telemetry.custom_mode = int(message.custom_mode)
                telemetry.armed = bool(message.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            elif kind == "EXTENDED_SYS_STATE":
                telemetry.landed_state = int(message.landed_state)
            elif kind == "LOCAL_POSITION_NED":
                telemetry.north_m, telemetry.east_m, telemetry.down_m = (
                    float(message.x),
                    float(message.y),
                    float(message.z),
                )
            elif kind == "BATTERY_STATUS":
                if message.battery_remaining >= 0:
                    telemetry.battery_percent = float(message.battery_remaining)
                if message.energy_consumed >= 0:
                    telemetry.energy_consumed_j = float(message.energy_consumed) * 100.0
            elif kind == "COMMAND_ACK":
                self._acks[int(message.command)] = (int(message.result), now_s)
            elif kind == "STATUSTEXT":
                self._statustexts.append(str(message.text))


def _result_name(result: int) -> str:
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name if entry is not None else str(result)
