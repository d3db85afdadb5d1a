"""The ground drive through the real dynamixel-sdk against the Protocol 2.0 emulator."""

import dataclasses
import itertools
import math
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from m4bt.clock import ManualClock, WallClock
from m4bt.config import DriveConfig, RobotConfig
from m4bt.hardware.drive import DriveStartupError, DriveState, GroundDrive
from m4bt.hardware.dynamixel import DynamixelBus
from m4bt.hardware.emulator import DynamixelEmulator, FaultKind
from m4bt.hardware.kinematics import OdometryEstimate
from m4bt.types import Twist2D

WHEELS = (9, 10, 11, 12)
RPM_PER_MPS = 60.0 / (2 * math.pi * 0.076)


def expected_units(v: float, w: float) -> dict[int, int]:
    """Goal Velocity per ID from the thesis formulae, written out independently of the code."""
    left = round((v - w * 0.47 / 2) * RPM_PER_MPS / 0.229)
    right = round((v + w * 0.47 / 2) * RPM_PER_MPS / 0.229)
    return {9: -left, 10: right, 11: -left, 12: right}


def goals(emulator: DynamixelEmulator) -> dict[int, int]:
    return {i: emulator.servo(i).value("goal_velocity") for i in WHEELS}


def driven(emulator: DynamixelEmulator) -> dict[int, int]:
    """What each servo actually drives at (0 with torque off or its watchdog tripped)."""
    return {i: emulator.servo(i).commanded_velocity_units() for i in WHEELS}


def wait_for(condition: Callable[[], bool], timeout_s: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.01)
    return condition()


@pytest.fixture
def link(tmp_path: Path) -> str:
    return str(tmp_path / "dxl")


@pytest.fixture
def drive_config(link: str) -> DriveConfig:
    return dataclasses.replace(DriveConfig(), port=link)


@pytest.fixture
def emulator(link: str) -> Iterator[DynamixelEmulator]:
    with DynamixelEmulator(WHEELS, link_path=link) as running:
        yield running


def make_drive(config: DriveConfig, clock: WallClock | ManualClock) -> tuple[GroundDrive, DynamixelBus]:
    bus = DynamixelBus.from_config(config)
    return GroundDrive(config, RobotConfig(), bus, clock), bus


@pytest.fixture
def manual_drive(
    emulator: DynamixelEmulator, drive_config: DriveConfig
) -> Iterator[tuple[GroundDrive, ManualClock]]:
    clock = ManualClock()
    drive, bus = make_drive(drive_config, clock)
    drive.start(run_loop=False)
    yield drive, clock
    drive.stop()
    bus.close()


@pytest.fixture
def running_drive(emulator: DynamixelEmulator, drive_config: DriveConfig) -> Iterator[GroundDrive]:
    drive, bus = make_drive(drive_config, WallClock())
    drive.start()
    yield drive
    drive.stop()
    bus.close()


@pytest.mark.parametrize(("v", "w"), [(0.1, 0.2), (-0.15, 0.0), (0.0, -0.4)])
def test_goal_velocity_reaches_the_right_ids(
    manual_drive: tuple[GroundDrive, ManualClock], emulator: DynamixelEmulator, v: float, w: float
) -> None:
    drive, _ = manual_drive
    assert drive.command(Twist2D(v, w))
    drive.run_cycle()
    assert goals(emulator) == expected_units(v, w)
    assert driven(emulator) == expected_units(v, w)


def test_command_older_than_300_ms_stops_the_wheels(
    manual_drive: tuple[GroundDrive, ManualClock], emulator: DynamixelEmulator
) -> None:
    drive, clock = manual_drive
    drive.command(Twist2D(0.2, 0.0))
    clock.advance(0.29)
    drive.run_cycle()
    assert goals(emulator) == expected_units(0.2, 0.0)
    clock.advance(0.011)
    drive.run_cycle()
    assert goals(emulator) == dict.fromkeys(WHEELS, 0)
    assert drive.goal_units() == (0, 0, 0, 0)


def test_saturation_keeps_curvature_at_the_velocity_limit_register(
    emulator: DynamixelEmulator, drive_config: DriveConfig
) -> None:
    for dxl_id in WHEELS:  # a lower Velocity Limit than the factory 128 (EEPROM, torque off)
        emulator.servo(dxl_id).write(44, (100).to_bytes(4, "little"), time.monotonic())
    clock = ManualClock()
    drive, bus = make_drive(drive_config, clock)
    drive.start(run_loop=False)
    try:
        assert drive.health().max_rpm == pytest.approx(100 * 0.229)
        drive.command(Twist2D(1.0, 1.0))  # wheels want 96 and 155 rev/min
        drive.run_cycle()
        sent = goals(emulator)
        assert sent[10] == sent[12] == 100
        assert sent[9] == sent[11] == -round(100 * (1.0 - 0.235) / (1.0 + 0.235))
        left, right = -sent[9], sent[10]
        curvature = (right - left) / 0.47 / ((right + left) / 2)
        assert curvature == pytest.approx(1.0, abs=0.02)  # per-wheel clipping would give 100/100: 0.0
    finally:
        drive.stop()
        bus.close()


def test_start_up_arms_the_watchdog_in_velocity_mode(
    running_drive: GroundDrive, emulator: DynamixelEmulator
) -> None:
    for dxl_id in WHEELS:
        servo = emulator.servo(dxl_id)
        assert servo.value("bus_watchdog") == 5  # 100 ms in 20 ms units
        assert servo.value("operating_mode") == 1  # was the factory position mode
        assert servo.torque_enabled
    assert running_drive.health().state is DriveState.OK


def test_shutdown_writes_zero_then_turns_the_torque_off(
    emulator: DynamixelEmulator, drive_config: DriveConfig
) -> None:
    drive, bus = make_drive(drive_config, WallClock())
    drive.start()
    drive.command(Twist2D(0.2, 0.0))
    assert wait_for(lambda: goals(emulator) == expected_units(0.2, 0.0))
    drive.stop()
    bus.close()
    assert goals(emulator) == dict.fromkeys(WHEELS, 0)
    assert not any(emulator.servo(i).torque_enabled for i in WHEELS)
    assert drive.health().state is DriveState.STOPPED


@pytest.mark.parametrize(
    ("servo_ids", "models", "message"),
    [
        ((9, 10, 12), None, r"wheel servo 11 \(back-left\) does not answer"),
        (WHEELS, {12: 1020}, r"wheel servo 12 \(back-right\) is model 1020, expected 1120"),
    ],
)
def test_missing_or_wrong_servo_is_a_start_up_error_naming_the_id(
    link: str, drive_config: DriveConfig, servo_ids: tuple[int, ...], models: dict | None, message: str
) -> None:
    with DynamixelEmulator(servo_ids, models=models, link_path=link) as emulator:
        drive, bus = make_drive(drive_config, WallClock())
        with pytest.raises(DriveStartupError, match=message):
            drive.start()
        bus.close()
        assert not any(emulator.servo(i).torque_enabled for i in servo_ids)


def test_servo_in_hardware_error_is_a_start_up_error(
    emulator: DynamixelEmulator, drive_config: DriveConfig
) -> None:
    emulator.inject(FaultKind.HARDWARE_ERROR, ids=[10])
    drive, bus = make_drive(drive_config, WallClock())
    with pytest.raises(
        DriveStartupError, match=r"wheel servo 10 \(front-right\) reports hardware error 0x20"
    ):
        drive.start()
    bus.close()


def test_unopenable_port_is_a_start_up_error(tmp_path: Path) -> None:
    config = dataclasses.replace(DriveConfig(), port=str(tmp_path / "absent"))
    drive, _ = make_drive(config, WallClock())
    with pytest.raises(DriveStartupError, match="cannot open"):
        drive.start()


def test_bad_commands_are_refused_and_counted(manual_drive: tuple[GroundDrive, ManualClock]) -> None:
    drive, clock = manual_drive
    assert not drive.command(Twist2D(math.nan, 0.0))
    assert not drive.command(Twist2D(0.1, 0.0), stamp_s=clock.now() + 1.0)
    assert drive.health().commands_rejected == {"non_finite": 1, "future_stamp": 1}
    drive.run_cycle()
    assert drive.goal_units() == (0, 0, 0, 0)


FAULTS = [
    (FaultKind.NO_REPLY, "timeout"),
    (FaultKind.CORRUPT_CRC, "corrupt"),
    (FaultKind.DELAYED_REPLY, "timeout"),
    (FaultKind.HARDWARE_ERROR, "hardware_alert"),
    (FaultKind.DISCONNECT, "port"),
]


@pytest.mark.parametrize(("kind", "counted_as"), FAULTS)
def test_fault_zeroes_the_wheels_keeps_the_loop_alive_and_recovers(
    running_drive: GroundDrive, emulator: DynamixelEmulator, kind: FaultKind, counted_as: str
) -> None:
    drive = running_drive
    drive.command(Twist2D(0.2, 0.0))
    assert wait_for(lambda: driven(emulator) == expected_units(0.2, 0.0))
    emulator.inject(kind)
    assert wait_for(lambda: drive.health().state is DriveState.FAULT)
    cycles = drive.health().cycles
    time.sleep(0.3)
    health = drive.health()
    assert health.cycles > cycles + 5  # the loop goes on in FAULT
    assert health.failures.get(counted_as, 0) >= 1
    assert driven(emulator) == dict.fromkeys(WHEELS, 0)  # zero written, watchdog tripped or torque off
    drive.command(Twist2D(0.2, 0.0))  # ignored while in FAULT
    time.sleep(0.05)
    assert driven(emulator) == dict.fromkeys(WHEELS, 0)
    emulator.clear_faults()
    assert wait_for(lambda: drive.health().state is DriveState.OK, timeout_s=3.0)
    assert drive.health().recoveries == 1
    drive.command(Twist2D(0.2, 0.0))
    assert wait_for(lambda: driven(emulator) == expected_units(0.2, 0.0))


def test_failures_degrade_then_fault_after_the_configured_count(
    manual_drive: tuple[GroundDrive, ManualClock], emulator: DynamixelEmulator
) -> None:
    drive, clock = manual_drive
    emulator.inject(FaultKind.NO_REPLY, ids=[11])
    for _ in range(4):
        clock.advance(0.02)
        drive.run_cycle()
    assert drive.health().state is DriveState.DEGRADED
    assert drive.health().consecutive_failures == 4
    emulator.clear_faults()
    clock.advance(0.02)
    drive.run_cycle()
    assert drive.health().state is DriveState.OK and drive.health().consecutive_failures == 0
    emulator.inject(FaultKind.NO_REPLY, ids=[11])
    for _ in range(5):
        clock.advance(0.02)
        drive.run_cycle()
    health = drive.health()
    assert health.state is DriveState.FAULT and health.faults_entered == 1
    assert "servo 11" in health.last_error


@pytest.mark.parametrize("cause", ["stall", "brown-out"])
def test_a_servo_stopped_behind_the_drives_back_is_found_and_rearmed(
    manual_drive: tuple[GroundDrive, ManualClock], emulator: DynamixelEmulator, cause: str
) -> None:
    drive, clock = manual_drive
    drive.command(Twist2D(0.2, 0.0))
    drive.run_cycle()
    assert driven(emulator) == expected_units(0.2, 0.0)
    if cause == "stall":
        time.sleep(0.15)  # no packet for longer than the 100 ms watchdog
        assert all(emulator.servo(i).stopped_by_watchdog for i in WHEELS)
    else:
        emulator.servo(10).reboot(time.monotonic())  # torque off, watchdog disarmed, no Alert
    clock.advance(DriveConfig().state_check_period_s)
    drive.command(Twist2D(0.2, 0.0))
    drive.run_cycle()
    health = drive.health()
    assert health.state is DriveState.FAULT and health.failures["servo_stopped"] == 1
    assert "servo stopped by itself" in health.last_error
    clock.advance(DriveConfig().fault_retry_period_s)
    drive.run_cycle()
    assert drive.health().state is DriveState.OK
    assert all(
        emulator.servo(i).value("bus_watchdog") == 5 and emulator.servo(i).torque_enabled for i in WHEELS
    )
    assert driven(emulator) == dict.fromkeys(WHEELS, 0)  # the old command was dropped
    drive.command(Twist2D(0.2, 0.0))
    drive.run_cycle()
    assert driven(emulator) == expected_units(0.2, 0.0)


def test_odometry_follows_the_wheels_at_the_loop_rate(running_drive: GroundDrive) -> None:
    received: list[OdometryEstimate] = []
    running_drive.add_odometry_listener(received.append)
    start = time.monotonic()
    while time.monotonic() - start < 0.8:
        running_drive.command(Twist2D(0.2, 0.0))
        time.sleep(0.05)
    assert running_drive.wheels_moving()
    estimate = running_drive.odometry()
    assert estimate is not None
    assert 0.05 < estimate.pose.x < 0.2  # at most 0.2 m/s for 0.8 s, after the speed ramp
    assert abs(estimate.pose.y) < 1e-3 and abs(estimate.pose.yaw) < 1e-2
    assert estimate.twist.v_mps == pytest.approx(0.2, abs=0.01)
    assert len(received) >= 20
    assert all(b.stamp_s > a.stamp_s for a, b in itertools.pairwise(received))
