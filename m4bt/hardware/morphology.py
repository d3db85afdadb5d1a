"""The transform joints: servos that fold M4's wheels into propeller shrouds and back.

:class:`Morphology` puts the joint servos in Position Control Mode with a Profile Velocity,
and :meth:`Morphology.transform` moves them to the goal angles of a :class:`~m4bt.types.Mode`
in a worker thread. Asked while the wheels turn, a transform waits ``wheel_settle_s`` for them
to come to rest (wheels just stopped), then starts or is refused. The returned future resolves
to True once every joint is within ``position_tolerance_deg`` of its goal and no longer Moving,
or fails with a :class:`TransformError` whose ``reason`` is TRANSFORM_TIMEOUT (not there in
time), TRANSFORM_REFUSED (wheels still moving, a transform already running) or CANCELED.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable, Mapping
from concurrent.futures import Future
from dataclasses import dataclass

from m4bt.clock import Clock
from m4bt.config import MorphologyConfig
from m4bt.hardware.dynamixel import (
    GOAL_POSITION,
    MOVING,
    OPERATING_MODE,
    PRESENT_POSITION,
    PROFILE_VELOCITY,
    TORQUE_ENABLE,
    BusError,
    DynamixelBus,
    OperatingMode,
    StatusReply,
)
from m4bt.types import Mode, ReasonCode

log = logging.getLogger(__name__)

_STATUS_LENGTH = PRESENT_POSITION.address + PRESENT_POSITION.size - MOVING.address
"""Moving(122) through Present Position(132..135), read in one SYNC READ."""


class TransformError(RuntimeError):
    """A transform that did not complete; ``reason`` is the code that reaches the mission result."""

    def __init__(self, reason: ReasonCode, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class MorphologyStartupError(RuntimeError):
    """A joint servo is missing, of the wrong model or cannot be configured (the ID is named)."""


@dataclass
class _Job:
    """One transform in progress: its future, goal positions (pulses) and deadline (clock s)."""

    future: Future[bool]
    to_mode: Mode
    goals: dict[int, int]
    deadline_s: float
    settle_deadline_s: float
    """Until then the job waits for the wheels to rest; after it, still turning: refused."""
    written: bool = False
    last_error: str = ""


class Morphology:
    """The appendage joints on a Dynamixel bus (shared with the drive; the bus serialises access).

    ``wheels_moving`` tells whether the wheels turn (``GroundDrive.wheels_moving``): a
    transform is refused while they do. ``clock`` decides the transform timeout.

    A transform advances by :meth:`poll`, one bus read (and the goal write) at a time, at
    most every ``poll_period_s``. By default a worker thread of its own calls it; with
    ``external_loop`` the owner calls :meth:`poll` from its loop (the drive's 50 Hz cycle,
    :meth:`~m4bt.hardware.drive.GroundDrive.add_cycle_hook`), which then also refreshes the
    joint angles between transforms.
    """

    def __init__(
        self,
        config: MorphologyConfig,
        bus: DynamixelBus,
        clock: Clock,
        wheels_moving: Callable[[], bool],
        external_loop: bool = False,
    ) -> None:
        self._config = config
        self._bus = bus
        self._clock = clock
        self._wheels_moving = wheels_moving
        self._external_loop = external_loop
        self._ids = list(config.joint_ids)
        self._lock = threading.RLock()
        self._mode: Mode | None = None
        self._job: _Job | None = None
        self._positions: dict[int, int] | None = None
        self._next_poll_s = -math.inf
        self._cancel = threading.Event()
        self._worker: threading.Thread | None = None

    def start(self) -> None:
        """Check and configure every joint servo: torque off, position mode, profile velocity, torque on."""
        try:
            self._bus.open()
        except BusError as error:
            raise MorphologyStartupError(f"cannot open the bus: {error}") from error
        profile_units = round(self._config.profile_velocity_rpm / self._config.joint_velocity_unit_rpm)
        bus, attempts = self._bus, self._config.startup_attempts
        for dxl_id in self._ids:
            try:
                model = bus.ping(dxl_id, attempts)
            except BusError as error:
                raise MorphologyStartupError(f"joint servo {dxl_id} does not answer ({error})") from error
            if model != self._config.joint_model_number:
                raise MorphologyStartupError(
                    f"joint servo {dxl_id} is model {model}, expected {self._config.joint_model_number}"
                )
            try:
                bus.write(dxl_id, TORQUE_ENABLE, 0, attempts)
                if bus.read(dxl_id, OPERATING_MODE, attempts) != OperatingMode.POSITION:
                    bus.write(dxl_id, OPERATING_MODE, OperatingMode.POSITION, attempts)
                bus.write(dxl_id, PROFILE_VELOCITY, profile_units, attempts)
                bus.write(dxl_id, TORQUE_ENABLE, 1, attempts)
            except BusError as error:
                raise MorphologyStartupError(f"configuring joint servo {dxl_id} failed: {error}") from error
        try:
            replies = self._bus.sync_read(MOVING.address, _STATUS_LENGTH, self._ids)
        except BusError as error:
            raise MorphologyStartupError(f"reading the joints failed: {error}") from error
        positions = self._read_positions(replies)
        with self._lock:
            self._positions = positions
            self._mode = next(
                (mode for mode in Mode if self._arrived(positions, self._goals(mode))),
                None,
            )
        log.info("joints %s up, mode %s", self._ids, self._mode)

    def stop(self, torque_off: bool = True) -> None:
        """Cancel a transform in progress and (by default) turn the joints' torque off."""
        self.cancel()
        if torque_off:
            for dxl_id in self._ids:
                try:
                    self._bus.write(dxl_id, TORQUE_ENABLE, 0, self._config.startup_attempts)
                except BusError as error:
                    log.warning("torque off of joint servo %d failed: %s", dxl_id, error)

    def mode(self) -> Mode | None:
        """The mode the joints last reached (None when unknown or between modes)."""
        with self._lock:
            return self._mode

    def angles_deg(self) -> dict[int, float] | None:
        """Each joint's Present Position as last read, degrees in [0, 360) by ID (None before start)."""
        with self._lock:
            if self._positions is None:
                return None
            return {i: self._degrees(pulses) for i, pulses in self._positions.items()}

    @property
    def busy(self) -> bool:
        """True while a transform is in progress (waiting for the wheels to rest, or moving the joints)."""
        with self._lock:
            return self._job is not None

    @property
    def joints_moving(self) -> bool:
        """True once a transform has sent the joints their goals, until it ends."""
        with self._lock:
            return self._job is not None and self._job.written

    def transform(self, to_mode: Mode) -> Future[bool]:
        """Start moving the joints to ``to_mode``; never blocks. See the module docstring for the outcome."""
        future: Future[bool] = Future()
        future.set_running_or_notify_cancel()
        with self._lock:
            if self._job is not None:
                future.set_exception(
                    TransformError(ReasonCode.TRANSFORM_REFUSED, "a transform is in progress")
                )
                return future
            now_s = self._clock.now()
            self._job = _Job(
                future,
                to_mode,
                self._goals(to_mode),
                now_s + self._config.transform_timeout_s,
                now_s + self._config.wheel_settle_s,
            )
            self._mode = None
            self._next_poll_s = -math.inf
            self._cancel.clear()
        if not self._external_loop:
            self._worker = threading.Thread(target=self._run, name=f"transform-{to_mode.value}", daemon=True)
            self._worker.start()
        return future

    def cancel(self) -> None:
        """Stop a transform in progress; its future fails with CANCELED (joints hold their goals)."""
        self._cancel.set()
        worker = self._worker
        if worker is not None and worker is not threading.current_thread():
            worker.join(timeout=2.0)
        with self._lock:
            job, self._job = self._job, None
        if job is not None and not job.future.done():
            job.future.set_exception(TransformError(ReasonCode.CANCELED, "transform canceled"))

    def _run(self) -> None:
        while self.busy:
            self.poll()
            if self._cancel.wait(self._config.poll_period_s):
                return

    def poll(self) -> None:
        """One step: write the goals of a new transform, read the joints, settle the transform's outcome.

        Does nothing when called sooner than ``poll_period_s`` after the last read. Bus errors
        are kept for the timeout's message, never raised.
        """
        with self._lock:
            now = self._clock.now()
            if now < self._next_poll_s:
                return
            self._next_poll_s = now + self._config.poll_period_s
            job = self._job
            if job is not None and not job.written and self._wheels_moving():
                if now < job.settle_deadline_s:
                    return
                self._job = None
                job.future.set_exception(
                    TransformError(
                        ReasonCode.TRANSFORM_REFUSED, "the wheels are moving: stop before transforming"
                    )
                )
                return
            moving = True
            try:
                if job is not None and not job.written:
                    self._bus.sync_write(GOAL_POSITION, job.goals)
                    job.written = True
                replies = self._bus.sync_read(MOVING.address, _STATUS_LENGTH, self._ids)
                self._positions = self._read_positions(replies)
                moving = any(replies[i].unsigned(0, MOVING.size) for i in self._ids)
            except BusError as error:
                if job is None:
                    log.debug("reading the joints failed: %s", error)
                    return
                job.last_error = f" (last bus error: {error})"
            if job is None:
                return
            positions = self._positions or dict.fromkeys(self._ids, 0)
            if job.written and not moving and self._arrived(positions, job.goals):
                self._mode, self._job = job.to_mode, None
                job.future.set_result(True)
            elif self._clock.now() >= job.deadline_s:
                far = ", ".join(
                    f"{i}: {self._degrees(positions[i]):.1f} deg (goal {self._degrees(job.goals[i]):.1f})"
                    for i in self._ids
                    if not self._within(positions[i], job.goals[i])
                )
                self._job = None
                job.future.set_exception(
                    TransformError(
                        ReasonCode.TRANSFORM_TIMEOUT,
                        f"joints not in {job.to_mode.value} position after "
                        f"{self._config.transform_timeout_s} s: {far or 'still moving'}{job.last_error}",
                    )
                )

    def _goals(self, mode: Mode) -> dict[int, int]:
        angles = self._config.ground_angles_deg if mode is Mode.GROUND else self._config.aerial_angles_deg
        pulses = self._config.joint_pulses_per_rev
        return {i: min(round(a / 360.0 * pulses), pulses - 1) for i, a in zip(self._ids, angles, strict=True)}

    def _read_positions(self, replies: Mapping[int, StatusReply]) -> dict[int, int]:
        offset = PRESENT_POSITION.address - MOVING.address
        return {i: replies[i].int32(offset) for i in self._ids}

    def _within(self, position: int, goal: int) -> bool:
        tolerance = self._config.position_tolerance_deg / 360.0 * self._config.joint_pulses_per_rev
        return abs(position - goal) <= tolerance

    def _arrived(self, positions: Mapping[int, int], goals: Mapping[int, int]) -> bool:
        return all(self._within(positions[i], goals[i]) for i in self._ids)

    def _degrees(self, pulses: int) -> float:
        return pulses * 360.0 / self._config.joint_pulses_per_rev
