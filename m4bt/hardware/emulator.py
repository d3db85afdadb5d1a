"""A Dynamixel Protocol 2.0 servo emulator on a pseudo-terminal.

The emulator answers on the slave side of a pty exactly as XM540-W270-R servos answer on an
RS-485 bus, so that the real ``dynamixel-sdk`` code path (serial I/O, packets, byte
stuffing, CRC) runs in tests and bench runs without hardware. It implements:

* framing from the ROBOTIS e-manual: header ``FF FF FD 00``, ID, length, instruction,
  parameters with byte stuffing (``FF FF FD`` -> ``FF FF FD FD``), CRC-16 (polynomial 0x8005);
  status packets (instruction 0x55) with the error byte (Alert bit 0x80 + error number);
* instructions PING, READ, WRITE, REBOOT, SYNC READ, SYNC WRITE and FAST SYNC READ;
* the XM540-W270-R control table up to Backup Ready(147) with its access rights, ranges and
  limits; EEPROM writes refused with Access Error while Torque Enable is 1;
* velocity mode with a first-order speed response and integrated multi-turn position, position
  mode moving at Profile Velocity, Moving, and Present Position re-based within one turn on
  reboot, on a switch to position mode and on torque-on in position mode;
* the Bus Watchdog: with torque on, a servo that receives no instruction packet for longer than
  the armed period stops and reads -1; goal values then answer Data Range Error until 0 is
  written to the watchdog;
* Shutdown: a hardware error covered by Shutdown(63) turns the torque off, sets the Alert bit
  in every status packet, and only REBOOT clears it;
* fault injection: no reply, corrupted CRC, delayed reply, a hardware error, a disconnect, a
  stalled joint (position mode holds where it is, still Moving).

It runs in a thread (:meth:`DynamixelEmulator.start`) or as ``m4bt dxl-emulator``.
"""

from __future__ import annotations

import argparse
import contextlib
import enum
import math
import os
import select
import signal
import threading
import tty
from collections import deque
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from types import FrameType, TracebackType

from m4bt.clock import Clock, WallClock
from m4bt.config import M4Config
from m4bt.hardware.dynamixel import (
    ALERT_BIT,
    BUS_WATCHDOG_UNIT_MS,
    EEPROM_END,
    OperatingMode,
)

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_PACKET_LENGTH = 1024

INST_PING = 0x01
INST_READ = 0x02
INST_WRITE = 0x03
INST_REBOOT = 0x08
INST_STATUS = 0x55
INST_SYNC_READ = 0x82
INST_SYNC_WRITE = 0x83
INST_FAST_SYNC_READ = 0x8A

ERR_RESULT_FAIL = 0x01
ERR_INSTRUCTION = 0x02
ERR_CRC = 0x03
ERR_DATA_RANGE = 0x04
ERR_DATA_LENGTH = 0x05
ERR_DATA_LIMIT = 0x06
ERR_ACCESS = 0x07


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc16(data: bytes, crc: int = 0) -> int:
    """Protocol 2.0 CRC-16: polynomial 0x8005, initial value 0, not reflected."""
    for byte in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ byte) & 0xFF]) & 0xFFFF
    return crc


def add_stuffing(body: bytes) -> bytes:
    """Insert 0xFD after every ``FF FF FD`` in the instruction and parameter bytes."""
    out = bytearray()
    for byte in body:
        out.append(byte)
        if byte == 0xFD and out[-3:-1] == b"\xff\xff" and len(out) >= 3:
            out.append(0xFD)
    return bytes(out)


def remove_stuffing(body: bytes) -> bytes:
    """Undo :func:`add_stuffing`: ``FF FF FD FD`` becomes ``FF FF FD``."""
    out = bytearray()
    index = 0
    while index < len(body):
        out.append(body[index])
        if (
            body[index] == 0xFD
            and out[-3:-1] == b"\xff\xff"
            and index + 1 < len(body)
            and body[index + 1] == 0xFD
        ):
            index += 1
        index += 1
    return bytes(out)


def encode_packet(dxl_id: int, instruction: int, params: bytes = b"") -> bytes:
    """A complete Protocol 2.0 packet: header, ID, length, stuffed body, CRC (low byte first)."""
    body = add_stuffing(bytes([instruction]) + params)
    length = len(body) + 2
    head = HEADER + bytes([dxl_id, length & 0xFF, length >> 8])
    crc = crc16(head + body)
    return head + body + bytes([crc & 0xFF, crc >> 8])


def encode_status(dxl_id: int, error: int, data: bytes = b"") -> bytes:
    """A status packet (instruction 0x55) with its error byte."""
    return encode_packet(dxl_id, INST_STATUS, bytes([error]) + data)


@dataclass(frozen=True)
class Packet:
    """A received instruction packet (parameters already unstuffed)."""

    dxl_id: int
    instruction: int
    params: bytes
    crc_ok: bool


class PacketParser:
    """Splits a byte stream into packets; resynchronises on the header after garbage."""

    def __init__(self) -> None:
        self._buffer = bytearray()

    def feed(self, data: bytes) -> list[Packet]:
        """Append ``data`` and return every complete packet in it."""
        self._buffer += data
        packets: list[Packet] = []
        while True:
            start = self._buffer.find(HEADER)
            if start < 0:
                del self._buffer[: max(0, len(self._buffer) - 3)]  # keep a possible partial header
                return packets
            del self._buffer[:start]
            if len(self._buffer) < 7:
                return packets
            length = self._buffer[5] | (self._buffer[6] << 8)
            if length < 3 or length > MAX_PACKET_LENGTH:
                del self._buffer[:1]
                continue
            total = 7 + length
            if len(self._buffer) < total:
                return packets
            raw = bytes(self._buffer[:total])
            del self._buffer[:total]
            crc_ok = crc16(raw[:-2]) == (raw[-2] | (raw[-1] << 8))
            body = remove_stuffing(raw[7:-2])
            packets.append(Packet(raw[4], body[0], body[1:], crc_ok))


class Access(enum.Enum):
    READ = "R"
    READ_WRITE = "RW"


@dataclass(frozen=True)
class Field:
    """One item of the emulated control table (ROBOTIS e-manual, XM540-W270-R)."""

    name: str
    address: int
    size: int
    access: Access
    default: int
    low: int | None = None
    high: int | None = None
    signed: bool = False


R, RW = Access.READ, Access.READ_WRITE
FIELDS = (
    Field("model_number", 0, 2, R, 1120),
    Field("model_information", 2, 4, R, 0),
    Field("firmware_version", 6, 1, R, 0),
    Field("id", 7, 1, RW, 1, 0, 252),
    Field("baud_rate", 8, 1, RW, 1, 0, 7),
    Field("return_delay_time", 9, 1, RW, 250, 0, 254),
    Field("drive_mode", 10, 1, RW, 0, 0, 5),
    Field("operating_mode", 11, 1, RW, 3, 0, 16),
    Field("secondary_id", 12, 1, RW, 255, 0, 255),
    Field("protocol_type", 13, 1, RW, 2, 1, 2),
    Field("homing_offset", 20, 4, RW, 0, -1_044_479, 1_044_479, signed=True),
    Field("moving_threshold", 24, 4, RW, 10, 0, 1023),
    Field("temperature_limit", 31, 1, RW, 80, 0, 100),
    Field("max_voltage_limit", 32, 2, RW, 160, 95, 160),
    Field("min_voltage_limit", 34, 2, RW, 95, 95, 160),
    Field("pwm_limit", 36, 2, RW, 885, 0, 885),
    Field("current_limit", 38, 2, RW, 2047, 0, 2047),
    Field("velocity_limit", 44, 4, RW, 128, 0, 1023),
    Field("max_position_limit", 48, 4, RW, 4095, 0, 4095),
    Field("min_position_limit", 52, 4, RW, 0, 0, 4095),
    Field("external_port_mode_1", 56, 1, RW, 3, 0, 3),
    Field("external_port_mode_2", 57, 1, RW, 3, 0, 3),
    Field("external_port_mode_3", 58, 1, RW, 3, 0, 3),
    Field("startup_configuration", 60, 1, RW, 0, 0, 3),
    Field("shutdown", 63, 1, RW, 52, 0, 255),
    Field("torque_enable", 64, 1, RW, 0, 0, 1),
    Field("led", 65, 1, RW, 0, 0, 1),
    Field("status_return_level", 68, 1, RW, 2, 0, 2),
    Field("registered_instruction", 69, 1, R, 0),
    Field("hardware_error_status", 70, 1, R, 0),
    Field("velocity_i_gain", 76, 2, RW, 1920, 0, 16383),
    Field("velocity_p_gain", 78, 2, RW, 100, 0, 16383),
    Field("position_d_gain", 80, 2, RW, 0, 0, 16383),
    Field("position_i_gain", 82, 2, RW, 0, 0, 16383),
    Field("position_p_gain", 84, 2, RW, 800, 0, 16383),
    Field("feedforward_2nd_gain", 88, 2, RW, 0, 0, 16383),
    Field("feedforward_1st_gain", 90, 2, RW, 0, 0, 16383),
    Field("bus_watchdog", 98, 1, RW, 0, 0, 127, signed=True),
    Field("goal_pwm", 100, 2, RW, 885, signed=True),
    Field("goal_current", 102, 2, RW, 2047, signed=True),
    Field("goal_velocity", 104, 4, RW, 0, signed=True),
    Field("profile_acceleration", 108, 4, RW, 0, 0, 32767),
    Field("profile_velocity", 112, 4, RW, 0, 0, 32767),
    Field("goal_position", 116, 4, RW, 0, signed=True),
    Field("realtime_tick", 120, 2, R, 0),
    Field("moving", 122, 1, R, 0),
    Field("moving_status", 123, 1, R, 0),
    Field("present_pwm", 124, 2, R, 0, signed=True),
    Field("present_current", 126, 2, R, 0, signed=True),
    Field("present_velocity", 128, 4, R, 0, signed=True),
    Field("present_position", 132, 4, R, 0, signed=True),
    Field("velocity_trajectory", 136, 4, R, 0, signed=True),
    Field("position_trajectory", 140, 4, R, 0, signed=True),
    Field("present_input_voltage", 144, 2, R, 0),
    Field("present_temperature", 146, 1, R, 0),
    Field("backup_ready", 147, 1, R, 0),
)
TABLE_SIZE = 148
_FIELD_AT = {f.address: f for f in FIELDS}
_BY_NAME = {f.name: f for f in FIELDS}
_GOAL_FIELDS = {"goal_pwm", "goal_current", "goal_velocity", "goal_position"}
_OPERATING_MODES = {mode.value for mode in OperatingMode}
_POSITION_MODES = {
    OperatingMode.POSITION,
    OperatingMode.EXTENDED_POSITION,
    OperatingMode.CURRENT_BASED_POSITION,
}


class EmulatedServo:
    """One XM540-W270-R: its control table and a simple motor model.

    Not modelled: current, PWM and current-based modes (the motor coasts in them), profile
    acceleration, homing offset, gains, indirect addresses, REG WRITE / ACTION / BULK.
    """

    def __init__(self, dxl_id: int, model_number: int, config: M4Config, now_s: float) -> None:
        self._config = config
        self._drive = config.drive
        self._emulation = config.dxl_emulator
        self._table = bytearray(TABLE_SIZE)
        self._model_number = model_number
        self._reset_table(dxl_id)
        self._position_revs = 0.0
        self._velocity_rpm = 0.0
        self._watchdog_tripped = False
        self._last_packet_s = now_s
        self._updated_s = now_s
        self.stalled = False
        """A blocked joint (:attr:`FaultKind.STALL`): position mode does not move."""
        self.goal_velocity_log: deque[tuple[float, int]] = deque(maxlen=4096)
        """(time, value) of every accepted Goal Velocity write."""

    # -- control table ------------------------------------------------------------------------
    def _reset_table(self, dxl_id: int) -> None:
        eeprom = bytes(self._table[:EEPROM_END]) if any(self._table) else None
        for f in FIELDS:
            self._store(f, f.default)
        if eeprom is not None:  # EEPROM survives a reboot
            self._table[:EEPROM_END] = eeprom
        else:
            self._store(_BY_NAME["id"], dxl_id)
            self._store(_BY_NAME["model_number"], self._model_number)
            self._store(_BY_NAME["firmware_version"], self._emulation.firmware_version)
        self._store(_BY_NAME["present_input_voltage"], round(self._emulation.input_voltage_v * 10))
        self._store(_BY_NAME["present_temperature"], self._emulation.temperature_c)

    def _store(self, f: Field, value: int) -> None:
        self._table[f.address : f.address + f.size] = (value & ((1 << (8 * f.size)) - 1)).to_bytes(
            f.size, "little"
        )

    def value(self, name: str) -> int:
        """Current value of a control-table item by name (signed items as signed)."""
        f = _BY_NAME[name]
        raw = int.from_bytes(self._table[f.address : f.address + f.size], "little")
        if f.signed and raw >= 1 << (8 * f.size - 1):
            raw -= 1 << (8 * f.size)
        return raw

    @property
    def dxl_id(self) -> int:
        return self.value("id")

    @property
    def torque_enabled(self) -> bool:
        return self.value("torque_enable") == 1

    @property
    def hardware_error(self) -> int:
        return self.value("hardware_error_status")

    @property
    def return_delay_s(self) -> float:
        return self.value("return_delay_time") * 2e-6

    @property
    def velocity_rpm(self) -> float:
        """Present speed of the horn in rev/min (positive counter-clockwise)."""
        return self._velocity_rpm

    @property
    def stopped_by_watchdog(self) -> bool:
        return self._watchdog_tripped

    def commanded_velocity_units(self) -> int:
        """The speed the servo drives at: Goal Velocity, or 0 with torque off or the watchdog tripped."""
        if not self.torque_enabled or self._watchdog_tripped:
            return 0
        if self.value("operating_mode") != OperatingMode.VELOCITY:
            return 0
        return self.value("goal_velocity")

    # -- motor model --------------------------------------------------------------------------
    def advance(self, now_s: float) -> None:
        """Run the motor model up to ``now_s``, tripping the Bus Watchdog on the way if due."""
        while self._updated_s < now_s:
            end_s = now_s
            trip_s = self._watchdog_deadline()
            if trip_s is not None and trip_s < end_s:
                end_s = max(trip_s, self._updated_s)
            self._integrate(end_s - self._updated_s)
            self._updated_s = end_s
            if trip_s is not None and end_s >= trip_s:
                self._trip_watchdog()

    def _watchdog_deadline(self) -> float | None:
        period = self.value("bus_watchdog")
        if not self.torque_enabled or self._watchdog_tripped or period <= 0:
            return None
        return self._last_packet_s + period * BUS_WATCHDOG_UNIT_MS / 1000.0

    def _trip_watchdog(self) -> None:
        self._watchdog_tripped = True
        self._store(_BY_NAME["bus_watchdog"], -1)
        self._store(_BY_NAME["profile_acceleration"], 0)
        self._store(_BY_NAME["profile_velocity"], 0)

    def _integrate(self, dt_s: float) -> None:
        if dt_s <= 0:
            return
        unit = self._drive.velocity_unit_rpm
        max_rpm = self._drive.motor_max_rpm
        mode = self.value("operating_mode")
        if self.torque_enabled and mode in _POSITION_MODES and not self._watchdog_tripped:
            if self.stalled:
                self._velocity_rpm = 0.0
                return
            profile_rpm = self.value("profile_velocity") * unit
            speed_rpm = min(profile_rpm, max_rpm) if profile_rpm > 0 else max_rpm
            goal_revs = self.value("goal_position") / self._drive.encoder_pulses_per_rev
            remaining = goal_revs - self._position_revs
            step = speed_rpm / 60.0 * dt_s
            if abs(remaining) <= step:
                self._position_revs = goal_revs
                self._velocity_rpm = 0.0
            else:
                self._position_revs += math.copysign(step, remaining)
                self._velocity_rpm = math.copysign(speed_rpm, remaining)
            return
        target = min(max(self.commanded_velocity_units() * unit, -max_rpm), max_rpm)
        tau = self._emulation.velocity_time_constant_s
        decay = math.exp(-dt_s / tau)
        start = self._velocity_rpm
        self._position_revs += (target * dt_s + (start - target) * tau * (1.0 - decay)) / 60.0
        self._velocity_rpm = target + (start - target) * decay

    def _rebase_within_turn(self) -> None:
        self._position_revs -= math.floor(self._position_revs)

    def _refresh(self, now_s: float) -> None:
        self.advance(now_s)
        unit = self._drive.velocity_unit_rpm
        velocity_units = round(self._velocity_rpm / unit)
        pulses = round(self._position_revs * self._drive.encoder_pulses_per_rev)
        self._store(_BY_NAME["present_velocity"], velocity_units)
        self._store(_BY_NAME["present_position"], pulses)
        if self.value("operating_mode") in _POSITION_MODES:
            moving = self.torque_enabled and pulses != self.value("goal_position")
        else:
            moving = abs(velocity_units) > self.value("moving_threshold")
        self._store(_BY_NAME["moving"], int(moving))
        self._store(_BY_NAME["realtime_tick"], int(now_s * 1000) % 32768)

    # -- instructions -------------------------------------------------------------------------
    def heard(self, now_s: float) -> None:
        """An instruction packet for this servo arrived: feed the Bus Watchdog."""
        self.advance(now_s)
        self._last_packet_s = now_s

    def status_error(self, error: int = 0) -> int:
        """Error byte of a status packet: ``error`` plus the Alert bit when a hardware error is set."""
        return error | (ALERT_BIT if self.hardware_error else 0)

    def read(self, address: int, length: int, now_s: float) -> tuple[int, bytes]:
        """READ: (error number, data)."""
        if length < 1 or address + length > TABLE_SIZE:
            return ERR_ACCESS, b""
        self._refresh(now_s)
        return 0, bytes(self._table[address : address + length])

    def write(self, address: int, data: bytes, now_s: float) -> int:
        """WRITE: the error number (0 when applied). All items are checked before any is stored."""
        self.advance(now_s)
        writes: list[tuple[Field, int]] = []
        position = address
        while position < address + len(data):
            f = _FIELD_AT.get(position)
            if f is None:
                return ERR_ACCESS
            if position + f.size > address + len(data):
                return ERR_DATA_LENGTH
            raw = int.from_bytes(data[position - address : position - address + f.size], "little")
            if f.signed and raw >= 1 << (8 * f.size - 1):
                raw -= 1 << (8 * f.size)
            writes.append((f, raw))
            position += f.size
        if not writes:
            return ERR_DATA_LENGTH
        for f, value in writes:
            error = self._check_write(f, value)
            if error:
                return error
        for f, value in writes:
            self._apply(f, value, now_s)
        return 0

    def _check_write(self, f: Field, value: int) -> int:
        if f.access is not Access.READ_WRITE:
            return ERR_ACCESS
        if f.address < EEPROM_END and self.torque_enabled:
            return ERR_ACCESS  # EEPROM is locked while the torque is on
        if f.name in _GOAL_FIELDS and self._watchdog_tripped:
            return ERR_DATA_RANGE
        if f.name == "bus_watchdog" and self._watchdog_tripped and value != 0:
            return ERR_DATA_RANGE
        if f.name == "operating_mode" and value not in _OPERATING_MODES:
            return ERR_DATA_RANGE
        if f.name == "torque_enable" and value == 1 and self.hardware_error:
            return ERR_RESULT_FAIL  # after a Shutdown only REBOOT restores the torque
        if (f.low is not None and value < f.low) or (f.high is not None and value > f.high):
            return ERR_DATA_RANGE
        limits = {
            "goal_velocity": self.value("velocity_limit"),
            "goal_pwm": self.value("pwm_limit"),
            "goal_current": self.value("current_limit"),
        }
        if f.name in limits and abs(value) > limits[f.name]:
            return ERR_DATA_LIMIT
        in_position_mode = self.value("operating_mode") == OperatingMode.POSITION
        if f.name == "goal_position" and in_position_mode:
            low, high = self.value("min_position_limit"), self.value("max_position_limit")
            if not low <= value <= high:
                return ERR_DATA_LIMIT
        return 0

    def _apply(self, f: Field, value: int, now_s: float) -> None:
        was_on = self.torque_enabled
        self._store(f, value)
        if f.name == "goal_velocity":
            self.goal_velocity_log.append((now_s, value))
        elif f.name == "bus_watchdog" and value == 0:
            self._watchdog_tripped = False
        elif f.name == "operating_mode":
            self._store(_BY_NAME["profile_acceleration"], 0)
            self._store(_BY_NAME["profile_velocity"], 0)
            self._store(_BY_NAME["goal_pwm"], self.value("pwm_limit"))
            self._store(_BY_NAME["goal_current"], self.value("current_limit"))
            if value == OperatingMode.POSITION:
                self._rebase_within_turn()
        elif f.name == "torque_enable" and value == 1 and not was_on:
            self._last_packet_s = now_s
            if self.value("operating_mode") == OperatingMode.POSITION:
                self._rebase_within_turn()
            if self.value("operating_mode") in _POSITION_MODES:
                pulses = round(self._position_revs * self._drive.encoder_pulses_per_rev)
                self._store(_BY_NAME["goal_position"], pulses)

    def raise_hardware_error(self, bits: int) -> None:
        """A hardware error: set its bits; the torque goes off when Shutdown(63) covers one of them."""
        self._store(_BY_NAME["hardware_error_status"], self.hardware_error | bits)
        if bits & self.value("shutdown"):
            self._store(_BY_NAME["torque_enable"], 0)

    def reboot(self, now_s: float) -> None:
        """REBOOT (or power cycle): RAM back to defaults, errors cleared, position within one turn."""
        self.advance(now_s)
        self._reset_table(self.dxl_id)
        self._watchdog_tripped = False
        self._velocity_rpm = 0.0
        self._rebase_within_turn()
        self._last_packet_s = now_s


class FaultKind(enum.Enum):
    """Faults that :meth:`DynamixelEmulator.inject` can put on the bus."""

    NO_REPLY = "no_reply"
    """Servos process instructions but send no status packet."""
    CORRUPT_CRC = "corrupt_crc"
    """Status packets go out with a wrong CRC."""
    DELAYED_REPLY = "delayed_reply"
    """Status packets go out ``dxl_emulator.delayed_reply_s`` late."""
    HARDWARE_ERROR = "hardware_error"
    """Servos raise ``dxl_emulator.injected_hardware_error`` (Shutdown: torque off, Alert bit)."""
    DISCONNECT = "disconnect"
    """The pty is hung up (an unplugged USB adapter); clearing it opens a new one at ``link_path``."""
    STALL = "stall"
    """In position mode the servos stop where they are (a blocked joint): Moving stays 1, no error."""


class DynamixelEmulator:
    """XM540-W270-R servos behind one pseudo-terminal.

    ``servo_ids`` defaults to the wheel and joint IDs of ``config``; ``models`` overrides the
    model number of some IDs (default: ``drive.model_number`` for wheels,
    ``morphology.joint_model_number`` for the others). With ``link_path`` the pty is also
    reachable through that symlink, which survives a DISCONNECT fault (a new pty, same path).
    """

    def __init__(
        self,
        servo_ids: Sequence[int] | None = None,
        *,
        config: M4Config | None = None,
        models: Mapping[int, int] | None = None,
        link_path: str | None = None,
        clock: Clock | None = None,
    ) -> None:
        self.config = config or M4Config()
        self._clock = clock or WallClock()
        ids = (
            list(servo_ids)
            if servo_ids is not None
            else [
                *self.config.drive.motor_ids,
                *self.config.morphology.joint_ids,
            ]
        )
        if len(set(ids)) != len(ids) or not all(0 <= i <= 252 for i in ids):
            raise ValueError(f"servo IDs must be distinct and within 0..252, found {ids}")
        now = self._clock.now()
        self._servos = {i: EmulatedServo(i, self._model_for(i, models or {}), self.config, now) for i in ids}
        self._lock = threading.RLock()
        self._faults: dict[FaultKind, set[int]] = {}
        self._parser = PacketParser()
        self._outbox: deque[tuple[float, bytes]] = deque()
        self._link_path = link_path
        self._master: int | None = None
        self._slave: int | None = None
        self._slave_name = ""
        self._wake_read, self._wake_write = os.pipe()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.packets_received = 0
        self._open_pty()

    def _model_for(self, dxl_id: int, models: Mapping[int, int]) -> int:
        if dxl_id in models:
            return models[dxl_id]
        if dxl_id in self.config.drive.motor_ids:
            return self.config.drive.model_number
        return self.config.morphology.joint_model_number

    # -- pty ----------------------------------------------------------------------------------
    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave, self._slave_name = master, slave, os.ttyname(slave)
        if self._link_path is not None:
            temporary = f"{self._link_path}.{os.getpid()}.tmp"
            with contextlib.suppress(FileNotFoundError):
                os.unlink(temporary)
            os.symlink(self._slave_name, temporary)
            os.replace(temporary, self._link_path)

    def _close_pty(self) -> None:
        for fd in (self._master, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = None
        if self._link_path is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self._link_path)

    @property
    def port_path(self) -> str:
        """The device path to give to ``PortHandler`` (the symlink when there is one)."""
        return self._link_path or self._slave_name

    # -- lifecycle ----------------------------------------------------------------------------
    def start(self) -> DynamixelEmulator:
        """Serve in a daemon thread; returns self."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._serve, name="dxl-emulator", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving and release the pty."""
        self._stop.set()
        os.write(self._wake_write, b"x")
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        with self._lock:
            self._close_pty()
        for fd in (self._wake_read, self._wake_write):
            with contextlib.suppress(OSError):
                os.close(fd)

    def __enter__(self) -> DynamixelEmulator:
        return self.start()

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        self.close()

    # -- inspection and faults ----------------------------------------------------------------
    def servo(self, dxl_id: int) -> EmulatedServo:
        """The emulated servo ``dxl_id``, its model run up to now (for inspection by tests and benches)."""
        with self._lock:
            servo = self._servos[dxl_id]
            servo.advance(self._clock.now())
            return servo

    @property
    def servo_ids(self) -> list[int]:
        return list(self._servos)

    def inject(self, kind: FaultKind, ids: Collection[int] | None = None) -> None:
        """Start fault ``kind`` on ``ids`` (default: every servo; DISCONNECT is always global)."""
        with self._lock:
            targets = set(self._servos if ids is None else ids)
            self._faults.setdefault(kind, set()).update(targets)
            if kind is FaultKind.HARDWARE_ERROR:
                for dxl_id in targets:
                    self._servos[dxl_id].raise_hardware_error(
                        self.config.dxl_emulator.injected_hardware_error
                    )
            elif kind is FaultKind.STALL:
                for dxl_id in targets:
                    self._servos[dxl_id].stalled = True
            elif kind is FaultKind.DISCONNECT:
                self._close_pty()
                self._outbox.clear()
                self._parser = PacketParser()
        os.write(self._wake_write, b"x")

    def clear_faults(self) -> None:
        """End every fault. A hardware error ends as an operator would end it: by power-cycling the
        servos concerned (RAM defaults, torque off); a disconnect ends with a new pty."""
        with self._lock:
            now = self._clock.now()
            for dxl_id in self._faults.get(FaultKind.HARDWARE_ERROR, set()):
                self._servos[dxl_id].reboot(now)
            if FaultKind.DISCONNECT in self._faults:
                self._open_pty()
            for dxl_id in self._faults.get(FaultKind.STALL, set()):
                self._servos[dxl_id].stalled = False
            self._faults.clear()
        os.write(self._wake_write, b"x")

    def _faulty(self, kind: FaultKind, dxl_id: int) -> bool:
        return dxl_id in self._faults.get(kind, ())

    # -- serving ------------------------------------------------------------------------------
    def _serve(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                master = self._master
                due_s = self._outbox[0][0] if self._outbox else None
            now = self._clock.now()
            timeout = 0.02 if due_s is None else min(0.02, max(0.0, due_s - now))
            watched = [self._wake_read] + ([master] if master is not None else [])
            try:
                readable, _, _ = select.select(watched, [], [], timeout)
            except (OSError, ValueError):
                continue  # the pty was replaced under us: look again
            if self._wake_read in readable:
                with contextlib.suppress(OSError):
                    os.read(self._wake_read, 64)
            if master is not None and master in readable:
                try:
                    data = os.read(master, 4096)
                except OSError:
                    data = b""
                if data:
                    self.receive(data)
            self._tick()

    def _tick(self) -> None:
        with self._lock:
            now = self._clock.now()
            for servo in self._servos.values():
                servo.advance(now)
            while self._outbox and self._outbox[0][0] <= now:
                _, reply = self._outbox.popleft()
                if self._master is not None:
                    with contextlib.suppress(OSError):
                        os.write(self._master, reply)

    def receive(self, data: bytes) -> None:
        """Handle bytes arriving from the controller (the serving thread calls this)."""
        with self._lock:
            now = self._clock.now()
            for packet in self._parser.feed(data):
                self.packets_received += 1
                replies = self._handle(packet, now)
                self._queue(replies, now)

    def _queue(self, replies: list[tuple[EmulatedServo, bytes]], now_s: float) -> None:
        due_s = max([now_s] + [t for t, _ in self._outbox])
        for servo, reply in replies:
            if self._faulty(FaultKind.NO_REPLY, servo.dxl_id):
                continue
            if self._faulty(FaultKind.CORRUPT_CRC, servo.dxl_id):
                reply = reply[:-1] + bytes([reply[-1] ^ 0xFF])
            delay_s = servo.return_delay_s
            if self._faulty(FaultKind.DELAYED_REPLY, servo.dxl_id):
                delay_s += self.config.dxl_emulator.delayed_reply_s
            due_s = max(due_s, now_s + delay_s)
            self._outbox.append((due_s, reply))

    def _handle(self, packet: Packet, now_s: float) -> list[tuple[EmulatedServo, bytes]]:
        servo = self._servos.get(packet.dxl_id)
        if packet.dxl_id != BROADCAST_ID and servo is None:
            return []
        if not packet.crc_ok:
            if servo is None:
                return []
            return [(servo, encode_status(servo.dxl_id, servo.status_error(ERR_CRC)))]
        if packet.dxl_id == BROADCAST_ID:
            return self._handle_broadcast(packet, now_s)
        assert servo is not None
        servo.heard(now_s)
        return self._handle_unicast(servo, packet, now_s)

    def _handle_unicast(
        self, servo: EmulatedServo, packet: Packet, now_s: float
    ) -> list[tuple[EmulatedServo, bytes]]:
        params, level = packet.params, servo.value("status_return_level")
        if packet.instruction == INST_PING:
            model = servo.value("model_number")
            data = bytes([model & 0xFF, model >> 8, servo.value("firmware_version")])
            return [(servo, encode_status(servo.dxl_id, servo.status_error(), data))]
        if packet.instruction == INST_READ:
            if len(params) != 4:
                error, data = ERR_DATA_LENGTH, b""
            else:
                error, data = servo.read(params[0] | params[1] << 8, params[2] | params[3] << 8, now_s)
            return (
                [(servo, encode_status(servo.dxl_id, servo.status_error(error), data))] if level >= 1 else []
            )
        if packet.instruction == INST_WRITE:
            error = (
                ERR_DATA_LENGTH
                if len(params) < 3
                else servo.write(params[0] | params[1] << 8, params[2:], now_s)
            )
            return [(servo, encode_status(servo.dxl_id, servo.status_error(error)))] if level >= 2 else []
        if packet.instruction == INST_REBOOT:
            reply = encode_status(servo.dxl_id, servo.status_error())
            servo.reboot(now_s)
            return [(servo, reply)]
        return [(servo, encode_status(servo.dxl_id, servo.status_error(ERR_INSTRUCTION)))]

    def _handle_broadcast(self, packet: Packet, now_s: float) -> list[tuple[EmulatedServo, bytes]]:
        params = packet.params
        if packet.instruction == INST_PING:
            replies = []
            for servo in sorted(self._servos.values(), key=lambda s: s.dxl_id):
                servo.heard(now_s)
                replies += self._handle_unicast(servo, packet, now_s)
            return replies
        if packet.instruction == INST_SYNC_WRITE and len(params) >= 4:
            address, length = params[0] | params[1] << 8, params[2] | params[3] << 8
            for start in range(4, len(params) - length, length + 1):
                target = self._servos.get(params[start])
                if target is not None:
                    target.heard(now_s)
                    target.write(address, params[start + 1 : start + 1 + length], now_s)
            return []
        if packet.instruction in (INST_SYNC_READ, INST_FAST_SYNC_READ) and len(params) >= 5:
            address, length = params[0] | params[1] << 8, params[2] | params[3] << 8
            targets = [self._servos[i] for i in params[4:] if i in self._servos]
            for servo in targets:
                servo.heard(now_s)
            if packet.instruction == INST_SYNC_READ:
                replies = []
                for servo in targets:
                    error, data = servo.read(address, length, now_s)
                    replies.append((servo, encode_status(servo.dxl_id, servo.status_error(error), data)))
                return replies
            return self._fast_sync_read(targets, address, length, now_s)
        return []

    def _fast_sync_read(
        self, targets: list[EmulatedServo], address: int, length: int, now_s: float
    ) -> list[tuple[EmulatedServo, bytes]]:
        """One status packet from ID 0xFE: per servo error, ID, data, CRC; the last CRC is the packet's."""
        if not targets:
            return []
        body = bytearray()
        for index, servo in enumerate(targets):
            error, data = servo.read(address, length, now_s)
            body += bytes([servo.status_error(error), servo.dxl_id]) + data.ljust(length, b"\x00")
            if index < len(targets) - 1:
                crc = crc16(bytes(body))
                body += bytes([crc & 0xFF, crc >> 8])
        return [(targets[-1], encode_packet(BROADCAST_ID, INST_STATUS, bytes(body)))]


def cli_main(argv: list[str]) -> int:
    """``m4bt dxl-emulator``: serve emulated servos on a pty until SIGINT or SIGTERM."""
    config = M4Config()
    default_ids = [*config.drive.motor_ids, *config.morphology.joint_ids]
    parser = argparse.ArgumentParser(
        prog="m4bt dxl-emulator",
        description="Emulate Dynamixel XM540-W270-R servos (Protocol 2.0) on a pseudo-terminal. "
        "Prints the device path to give to 'm4bt drive --port'.",
    )
    parser.add_argument(
        "--ids", type=int, nargs="+", default=default_ids, help="servo IDs (default: %(default)s)"
    )
    parser.add_argument("--link", help="also expose the pty through this symlink path")
    args = parser.parse_args(argv)
    try:
        emulator = DynamixelEmulator(args.ids, config=config, link_path=args.link)
    except (ValueError, OSError) as error:
        print(f"m4bt dxl-emulator: error: {error}", flush=True)
        return 2
    stop = threading.Event()

    def request_stop(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, request_stop)
    signal.signal(signal.SIGINT, request_stop)
    with emulator:
        print(emulator.port_path, flush=True)
        while not stop.wait(0.5):
            pass
    return 0
