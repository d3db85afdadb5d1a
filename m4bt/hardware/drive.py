"""The ground drive (the thesis's ``dyn4wd_gs`` node): four XM540-W270 wheel servos at 50 Hz.

:class:`GroundDrive` brings the servos up (ping, model check, torque off, velocity mode,
Velocity Limit, Bus Watchdog, torque on), then runs a loop that, every cycle, writes the
newest command as one SYNC WRITE of Goal Velocity and reads Present Velocity and Present
Position with one SYNC READ for odometry. The rules (limits, saturation, deadband, the
300 ms command timeout, odometry) live in :mod:`m4bt.hardware.kinematics`, shared with the
simulator.

Safety first: a command older than ``command_timeout_s`` is zero (the loop also wakes at
the moment it expires); bus failures are counted, never raised into the loop; after
``max_consecutive_failures`` the drive enters FAULT, commands zero and probes the bus for
recovery; the armed Bus Watchdog stops the servos by themselves if this process dies;
:meth:`GroundDrive.stop` writes zero and turns the torque off.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import json
import logging
import math
import signal
import sys
import threading
from collections import Counter, deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import FrameType

import numpy as np

from m4bt.clock import Clock, WallClock
from m4bt.config import DriveConfig, RobotConfig
from m4bt.hardware.dynamixel import (
    BUS_WATCHDOG,
    BUS_WATCHDOG_UNIT_MS,
    GOAL_VELOCITY,
    HARDWARE_ERROR_STATUS,
    MODEL_NUMBER,
    OPERATING_MODE,
    PRESENT_VELOCITY,
    TORQUE_ENABLE,
    VELOCITY_LIMIT,
    BusError,
    BusFault,
    DynamixelBus,
    OperatingMode,
    StatusReply,
    describe_hardware_error,
)
from m4bt.hardware.kinematics import (
    MOTOR_NAMES,
    DriveLogic,
    OdometryEstimate,
    WheelOdometry,
    WheelSpeeds,
)
from m4bt.types import Twist2D

log = logging.getLogger(__name__)

_FEEDBACK_LENGTH = 8
"""Present Velocity(128, 4 bytes) and Present Position(132, 4 bytes), read in one go."""
_IDENTITY_LENGTH = OPERATING_MODE.address + 1
"""Model Number(0) through Operating Mode(11): checked when recovering from a fault."""
_STATE_LENGTH = HARDWARE_ERROR_STATUS.address - TORQUE_ENABLE.address + 1
"""Torque Enable(64) through Hardware Error Status(70)."""
_CHECK_LENGTH = BUS_WATCHDOG.address - TORQUE_ENABLE.address + 1
"""Torque Enable(64) through Bus Watchdog(98): the periodic check that the servos still drive."""
_EXPIRY_MARGIN_S = 0.001
"""The loop wakes this long after a command's expiry, so that it is strictly older than the timeout."""
_TIMING_WINDOW = 500
"""Loop periods kept for the timing figures (10 s at 50 Hz)."""


class DriveState(enum.Enum):
    """Health of the drive as its callers see it."""

    STOPPED = "stopped"
    OK = "ok"
    DEGRADED = "degraded"
    """Some recent bus cycles failed, fewer than ``max_consecutive_failures`` in a row."""
    FAULT = "fault"
    """Too many failures in a row: zero command, the bus is probed for recovery."""


@dataclass(frozen=True)
class DriveHealth:
    """A snapshot of the drive's health and loop timing (periods over the last 10 s)."""

    state: DriveState
    consecutive_failures: int
    failures: Mapping[str, int]
    """Failed cycles by kind since start: a :class:`BusFault` value, 'servo_stopped' (a servo
    found with torque off or its watchdog tripped) or 'internal' (a bug in the cycle)."""
    cycles: int
    faults_entered: int
    recoveries: int
    last_error: str
    hardware_errors: Mapping[int, int]
    """Hardware Error Status bits by servo ID, as last read (only IDs that reported one)."""
    commands_rejected: Mapping[str, int]
    odometry_dropped: Mapping[str, int]
    max_rpm: float
    """The wheel speed limit in force (motor_max_rpm or the Velocity Limit register)."""
    loop_hz: float
    period_mean_ms: float
    period_p99_ms: float
    period_jitter_ms: float
    """Standard deviation of the loop period."""
    overruns: int
    """Cycles that started more than one period late (the schedule was reset)."""


class DriveStartupError(RuntimeError):
    """The drive cannot start: a port, a missing or wrong servo, a servo in error (the ID is named)."""


@dataclass
class _Timing:
    periods_s: deque[float] = field(default_factory=lambda: deque(maxlen=_TIMING_WINDOW))
    last_start_s: float | None = None
    overruns: int = 0


class GroundDrive:
    """Skid-steer drive on four Dynamixel wheel servos; see the module docstring.

    ``clock`` stamps commands and odometry and decides the command timeout; the loop's
    scheduler paces real I/O with a :class:`WallClock`. Thread-safe: :meth:`command`,
    :meth:`health` and :meth:`odometry` may be called from any thread.
    """

    def __init__(self, config: DriveConfig, robot: RobotConfig, bus: DynamixelBus, clock: Clock) -> None:
        self._config = config
        self._bus = bus
        self._clock = clock
        self._wall = WallClock()
        self._ids = list(config.motor_ids)
        self._logic = DriveLogic(config, robot)
        self._kinematics = self._logic.kinematics
        self._odometry = WheelOdometry(config, robot)
        self._lock = threading.RLock()
        self._state = DriveState.STOPPED
        self._consecutive = 0
        self._failures: Counter[str] = Counter()
        self._cycles = 0
        self._faults_entered = 0
        self._recoveries = 0
        self._last_error = ""
        self._hardware_errors: dict[int, int] = {}
        self._limit_units = 0
        self._next_retry_s = 0.0
        self._next_state_check_s = 0.0
        self._needs_reopen = False
        self._expired_handled: float | None = None
        self._measured = WheelSpeeds(0.0, 0.0)
        self._goal_units: tuple[int, ...] = (0, 0, 0, 0)
        self._listeners: list[Callable[[OdometryEstimate], None]] = []
        self._cycle_hooks: list[Callable[[], None]] = []
        self._timing = _Timing()
        self._stop_event = threading.Event()
        self._thread: threading.Thread | None = None

    # -- public API -----------------------------------------------------------------------------
    def start(self, run_loop: bool = True) -> None:
        """Configure the servos and (unless ``run_loop`` is False) start the 50 Hz loop thread.

        Raises :class:`DriveStartupError` naming the port or the servo ID at fault; on any
        failure the torque of every wheel servo is turned back off.
        """
        if self._state is not DriveState.STOPPED:
            raise RuntimeError("the drive is already started")
        try:
            self._configure()
        except DriveStartupError:
            self._torque_off_all()
            raise
        with self._lock:
            self._state = DriveState.OK
            self._consecutive = 0
        if run_loop:
            self._stop_event.clear()
            self._thread = threading.Thread(target=self._run, name="ground-drive", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop the loop, write zero velocity, then turn every wheel servo's torque off.

        Failures are logged, not raised: every step is tried. The bus stays open (its owner
        closes it).
        """
        self._stop_event.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        with self._lock:
            self._logic.gate.clear()
            try:
                self._bus.sync_write(GOAL_VELOCITY, dict.fromkeys(self._ids, 0))
            except BusError as error:
                log.warning("zero velocity at shutdown failed: %s", error)
            self._torque_off_all()
            self._state = DriveState.STOPPED

    def command(self, twist: Twist2D, stamp_s: float | None = None) -> bool:
        """Offer a velocity command issued at ``stamp_s`` (default: now, on the drive's clock).

        Returns False (and counts it) for a non-finite, future-stamped or out-of-order command;
        values beyond the limits are clamped, not refused.
        """
        now = self._clock.now()
        accepted = self._logic.submit(twist, now if stamp_s is None else stamp_s, now)
        if not accepted:
            log.debug("command %s refused", twist)
        return accepted

    def health(self) -> DriveHealth:
        """Current health and loop timing."""
        with self._lock:
            periods = np.array(self._timing.periods_s) * 1e3
            mean = float(periods.mean()) if periods.size else math.nan
            return DriveHealth(
                state=self._state,
                consecutive_failures=self._consecutive,
                failures=dict(self._failures),
                cycles=self._cycles,
                faults_entered=self._faults_entered,
                recoveries=self._recoveries,
                last_error=self._last_error,
                hardware_errors=dict(self._hardware_errors),
                commands_rejected=dict(self._logic.gate.rejected),
                odometry_dropped=dict(self._odometry.dropped),
                max_rpm=self._logic.max_rpm,
                loop_hz=1e3 / mean if periods.size else 0.0,
                period_mean_ms=mean,
                period_p99_ms=float(np.percentile(periods, 99)) if periods.size else math.nan,
                period_jitter_ms=float(periods.std()) if periods.size else math.nan,
                overruns=self._timing.overruns,
            )

    def odometry(self) -> OdometryEstimate | None:
        """The latest wheel odometry (None before the first successful read)."""
        with self._lock:
            return self._odometry.estimate()

    def add_odometry_listener(self, listener: Callable[[OdometryEstimate], None]) -> None:
        """Call ``listener`` from the loop thread with every new odometry estimate (50 Hz)."""
        with self._lock:
            self._listeners.append(listener)

    def add_cycle_hook(self, hook: Callable[[], None]) -> None:
        """Call ``hook`` from the loop thread after every cycle (other servos on the same bus, e.g.
        :meth:`~m4bt.hardware.morphology.Morphology.poll`); its exceptions are logged, not raised."""
        with self._lock:
            self._cycle_hooks.append(hook)

    def wheels_moving(self) -> bool:
        """True while a wheel is commanded or measured above the RPM deadband."""
        with self._lock:
            deadband = self._config.rpm_deadband
            commanded = any(units != 0 for units in self._goal_units)
            return commanded or self._measured.max_abs_rpm() >= deadband

    def goal_units(self) -> tuple[int, ...]:
        """Goal Velocity values last written to the servos (motor_ids order)."""
        with self._lock:
            return self._goal_units

    def run_cycle(self) -> None:
        """One loop iteration: write the command, read the encoders, account for failures.

        The loop thread calls this at ``loop_rate_hz``; a caller that started the drive with
        ``run_loop=False`` may call it itself (deterministic tests with a manual clock).
        """
        with self._lock:
            now = self._clock.now()
            self._cycles += 1
            if self._state is DriveState.FAULT:
                self._fault_cycle(now)
                return
            units = self._kinematics.to_velocity_units(self._logic.wheel_speeds(now), self._limit_units)
            try:
                self._bus.sync_write(GOAL_VELOCITY, dict(zip(self._ids, units, strict=True)))
                self._goal_units = units
                replies = self._bus.sync_read(PRESENT_VELOCITY.address, _FEEDBACK_LENGTH, self._ids)
            except BusError as error:
                self._failed(error.fault.value, str(error), now)
                return
            self._integrate(replies, now)
            alerts = [dxl_id for dxl_id in self._ids if replies[dxl_id].alert]
            if alerts:
                self._read_hardware_errors(alerts)
                details = ", ".join(
                    f"{self._name(i)}: {describe_hardware_error(self._hardware_errors.get(i, 0))}"
                    for i in alerts
                )
                self._failed(BusFault.HARDWARE_ALERT.value, f"hardware error on {details}", now)
                return
            if now >= self._next_state_check_s and not self._servos_driving(now):
                return
            self._consecutive = 0
            self._hardware_errors.clear()
            self._state = DriveState.OK

    def _servos_driving(self, now: float) -> bool:
        """Every ``state_check_period_s``: are all servos still torqued with the watchdog armed?

        A servo can stop behind the drive's back: its watchdog trips when this process stalls
        longer than ``bus_watchdog_ms`` (goal writes are then refused silently), or a brown-out
        resets it to torque off. Either sends the drive to FAULT, whose recovery re-arms it.
        """
        self._next_state_check_s = now + self._config.state_check_period_s
        try:
            states = self._bus.sync_read(TORQUE_ENABLE.address, _CHECK_LENGTH, self._ids)
        except BusError as error:
            self._failed(error.fault.value, str(error), now)
            return False
        armed = self._config.bus_watchdog_ms // BUS_WATCHDOG_UNIT_MS
        stopped = []
        for dxl_id in self._ids:
            torque = states[dxl_id].unsigned(0, TORQUE_ENABLE.size)
            watchdog = states[dxl_id].signed8(_CHECK_LENGTH - 1)
            if torque != 1 or watchdog != armed:
                stopped.append(f"{self._name(dxl_id)} (torque {torque}, bus watchdog {watchdog})")
        if not stopped:
            return True
        self._failures["servo_stopped"] += 1
        self._last_error = "servo stopped by itself: " + ", ".join(stopped)
        self._consecutive = max(self._consecutive, self._config.max_consecutive_failures)
        self._enter_fault(now)
        return False

    # -- start-up ------------------------------------------------------------------------------
    def _configure(self) -> None:
        config, bus = self._config, self._bus
        attempts = config.startup_attempts
        try:
            bus.open()
        except BusError as error:
            raise DriveStartupError(
                f"cannot open {config.port} at {config.baud_rate} baud: {error}"
            ) from error
        for dxl_id in self._ids:
            try:
                model = bus.ping(dxl_id, attempts)
            except BusError as error:
                raise DriveStartupError(
                    f"{self._name(dxl_id)} does not answer on {config.port} "
                    f"at {config.baud_rate} baud ({error})"
                ) from error
            if model != config.model_number:
                raise DriveStartupError(
                    f"{self._name(dxl_id)} is model {model}, expected {config.model_number} (XM540-W270)"
                )
        watchdog_units = config.bus_watchdog_ms // BUS_WATCHDOG_UNIT_MS
        limits = []
        for dxl_id in self._ids:
            try:
                bus.write(dxl_id, TORQUE_ENABLE, 0, attempts)
                hardware_error = bus.read(dxl_id, HARDWARE_ERROR_STATUS, attempts)
                if hardware_error:
                    raise DriveStartupError(
                        f"{self._name(dxl_id)} reports hardware error "
                        f"{describe_hardware_error(hardware_error)}: remove the cause, then reboot it"
                    )
                if bus.read(dxl_id, OPERATING_MODE, attempts) != OperatingMode.VELOCITY:
                    bus.write(dxl_id, OPERATING_MODE, OperatingMode.VELOCITY, attempts)
                limits.append(bus.read(dxl_id, VELOCITY_LIMIT, attempts))
                bus.write(dxl_id, GOAL_VELOCITY, 0, attempts)
                bus.write(dxl_id, BUS_WATCHDOG, 0, attempts)
                bus.write(dxl_id, BUS_WATCHDOG, watchdog_units, attempts)
            except BusError as error:
                raise DriveStartupError(f"configuring {self._name(dxl_id)} failed: {error}") from error
        if min(limits) <= 0:
            raise DriveStartupError(
                f"Velocity Limit is 0 on {self._name(self._ids[limits.index(min(limits))])}"
            )
        self._limit_units = min(limits)
        self._logic.set_max_rpm(self._kinematics.rpm_limit_of_register(self._limit_units))
        for dxl_id in self._ids:
            try:
                bus.write(dxl_id, TORQUE_ENABLE, 1, attempts)
                armed = bus.read(dxl_id, BUS_WATCHDOG, attempts)
            except BusError as error:
                raise DriveStartupError(f"torque on {self._name(dxl_id)} failed: {error}") from error
            if armed != watchdog_units:
                raise DriveStartupError(
                    f"Bus Watchdog of {self._name(dxl_id)} reads {armed}, not {watchdog_units}"
                )
        log.info(
            "drive up on %s: servos %s, %.1f rev/min limit, watchdog %d ms",
            config.port,
            self._ids,
            self._logic.max_rpm,
            config.bus_watchdog_ms,
        )

    def _torque_off_all(self) -> None:
        if not self._bus.is_open:
            return
        for dxl_id in self._ids:
            try:
                self._bus.write(dxl_id, TORQUE_ENABLE, 0, self._config.startup_attempts)
            except BusError as error:
                log.warning("torque off of %s failed: %s", self._name(dxl_id), error)

    # -- the loop --------------------------------------------------------------------------------
    def _run(self) -> None:
        period_s = 1.0 / self._config.loop_rate_hz
        next_s = self._wall.now()
        while not self._stop_event.is_set():
            self._time_cycle(self._wall.now())
            try:
                self.run_cycle()
            except Exception:  # a bug must not leave the wheels turning: zero, count, go on
                log.exception("drive cycle failed")
                with self._lock:
                    self._failed(
                        "internal", "internal error in the drive cycle (see the log)", self._clock.now()
                    )
            for hook in self._cycle_hooks:
                try:
                    hook()
                except Exception:
                    log.exception("drive cycle hook failed")
            next_s += period_s
            if self._wall.now() > next_s + period_s:
                self._timing.overruns += 1
                next_s = self._wall.now()
            if self._sleep_until(next_s):
                return

    def _time_cycle(self, start_s: float) -> None:
        with self._lock:
            if self._timing.last_start_s is not None:
                self._timing.periods_s.append(start_s - self._timing.last_start_s)
            self._timing.last_start_s = start_s

    def _sleep_until(self, wake_s: float) -> bool:
        """Sleep until ``wake_s`` on the wall clock, waking early to zero an expiring command.

        Returns True when asked to stop.
        """
        while True:
            remaining = wake_s - self._wall.now()
            if remaining <= 0:
                return self._stop_event.is_set()
            expiry = self._logic.gate.expiry_s()
            if expiry is not None and expiry != self._expired_handled:
                until_expiry = expiry + _EXPIRY_MARGIN_S - self._clock.now()
                if until_expiry < remaining:
                    if self._stop_event.wait(max(0.0, until_expiry)):
                        return True
                    self._zero_expired(expiry)
                    continue
            if self._stop_event.wait(remaining):
                return True

    def _zero_expired(self, expiry: float) -> None:
        """The held command just timed out: write zero now instead of at the next cycle."""
        with self._lock:
            self._expired_handled = expiry
            if self._state is DriveState.FAULT or self._logic.gate.active(self._clock.now()) is not None:
                return
            try:
                self._bus.sync_write(GOAL_VELOCITY, dict.fromkeys(self._ids, 0))
                self._goal_units = (0, 0, 0, 0)
            except BusError as error:
                log.debug("zero on expiry failed: %s", error)

    def _integrate(self, replies: Mapping[int, StatusReply], now: float) -> None:
        velocities = [replies[i].int32(0) for i in self._ids]
        positions = [replies[i].int32(4) for i in self._ids]
        self._measured = self._kinematics.from_velocity_units(velocities)
        estimate = self._odometry.update(positions, velocities, now)
        if estimate is None:
            return
        for listener in self._listeners:
            try:
                listener(estimate)
            except Exception:
                log.exception("odometry listener failed")

    def _read_hardware_errors(self, ids: list[int]) -> None:
        for dxl_id in ids:
            if dxl_id in self._hardware_errors:
                continue
            try:
                self._hardware_errors[dxl_id] = self._bus.read(dxl_id, HARDWARE_ERROR_STATUS)
            except BusError as error:
                log.debug("reading the hardware error of %s failed: %s", self._name(dxl_id), error)

    def _failed(self, kind: str, message: str, now: float) -> None:
        """Count a failed cycle of ``kind`` (a :class:`BusFault` value, or 'internal' for a bug)."""
        self._consecutive += 1
        self._failures[kind] += 1
        self._last_error = message
        if kind == BusFault.PORT.value:
            self._needs_reopen = True
        if self._state is DriveState.FAULT:
            return
        if self._consecutive >= self._config.max_consecutive_failures:
            self._enter_fault(now)
        else:
            self._state = DriveState.DEGRADED
            log.debug("bus cycle failed (%d in a row): %s", self._consecutive, message)

    def _enter_fault(self, now: float) -> None:
        self._state = DriveState.FAULT
        self._faults_entered += 1
        self._logic.gate.clear()
        self._next_retry_s = now + self._config.fault_retry_period_s
        log.warning("drive FAULT after %d failed cycles: %s", self._consecutive, self._last_error)
        self._write_zero_best_effort()

    def _write_zero_best_effort(self) -> None:
        try:
            self._bus.sync_write(GOAL_VELOCITY, dict.fromkeys(self._ids, 0))
            self._goal_units = (0, 0, 0, 0)
        except BusError as error:
            self._needs_reopen = self._needs_reopen or error.fault is BusFault.PORT

    def _fault_cycle(self, now: float) -> None:
        """In FAULT: keep commanding zero (it also feeds the watchdog) and probe for recovery."""
        self._write_zero_best_effort()
        if now < self._next_retry_s:
            return
        self._next_retry_s = now + self._config.fault_retry_period_s
        try:
            self._recover()
        except BusError as error:
            self._last_error = f"recovery: {error}"
            if error.fault is BusFault.PORT:
                self._needs_reopen = True
            return

    def _recover(self) -> None:
        if self._needs_reopen:
            self._bus.reopen()
            self._needs_reopen = False
        identities = self._bus.sync_read(MODEL_NUMBER.address, _IDENTITY_LENGTH, self._ids)
        for dxl_id in self._ids:
            model = identities[dxl_id].unsigned(MODEL_NUMBER.address, MODEL_NUMBER.size)
            mode = identities[dxl_id].unsigned(OPERATING_MODE.address, 1)
            if model != self._config.model_number or mode != OperatingMode.VELOCITY:
                self._last_error = f"recovery: {self._name(dxl_id)} is model {model} in operating mode {mode}"
                return
        states = self._bus.sync_read(TORQUE_ENABLE.address, _STATE_LENGTH, self._ids)
        errors = {i: states[i].unsigned(_STATE_LENGTH - 1, 1) for i in self._ids}
        self._hardware_errors = {i: bits for i, bits in errors.items() if bits}
        if self._hardware_errors:
            self._last_error = "recovery: " + ", ".join(
                f"{self._name(i)} reports hardware error {describe_hardware_error(bits)}: reboot it"
                for i, bits in self._hardware_errors.items()
            )
            return
        zeros = dict.fromkeys(self._ids, 0)
        self._bus.sync_write(BUS_WATCHDOG, zeros)  # clears a tripped watchdog (-1)
        self._bus.sync_write(GOAL_VELOCITY, zeros)
        self._bus.sync_write(
            BUS_WATCHDOG, dict.fromkeys(self._ids, self._config.bus_watchdog_ms // BUS_WATCHDOG_UNIT_MS)
        )
        self._bus.sync_write(TORQUE_ENABLE, dict.fromkeys(self._ids, 1))
        states = self._bus.sync_read(TORQUE_ENABLE.address, 1, self._ids)
        if not all(states[i].unsigned(0, 1) == 1 for i in self._ids):
            self._last_error = "recovery: torque did not come on"
            return
        self._goal_units = (0, 0, 0, 0)
        self._logic.gate.clear()
        self._state = DriveState.OK
        self._consecutive = 0
        self._recoveries += 1
        log.warning("drive recovered from FAULT")

    def _name(self, dxl_id: int) -> str:
        index = self._ids.index(dxl_id)
        return f"wheel servo {dxl_id} ({MOTOR_NAMES[index]})"


def _parse_command(line: str) -> Twist2D | None:
    """``'v w'`` -> Twist2D; None for a blank or comment line; ValueError for anything else."""
    text = line.split("#", 1)[0].strip()
    if not text:
        return None
    parts = text.split()
    if len(parts) != 2:
        raise ValueError(f"expected 'v w' (m/s rad/s), found {text!r}")
    v, w = float(parts[0]), float(parts[1])
    if not (math.isfinite(v) and math.isfinite(w)):
        raise ValueError(f"non-finite command {text!r}")
    return Twist2D(v, w)


def _status_line(drive: GroundDrive) -> str:
    health = drive.health()
    odometry = drive.odometry()
    status: dict[str, object] = {
        "state": health.state.value,
        "failures": health.failures,
        "faults_entered": health.faults_entered,
        "loop_hz": round(health.loop_hz, 2),
        "period_p99_ms": round(health.period_p99_ms, 2),
        "last_error": health.last_error,
    }
    if odometry is not None:
        status.update(
            x_m=round(odometry.pose.x, 4),
            y_m=round(odometry.pose.y, 4),
            yaw_rad=round(odometry.pose.yaw, 4),
            v_mps=round(odometry.twist.v_mps, 4),
            w_rad_s=round(odometry.twist.w_rad_s, 4),
        )
    return json.dumps(status)


def cli_main(argv: list[str]) -> int:
    """``m4bt drive``: run the ground drive alone, reading ``v w`` commands from stdin."""
    defaults = DriveConfig()
    parser = argparse.ArgumentParser(
        prog="m4bt drive",
        description="Run the Dynamixel ground drive alone. Reads one 'v w' command per line from stdin "
        "(m/s, rad/s); prints a JSON status line every --status-period seconds. Stops (zero, torque off) "
        "on end of input, SIGINT or SIGTERM.",
    )
    parser.add_argument("--port", default=defaults.port, help="serial device (default: %(default)s)")
    parser.add_argument(
        "--baud", type=int, default=defaults.baud_rate, help="baud rate (default: %(default)s)"
    )
    parser.add_argument("--status-period", type=float, default=1.0, help="seconds between status lines (> 0)")
    args = parser.parse_args(argv)
    if not (math.isfinite(args.status_period) and args.status_period > 0):
        parser.error(f"--status-period must be a positive number of seconds, found {args.status_period}")
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    config = dataclasses.replace(defaults, port=args.port, baud_rate=args.baud)
    bus = DynamixelBus.from_config(config)
    drive = GroundDrive(config, RobotConfig(), bus, WallClock())
    stop = threading.Event()

    def request_stop(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, request_stop)
    signal.signal(signal.SIGINT, request_stop)
    try:
        drive.start()
    except DriveStartupError as error:
        print(f"m4bt drive: error: {error}", file=sys.stderr, flush=True)
        bus.close()
        return 1

    def read_commands() -> None:
        for number, line in enumerate(sys.stdin, start=1):
            try:
                twist = _parse_command(line)
            except ValueError as error:
                print(f"m4bt drive: stdin line {number} ignored: {error}", file=sys.stderr, flush=True)
                continue
            if twist is not None:
                drive.command(twist)
        stop.set()

    threading.Thread(target=read_commands, name="drive-stdin", daemon=True).start()
    print(
        json.dumps({"event": "started", "port": config.port, "max_rpm": drive.health().max_rpm}), flush=True
    )
    try:
        while not stop.wait(args.status_period):
            print(_status_line(drive), flush=True)
    finally:
        drive.stop()
        bus.close()
    print(json.dumps({"event": "stopped"}), flush=True)
    return 0
