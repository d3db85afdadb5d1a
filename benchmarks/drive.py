"""Ground drive against the Protocol 2.0 emulator: loop rate, command latency, timeout, faults.

The drive runs for real (dynamixel-sdk over a pty) against :class:`DynamixelEmulator` in a
thread of this process. Figures:

* ``loop_hz``, ``loop_period_p99_ms``: the drive's cycle-start intervals over ``--duration-s`` of
  driving (the drive starts just before, so its 10 s timing window holds exactly these cycles);
* ``cmd_to_bus_ms``: median time from ``GroundDrive.command`` to the new Goal Velocity being
  written to all four servos;
* ``timeout_stop_ms``: worst time from the last command's stamp to Goal Velocity 0 on all
  servos (the 300 ms command timeout plus the loop's reaction);
* ``faults_survived`` of ``faults_injected``: fault kinds during which the loop kept cycling
  (at least ``--alive-fraction`` of its rate) and every servo ended up not driving, while a
  controller kept sending commands; ``faults_recovered``: back to OK after the fault ended.
  The kinds are the wheels' (:data:`WHEEL_FAULTS`): every one but ``stall``, which blocks a
  servo in position mode (a transform joint; ``tests/ros/test_ros_transform.py`` checks it) and
  does nothing to a wheel in velocity mode, where a blocked wheel shows as the servo's own
  overload error (``hardware_error``).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import random
import statistics
import tempfile
import threading
import time
from typing import Any

from m4bt.clock import WallClock
from m4bt.config import M4Config
from m4bt.hardware.drive import DriveState, GroundDrive
from m4bt.hardware.dynamixel import DynamixelBus
from m4bt.hardware.emulator import DynamixelEmulator, FaultKind
from m4bt.types import Twist2D


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--duration-s", type=float, default=5.0, help="driving time for the loop figures (at most 10 s)"
    )
    parser.add_argument("--latency-samples", type=int, default=30, help="commands timed for cmd_to_bus_ms")
    parser.add_argument("--timeout-samples", type=int, default=5, help="command timeouts timed")
    parser.add_argument("--fault-window-s", type=float, default=1.0, help="how long each fault lasts")
    parser.add_argument(
        "--alive-fraction",
        type=float,
        default=0.8,
        help="share of the nominal loop rate that counts as alive",
    )
    parser.add_argument("--seed", type=int, default=0)


def _wait(condition: Any, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.002)
    return bool(condition())


class _Controller:
    """Sends a fixed command at 10 Hz from its own thread, as a local controller would."""

    def __init__(self, drive: GroundDrive, twist: Twist2D) -> None:
        self._drive, self._twist = drive, twist
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> _Controller:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.wait(0.1):
            self._drive.command(self._twist)


def _loop_figures(drive: GroundDrive, duration_s: float, rng: random.Random) -> dict[str, Any]:
    """Drive with random commands at 20 Hz; the drive's own timing covers every cycle since start."""
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        drive.command(Twist2D(rng.uniform(-0.3, 0.3), rng.uniform(-1.0, 1.0)))
        time.sleep(0.05)
    health = drive.health()
    return {
        "loop_hz": round(health.loop_hz, 3),
        "loop_period_mean_ms": round(health.period_mean_ms, 3),
        "loop_period_p99_ms": round(health.period_p99_ms, 3),
        "loop_jitter_ms": round(health.period_jitter_ms, 3),
        "loop_overruns": health.overruns,
        "loop_cycles": health.cycles,
        "loop_failed_cycles": sum(health.failures.values()),
    }


def _first_write_after(
    emulator: DynamixelEmulator, ids: list[int], value_of: dict[int, int], after_s: float
) -> float:
    """When the last of ``ids`` first got Goal Velocity ``value_of[id]`` after ``after_s`` (NaN: never)."""
    times = []
    for dxl_id in ids:
        log = list(emulator.servo(dxl_id).goal_velocity_log)
        hits = [t for t, v in log if t >= after_s and v == value_of[dxl_id]]
        if not hits:
            return float("nan")
        times.append(hits[0])
    return max(times)


def run(args: argparse.Namespace) -> dict[str, Any]:
    if not 0 < args.duration_s <= 10.0:
        raise SystemExit("m4bt bench drive: --duration-s must be in (0, 10] (the drive's timing window)")
    rng = random.Random(args.seed)
    config = M4Config()
    wall = WallClock()
    with tempfile.TemporaryDirectory() as folder:
        link = os.path.join(folder, "dxl")
        drive_config = dataclasses.replace(config.drive, port=link)
        ids = list(drive_config.motor_ids)
        with DynamixelEmulator(ids, config=config, link_path=link) as emulator:
            bus = DynamixelBus.from_config(drive_config)
            drive = GroundDrive(drive_config, config.robot, bus, wall)
            drive.start()
            try:
                figures: dict[str, Any] = _loop_figures(drive, args.duration_s, rng)
                latencies = []
                for index in range(args.latency_samples):
                    twist = Twist2D(0.05 + 0.01 * (index % 10), 0.0)  # each differs from the one before
                    time.sleep(rng.uniform(0.0, 0.02))  # random phase against the loop
                    previous = drive.goal_units()
                    sent = wall.now()
                    drive.command(twist, sent)
                    _wait(lambda before=previous: drive.goal_units() != before, 0.2)
                    expected = dict(zip(ids, drive.goal_units(), strict=True))
                    time.sleep(0.005)
                    latencies.append((_first_write_after(emulator, ids, expected, sent) - sent) * 1e3)
                seen = [x for x in latencies if not math.isnan(x)]
                figures["cmd_to_bus_ms"] = round(statistics.median(seen), 3) if seen else math.nan
                figures["cmd_to_bus_max_ms"] = round(max(seen), 3) if seen else math.nan
                figures["cmd_to_bus_missed"] = len(latencies) - len(seen)

                stops = []
                for _ in range(args.timeout_samples):
                    twist = Twist2D(0.2, 0.0)
                    for _ in range(5):
                        drive.command(twist)
                        time.sleep(0.05)
                    last = wall.now()
                    drive.command(twist, last)
                    time.sleep(drive_config.command_timeout_s + 0.15)
                    stopped = _first_write_after(emulator, ids, dict.fromkeys(ids, 0), last)
                    stops.append((stopped - last) * 1e3)
                # a stop never seen on the bus counts as infinitely late
                worst = max((math.inf if math.isnan(x) else x) for x in stops)
                figures["timeout_stop_ms"] = round(worst, 3)
                figures["timeout_stop_median_ms"] = round(statistics.median(stops), 3)

                figures.update(_faults(drive, emulator, ids, args, drive_config.loop_rate_hz))
            finally:
                drive.stop()
                bus.close()
    figures["load_average_1min"] = round(os.getloadavg()[0], 2)
    figures["cpu_count"] = os.cpu_count()
    figures["emulator"] = "in-process thread on a pty, dynamixel-sdk 4.1.0 client"
    return figures


WHEEL_FAULTS = tuple(kind for kind in FaultKind if kind is not FaultKind.STALL)
"""The emulator's faults that a wheel in velocity mode can meet (see the module docstring)."""


def _faults(
    drive: GroundDrive, emulator: DynamixelEmulator, ids: list[int], args: argparse.Namespace, rate_hz: float
) -> dict[str, Any]:
    details: dict[str, Any] = {}
    survived = recovered = 0
    with _Controller(drive, Twist2D(0.2, 0.0)):
        for kind in WHEEL_FAULTS:
            _wait(lambda: all(emulator.servo(i).commanded_velocity_units() != 0 for i in ids), 2.0)
            cycles_before = drive.health().cycles
            started = time.monotonic()
            emulator.inject(kind)
            entered_fault = _wait(lambda: drive.health().state is DriveState.FAULT, args.fault_window_s)
            time.sleep(max(0.0, args.fault_window_s - (time.monotonic() - started)))
            elapsed = time.monotonic() - started
            health = drive.health()
            loop_hz = (health.cycles - cycles_before) / elapsed
            safe = all(emulator.servo(i).commanded_velocity_units() == 0 for i in ids)
            alive = loop_hz >= args.alive_fraction * rate_hz
            emulator.clear_faults()
            back = _wait(lambda: drive.health().state is DriveState.OK, 3.0)
            survived += alive and safe and entered_fault
            recovered += back
            details[kind.value] = {
                "fault_state_reached": entered_fault,
                "loop_hz_during_fault": round(loop_hz, 2),
                "wheels_safe": safe,
                "recovered": back,
            }
    return {
        "faults_injected": len(WHEEL_FAULTS),
        "faults_survived": int(survived),
        "faults_recovered": int(recovered),
        "faults": details,
    }
