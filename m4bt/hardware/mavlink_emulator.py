"""A MAVLink autopilot emulator: an ArduCopter-like point mass on a UDP port of this machine.

It stands in for the autopilot in tests and bench runs, as :mod:`m4bt.hardware.emulator`
stands in for the servos, and speaks the MAVLink 2 common message set through pymavlink:

* out: HEARTBEAT (1 Hz; base mode with the armed and custom-mode flags, the custom mode),
  LOCAL_POSITION_NED and EXTENDED_SYS_STATE (landed state, 10 Hz), BATTERY_STATUS (2 Hz:
  energy consumed in hJ, charge in mAh, remaining %), COMMAND_ACK, STATUSTEXT;
* in: COMMAND_LONG (DO_SET_MODE, COMPONENT_ARM_DISARM, NAV_TAKEOFF, NAV_LAND), SET_MODE,
  SET_POSITION_TARGET_LOCAL_NED (position), HEARTBEAT of the bridge (for its GCS failsafe);
* a point mass that climbs and descends at ``mavlink_emulator.vertical_speed_mps`` and moves
  toward the position setpoint at ``energy.flight_speed_mps`` (1.5 m/s); off the ground it
  draws ``energy.flight_power_w`` (600 W) from the battery;
* ArduCopter's rules as far as the bridge needs them: arming in GUIDED or LAND only on the
  ground, take-off only armed in GUIDED, LAND descends where it is, disarm after
  ``auto_disarm_s`` landed in LAND, and its GCS failsafe: in the air with no heartbeat of the
  bridge for ``gcs_failsafe_s``, it switches to LAND by itself;
* fault injection (:class:`AutopilotFault`): no heartbeat, arming refused (with a PreArm
  STATUSTEXT), mode changes refused or acknowledged but never made, the link dropped both ways, a low battery.

Runs in a thread (:meth:`MavlinkAutopilotEmulator.start`) or as ``m4bt mavlink-emulator``.
It sends to ``127.0.0.1`` only, or talks on a pseudo-terminal (``serial_link``: a symlink to
its slave side, which the bridge opens as a serial device). The time of every position
setpoint received is kept
(:attr:`MavlinkAutopilotEmulator.setpoint_times_s`, CLOCK_MONOTONIC) for latency figures.
"""

from __future__ import annotations

import argparse
import contextlib
import enum
import math
import os
import signal
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass
from types import FrameType, TracebackType
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from m4bt.clock import Clock, WallClock
from m4bt.config import M4Config

LOOPBACK = "127.0.0.1"
POSITION_TYPE_MASK = 0b0000_1101_1111_1000
"""SET_POSITION_TARGET_LOCAL_NED type_mask using x, y, z only (velocities, accelerations, yaw ignored)."""
_FORCE_DISARM = 21196
"""COMMAND_LONG ARM_DISARM param2 that disarms in the air (ArduPilot and PX4)."""
_SETPOINT_TIMES_KEPT = 10_000


class _PtyLink(mavutil.mavfile):
    """The autopilot's end of a serial line: the master side of a pty, its slave reachable at ``path``.

    The bridge opens ``path`` as a serial device (pyserial), as it opens a USB autopilot.
    """

    def __init__(self, path: str, system_id: int) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._slave = slave
        self.path = path
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
        os.symlink(os.ttyname(slave), path)
        super().__init__(
            master, path, source_system=system_id, source_component=mavlink.MAV_COMP_ID_AUTOPILOT1
        )

    def recv(self, n: int | None = None) -> bytes:
        try:
            return os.read(self.fd, n or 4096)
        except (BlockingIOError, OSError):
            return b""

    def write(self, buf: bytes) -> None:
        with contextlib.suppress(BlockingIOError, OSError):  # nobody reads the line: bytes are lost
            os.write(self.fd, buf)

    def close(self) -> None:
        for fd in (self.fd, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)


class AutopilotFault(enum.Enum):
    """Faults that :meth:`MavlinkAutopilotEmulator.inject` turns on."""

    NO_HEARTBEAT = "no_heartbeat"
    """The autopilot sends no HEARTBEAT (everything else goes on)."""
    ARMING_REFUSED = "arming_refused"
    """Arming is refused with COMMAND_ACK FAILED and a 'PreArm' STATUSTEXT."""
    MODE_REFUSED = "mode_refused"
    """Mode changes are refused (COMMAND_ACK DENIED, the mode stays)."""
    MODE_STUCK = "mode_stuck"
    """Mode changes are acknowledged ACCEPTED but the mode never changes (a confused autopilot)."""
    LINK_DROP = "link_drop"
    """Every packet, in and out, is lost (a radio out of range, a cut cable)."""
    LOW_BATTERY = "low_battery"
    """battery_remaining drops to ``low_battery_remaining_percent``."""


@dataclass
class AutopilotState:
    """The emulated vehicle: local NED position (m), mode, arming, landed state, battery."""

    north_m: float = 0.0
    east_m: float = 0.0
    down_m: float = 0.0
    custom_mode: int = 0
    armed: bool = False
    landed_state: int = mavlink.MAV_LANDED_STATE_ON_GROUND
    target: tuple[float, float, float] | None = None
    energy_used_j: float = 0.0
    landed_since_s: float | None = None

    @property
    def in_air(self) -> bool:
        return self.landed_state != mavlink.MAV_LANDED_STATE_ON_GROUND


class MavlinkAutopilotEmulator:
    """An autopilot (system ``flight.autopilot_system_id``) that sends to ``127.0.0.1:port``.

    ``port`` is where the bridge listens (``udpin:127.0.0.1:PORT``); replies come back to
    this emulator's own port. Thread-safe: :meth:`inject`, :meth:`clear_faults` and
    :meth:`state` may be called from any thread.
    """

    def __init__(
        self,
        port: int | None,
        config: M4Config | None = None,
        clock: Clock | None = None,
        serial_link: str | None = None,
    ) -> None:
        self.config = config or M4Config()
        self._emulation = self.config.mavlink_emulator
        self._energy = self.config.energy
        self._flight = self.config.flight
        self._clock = clock or WallClock()
        self._serial_link = serial_link
        self._link: Any
        if serial_link is not None:
            self._link = _PtyLink(serial_link, self._flight.autopilot_system_id)
        elif port is not None:
            self._link = mavutil.mavlink_connection(
                f"udpout:{LOOPBACK}:{port}",
                source_system=self._flight.autopilot_system_id,
                source_component=mavlink.MAV_COMP_ID_AUTOPILOT1,
            )
        else:
            raise ValueError("give a UDP port or a serial link path")
        self._state = AutopilotState(custom_mode=self._flight.land_mode)
        self._faults: set[AutopilotFault] = set()
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._started_s = self._clock.now()
        self._last_step_s = self._started_s
        self._bridge_heard_s: float | None = None
        self._next_send_s: dict[str, float] = {}
        self.setpoint_times_s: deque[float] = deque(maxlen=_SETPOINT_TIMES_KEPT)
        """CLOCK_MONOTONIC time of each SET_POSITION_TARGET_LOCAL_NED received."""
        self.messages_received = 0
        self.statustexts_sent: list[str] = []

    # -- control ----------------------------------------------------------------------------
    def start(self) -> MavlinkAutopilotEmulator:
        self._thread = threading.Thread(target=self._serve, name="mavlink-emulator", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._link.close()

    def __enter__(self) -> MavlinkAutopilotEmulator:
        return self.start()

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        self.close()

    def inject(self, fault: AutopilotFault) -> None:
        with self._lock:
            self._faults.add(fault)
            if fault is AutopilotFault.LOW_BATTERY:
                remaining = self._emulation.low_battery_remaining_percent / 100.0
                used = self._emulation.battery_capacity_j * (1.0 - remaining)
                self._state.energy_used_j = max(self._state.energy_used_j, used)

    def clear_faults(self) -> None:
        with self._lock:
            self._faults.clear()

    def state(self) -> AutopilotState:
        """A copy of the vehicle's state now."""
        with self._lock:
            return AutopilotState(**vars(self._state))

    def battery_remaining_percent(self) -> int:
        with self._lock:
            return self._remaining_percent()

    # -- the loop ---------------------------------------------------------------------------
    def _serve(self) -> None:
        period_s = 1.0 / self._emulation.physics_rate_hz
        while not self._stop.is_set():
            while (message := self._receive()) is not None:
                with self._lock:
                    self._handle(message)
            with self._lock:
                now = self._clock.now()
                self._step(now - self._last_step_s, now)
                self._last_step_s = now
                self._send_periodic(now)
            self._stop.wait(period_s)

    def _receive(self) -> Any:
        try:
            message = self._link.recv_match(blocking=False)
        except (OSError, ValueError):
            return None
        if message is None:
            return None
        with self._lock:
            if AutopilotFault.LINK_DROP in self._faults:
                return False  # lost: read and dropped, look for more
        return message

    def _handle(self, message: Any) -> None:
        if message is False or message.get_type() == "BAD_DATA":
            return
        self.messages_received += 1
        kind = message.get_type()
        if kind == "HEARTBEAT":
            self._bridge_heard_s = self._clock.now()
        elif kind == "COMMAND_LONG" and self._for_me(message):
            self._command(message)
        elif kind == "SET_MODE" and message.target_system == self._flight.autopilot_system_id:
            self._set_mode(int(message.custom_mode))
        elif kind == "SET_POSITION_TARGET_LOCAL_NED" and self._for_me(message):
            self.setpoint_times_s.append(time.monotonic())
            if message.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED and self._state.custom_mode == (
                self._flight.guided_mode
            ):
                values = (float(message.x), float(message.y), float(message.z))
                if all(math.isfinite(value) for value in values) and self._state.in_air:
                    self._state.target = values

    def _for_me(self, message: Any) -> bool:
        return int(message.target_system) in (0, self._flight.autopilot_system_id)

    def _command(self, message: Any) -> None:
        command = int(message.command)
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            result = self._set_mode(int(message.param2))
        elif command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._arm(message.param1 == 1.0, message.param2 == _FORCE_DISARM)
        elif command == mavlink.MAV_CMD_NAV_TAKEOFF:
            result = self._takeoff(float(message.param7))
        elif command == mavlink.MAV_CMD_NAV_LAND:
            result = self._set_mode(self._flight.land_mode)
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        self._send("command_ack", command, result)

    def _set_mode(self, custom_mode: int) -> int:
        if AutopilotFault.MODE_REFUSED in self._faults:
            self._statustext(mavlink.MAV_SEVERITY_WARNING, f"Mode change to {custom_mode} failed")
            return mavlink.MAV_RESULT_DENIED
        if custom_mode not in (self._flight.guided_mode, self._flight.land_mode):
            return mavlink.MAV_RESULT_DENIED
        if AutopilotFault.MODE_STUCK in self._faults:
            return mavlink.MAV_RESULT_ACCEPTED
        self._state.custom_mode = custom_mode
        if custom_mode == self._flight.land_mode and self._state.in_air:
            self._state.landed_state = mavlink.MAV_LANDED_STATE_LANDING
            self._state.target = None
        return mavlink.MAV_RESULT_ACCEPTED

    def _arm(self, arm: bool, force: bool) -> int:
        state = self._state
        if not arm:
            if state.in_air and not force:
                return mavlink.MAV_RESULT_DENIED
            state.armed = False
            return mavlink.MAV_RESULT_ACCEPTED
        if AutopilotFault.ARMING_REFUSED in self._faults:
            self._statustext(mavlink.MAV_SEVERITY_CRITICAL, "PreArm: Battery below minimum arming voltage")
            return mavlink.MAV_RESULT_FAILED
        if state.in_air:
            return mavlink.MAV_RESULT_DENIED
        state.armed = True
        state.landed_since_s = None
        return mavlink.MAV_RESULT_ACCEPTED

    def _takeoff(self, altitude_m: float) -> int:
        state = self._state
        if not (state.armed and state.custom_mode == self._flight.guided_mode) or state.in_air:
            return mavlink.MAV_RESULT_DENIED
        if not (math.isfinite(altitude_m) and altitude_m > 0):
            return mavlink.MAV_RESULT_DENIED
        state.landed_state = mavlink.MAV_LANDED_STATE_TAKEOFF
        state.target = (state.north_m, state.east_m, -altitude_m)
        return mavlink.MAV_RESULT_ACCEPTED

    def _step(self, dt_s: float, now_s: float) -> None:
        state = self._state
        if dt_s <= 0:
            return
        if state.in_air:
            state.energy_used_j += self._energy.flight_power_w * dt_s
            if (
                self._bridge_heard_s is not None
                and now_s - self._bridge_heard_s > self._emulation.gcs_failsafe_s
                and state.custom_mode != self._flight.land_mode
            ):
                self._statustext(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe: GCS lost, landing")
                self._set_mode(self._flight.land_mode)
        climb = self._emulation.vertical_speed_mps * dt_s
        if state.landed_state == mavlink.MAV_LANDED_STATE_LANDING:
            state.down_m = min(0.0, state.down_m + climb)
            if state.down_m >= 0.0:
                state.landed_state = mavlink.MAV_LANDED_STATE_ON_GROUND
                state.landed_since_s = now_s
        elif state.in_air and state.target is not None:
            north, east, down = state.target
            step = self._energy.flight_speed_mps * dt_s
            dn, de = north - state.north_m, east - state.east_m
            distance = math.hypot(dn, de)
            scale = 1.0 if distance <= step else step / distance
            state.north_m += dn * scale
            state.east_m += de * scale
            state.down_m += max(-climb, min(climb, down - state.down_m))
            if state.landed_state == mavlink.MAV_LANDED_STATE_TAKEOFF and abs(down - state.down_m) < 0.05:
                state.landed_state = mavlink.MAV_LANDED_STATE_IN_AIR
        if (
            state.armed
            and not state.in_air
            and state.custom_mode == self._flight.land_mode
            and state.landed_since_s is not None
            and now_s - state.landed_since_s >= self._emulation.auto_disarm_s
        ):
            state.armed = False

    # -- sending ----------------------------------------------------------------------------
    def _due(self, name: str, period_s: float, now_s: float) -> bool:
        if now_s < self._next_send_s.get(name, -math.inf):
            return False
        self._next_send_s[name] = now_s + period_s
        return True

    def _send_periodic(self, now_s: float) -> None:
        state = self._state
        if self._due("heartbeat", 1.0, now_s) and AutopilotFault.NO_HEARTBEAT not in self._faults:
            base_mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                mavlink.MAV_MODE_FLAG_SAFETY_ARMED if state.armed else 0
            )
            status = mavlink.MAV_STATE_ACTIVE if state.armed else mavlink.MAV_STATE_STANDBY
            self._send(
                "heartbeat",
                mavlink.MAV_TYPE_QUADROTOR,
                mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                base_mode,
                state.custom_mode,
                status,
            )
        if self._due("position", 0.1, now_s):
            boot_ms = self._boot_ms(now_s)
            self._send(
                "local_position_ned", boot_ms, state.north_m, state.east_m, state.down_m, 0.0, 0.0, 0.0
            )
            self._send("extended_sys_state", mavlink.MAV_VTOL_STATE_UNDEFINED, state.landed_state)
        if self._due("battery", 0.5, now_s):
            voltage_mv = round(self._emulation.battery_voltage_v * 1000)
            current_ca = (
                round(self._energy.flight_power_w / self._emulation.battery_voltage_v * 100)
                if (state.in_air)
                else 0
            )
            charge_mah = round(state.energy_used_j / self._emulation.battery_voltage_v / 3.6)
            self._send(
                "battery_status",
                0,
                mavlink.MAV_BATTERY_FUNCTION_ALL,
                mavlink.MAV_BATTERY_TYPE_LIPO,
                32767,
                [voltage_mv] + [65535] * 9,
                current_ca,
                charge_mah,
                round(state.energy_used_j / 100.0),
                self._remaining_percent(),
            )

    def _remaining_percent(self) -> int:
        used = self._state.energy_used_j / self._emulation.battery_capacity_j
        remaining = round(100.0 * (1.0 - used))
        if AutopilotFault.LOW_BATTERY in self._faults:
            remaining = min(remaining, self._emulation.low_battery_remaining_percent)
        return max(0, min(100, remaining))

    def _boot_ms(self, now_s: float) -> int:
        return int((now_s - self._started_s) * 1000) & 0xFFFFFFFF

    def _statustext(self, severity: int, text: str) -> None:
        self.statustexts_sent.append(text)
        self._send("statustext", severity, text.encode()[:50])

    def _send(self, name: str, *fields: Any) -> None:
        if AutopilotFault.LINK_DROP in self._faults:
            return
        with contextlib.suppress(OSError):  # nobody listens yet: UDP refuses, the next period tries again
            getattr(self._link.mav, f"{name}_send")(*fields)


def cli_main(argv: list[str]) -> int:
    """``m4bt mavlink-emulator``: an emulated autopilot sending to 127.0.0.1:PORT until SIGINT or SIGTERM."""
    parser = argparse.ArgumentParser(
        prog="m4bt mavlink-emulator",
        description="Emulate a MAVLink autopilot (ArduCopter-like point mass, 1.5 m/s, 600 W) that sends "
        "to udp 127.0.0.1:PORT, where 'm4bt ros flight --connection udpin:127.0.0.1:PORT' listens.",
    )
    parser.add_argument(
        "--port", type=int, default=14550, help="the bridge's UDP port (default: %(default)s)"
    )
    parser.add_argument(
        "--fault",
        choices=[fault.value for fault in AutopilotFault],
        action="append",
        default=[],
        help="inject a fault from the start (repeatable)",
    )
    parser.add_argument(
        "--serial-link",
        default=None,
        help="talk on a pseudo-terminal instead of UDP, its device reachable at this symlink path "
        "(m4bt ros flight --connection PATH)",
    )
    args = parser.parse_args(argv)
    if not 0 < args.port < 65536:
        print(f"m4bt mavlink-emulator: error: --port {args.port} is not a UDP port", flush=True)
        return 2
    stop = threading.Event()

    def request_stop(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, request_stop)
    signal.signal(signal.SIGINT, request_stop)
    with MavlinkAutopilotEmulator(args.port, serial_link=args.serial_link) as emulator:
        for fault in args.fault:
            emulator.inject(AutopilotFault(fault))
        print(args.serial_link or f"udpin:{LOOPBACK}:{args.port}", flush=True)
        while not stop.wait(0.5):
            pass
    return 0
