"""Transform joints against emulated position-mode servos."""

import dataclasses
from collections.abc import Iterator

import pytest

from m4bt.clock import WallClock
from m4bt.config import MorphologyConfig
from m4bt.hardware.dynamixel import DynamixelBus
from m4bt.hardware.emulator import DynamixelEmulator, FaultKind
from m4bt.hardware.morphology import (
    Morphology,
    MorphologyStartupError,
    TransformError,
)
from m4bt.types import Mode, ReasonCode

JOINTS = (13, 14, 15, 16)
FAST = dataclasses.replace(
    MorphologyConfig(), profile_velocity_rpm=30.0, transform_timeout_s=3.0, poll_period_s=0.02
)


@pytest.fixture
def emulator() -> Iterator[DynamixelEmulator]:
    with DynamixelEmulator(JOINTS) as running:
        yield running


@pytest.fixture
def bus(emulator: DynamixelEmulator) -> Iterator[DynamixelBus]:
    connection = DynamixelBus(emulator.port_path, 1_000_000, 10.0, 100.0)
    yield connection
    connection.close()


def test_transform_reaches_both_modes(emulator: DynamixelEmulator, bus: DynamixelBus) -> None:
    morphology = Morphology(FAST, bus, WallClock(), wheels_moving=lambda: False)
    morphology.start()
    assert all(emulator.servo(i).value("operating_mode") == 3 for i in JOINTS)
    assert morphology.transform(Mode.AERIAL).result(timeout=5.0) is True
    assert morphology.mode() is Mode.AERIAL
    goal_pulses = [round(a / 360 * 4096) for a in FAST.aerial_angles_deg]
    assert [emulator.servo(i).value("goal_position") for i in JOINTS] == goal_pulses
    assert morphology.transform(Mode.GROUND).result(timeout=5.0) is True
    assert morphology.mode() is Mode.GROUND
    morphology.stop()
    assert not any(emulator.servo(i).torque_enabled for i in JOINTS)


def test_transform_is_refused_while_the_wheels_move(bus: DynamixelBus) -> None:
    morphology = Morphology(FAST, bus, WallClock(), wheels_moving=lambda: True)
    morphology.start()
    future = morphology.transform(Mode.AERIAL)
    with pytest.raises(TransformError, match="wheels are moving") as refused:
        future.result(timeout=1.0)
    assert refused.value.reason is ReasonCode.TRANSFORM_REFUSED


def test_slow_joints_fail_with_transform_timeout(bus: DynamixelBus) -> None:
    slow = dataclasses.replace(FAST, profile_velocity_rpm=1.0, transform_timeout_s=0.3)
    morphology = Morphology(slow, bus, WallClock(), wheels_moving=lambda: False)
    morphology.start()
    future = morphology.transform(Mode.AERIAL)
    assert not future.done()  # non-blocking
    with pytest.raises(TransformError, match="not in aerial position") as late:
        future.result(timeout=3.0)
    assert late.value.reason is ReasonCode.TRANSFORM_TIMEOUT
    assert morphology.mode() is None
    second = morphology.transform(Mode.GROUND)
    morphology.cancel()
    with pytest.raises(TransformError) as canceled:
        second.result(timeout=3.0)
    assert canceled.value.reason is ReasonCode.CANCELED


def test_a_second_transform_is_refused_while_one_runs(bus: DynamixelBus) -> None:
    slow = dataclasses.replace(FAST, profile_velocity_rpm=2.0)
    morphology = Morphology(slow, bus, WallClock(), wheels_moving=lambda: False)
    morphology.start()
    first = morphology.transform(Mode.AERIAL)
    with pytest.raises(TransformError, match="in progress"):
        morphology.transform(Mode.GROUND).result(timeout=1.0)
    morphology.cancel()
    with pytest.raises(TransformError):
        first.result(timeout=3.0)


def test_silent_joint_ends_in_transform_timeout_naming_the_bus_error(
    emulator: DynamixelEmulator, bus: DynamixelBus
) -> None:
    quick = dataclasses.replace(FAST, transform_timeout_s=0.3)
    morphology = Morphology(quick, bus, WallClock(), wheels_moving=lambda: False)
    morphology.start()
    emulator.inject(FaultKind.NO_REPLY, ids=[15])
    with pytest.raises(TransformError, match="servo 15") as failed:
        morphology.transform(Mode.AERIAL).result(timeout=3.0)
    assert failed.value.reason is ReasonCode.TRANSFORM_TIMEOUT


def test_missing_joint_is_a_start_up_error_naming_it() -> None:
    with DynamixelEmulator((13, 14, 16)) as emulator:
        bus = DynamixelBus(emulator.port_path, 1_000_000, 10.0, 100.0)
        with pytest.raises(MorphologyStartupError, match="joint servo 15 does not answer"):
            Morphology(FAST, bus, WallClock(), wheels_moving=lambda: False).start()
        bus.close()
