"""The detectors' signal logic, fed timestamped samples directly."""

from __future__ import annotations

import math

import numpy as np
import pytest

from m4bt.behaviours.detectors import NoPathMonitor, PathProgress, RetryLoopMonitor, SpinMonitor, StuckMonitor
from m4bt.config import DetectorConfig

CONFIG = DetectorConfig()


def feed_spin(
    monitor: SpinMonitor, start_s: float, end_s: float, v: float, w: float, dt: float = 0.1
) -> bool:
    fired = False
    for i in range(round((end_s - start_s) / dt) + 1):
        fired = monitor.observe(start_s + i * dt, v, w)
    return fired


def test_spin_uses_thesis_thresholds() -> None:
    monitor = SpinMonitor.from_config(CONFIG)
    assert (monitor.yaw_rate_rad_s, monitor.forward_speed_mps, monitor.duration_s, monitor.occurrences) == (
        0.3,
        0.05,
        1.0,
        2,
    )


def test_one_spin_of_just_over_a_second_is_one_sighting_not_a_detection() -> None:
    monitor = SpinMonitor.from_config(CONFIG)
    assert not feed_spin(monitor, 0.0, 1.2, v=0.0, w=0.5)
    assert monitor.sightings == 1


def test_two_separate_spins_fire() -> None:
    monitor = SpinMonitor.from_config(CONFIG)
    assert not feed_spin(monitor, 0.0, 1.2, v=0.0, w=0.5)
    assert not feed_spin(monitor, 1.3, 3.0, v=0.3, w=0.0)  # driving normally in between
    assert feed_spin(monitor, 3.1, 4.3, v=0.01, w=-0.6)  # |w_z| counts in either direction


def test_one_long_spin_counts_twice() -> None:
    monitor = SpinMonitor.from_config(CONFIG)
    assert not feed_spin(monitor, 0.0, 2.0, v=0.0, w=0.5)
    assert feed_spin(monitor, 2.1, 2.4, v=0.0, w=0.5)


def test_spin_needs_more_than_the_duration() -> None:
    monitor = SpinMonitor.from_config(CONFIG)
    t = 0.0
    for _ in range(3):  # three stretches of 0.9 s, each ended by a sample that is not spinning
        feed_spin(monitor, t, t + 0.9, v=0.0, w=0.5)
        monitor.observe(t + 1.0, 0.2, 0.0)
        t += 1.1
    assert monitor.sightings == 0 and not monitor.fired


@pytest.mark.parametrize(("v", "w"), [(0.06, 0.5), (0.0, 0.3), (-0.2, 1.0)])
def test_not_a_spin_when_moving_or_turning_slowly(v: float, w: float) -> None:
    monitor = SpinMonitor.from_config(CONFIG)
    assert not feed_spin(monitor, 0.0, 5.0, v=v, w=w)
    assert monitor.sightings == 0


def test_spin_latches_until_reset() -> None:
    monitor = SpinMonitor.from_config(CONFIG)
    feed_spin(monitor, 0.0, 2.5, v=0.0, w=0.5)
    assert monitor.fired
    assert monitor.observe(3.0, 0.3, 0.0)  # still latched while driving normally
    monitor.reset()
    assert not monitor.fired and monitor.sightings == 0
    assert not monitor.observe(3.1, 0.0, 0.5)


def test_bad_spin_samples_are_dropped_and_counted() -> None:
    monitor = SpinMonitor.from_config(CONFIG)
    feed_spin(monitor, 0.0, 0.8, v=0.0, w=0.5)
    assert not monitor.observe(0.9, math.nan, 0.5)
    assert not monitor.observe(0.5, 0.0, 0.5)  # older than the last sample
    assert not monitor.observe(math.inf, 0.0, 0.5)
    assert monitor.dropped == 3
    assert not feed_spin(monitor, 0.9, 1.2, v=0.0, w=0.5)  # the stretch went on
    assert monitor.sightings == 1


def test_stuck_fires_after_the_window_without_progress() -> None:
    monitor = StuckMonitor.from_config(CONFIG)
    goal = (5.0, 0.0)
    fired_at = None
    for i in range(120):
        t = i * 0.1
        if monitor.observe(t, goal, 3.0 + 0.005 * math.sin(t)) and fired_at is None:
            fired_at = t
    assert fired_at == pytest.approx(10.0)


def test_stuck_does_not_fire_while_making_progress() -> None:
    monitor = StuckMonitor.from_config(CONFIG)
    for i in range(300):
        assert not monitor.observe(i * 0.1, (10.0, 0.0), 10.0 - 0.02 * i)  # 0.2 m/s


def test_stuck_counts_going_back_and_forth_as_stuck() -> None:
    monitor = StuckMonitor.from_config(CONFIG)
    fired = False
    for i in range(110):
        swing = 0.5 * math.sin(2 * math.pi * i * 0.1 / 10.0)  # one full swing every 10 s
        fired = monitor.observe(i * 0.1, (5.0, 0.0), 3.0 + swing)
    assert fired


def test_stuck_starts_afresh_for_a_new_goal() -> None:
    monitor = StuckMonitor.from_config(CONFIG)
    for i in range(95):
        monitor.observe(i * 0.1, (5.0, 0.0), 3.0)
    for i in range(95, 150):
        assert not monitor.observe(i * 0.1, (0.0, 5.0), 4.0)  # 5.5 s at the new goal
    assert monitor.observe(20.0, (0.0, 5.0), 4.0)


def test_stuck_drops_bad_distances() -> None:
    monitor = StuckMonitor.from_config(CONFIG)
    assert not monitor.observe(0.0, (1.0, 0.0), math.nan)
    assert not monitor.observe(1.0, (1.0, 0.0), 2.0)
    assert not monitor.observe(0.5, (1.0, 0.0), 2.0)
    assert monitor.dropped == 2


def test_retry_loop_counts_aborts_within_the_window() -> None:
    monitor = RetryLoopMonitor.from_config(CONFIG)
    assert not monitor.observe_abort(0.0)
    assert not monitor.observe_abort(25.0)  # the first is 25 s old
    assert monitor.observe_abort(45.0)  # 20 s after the previous one: inclusive
    monitor.reset()
    assert not monitor.observe_abort(46.0)


def test_retry_loop_drops_out_of_order_aborts() -> None:
    monitor = RetryLoopMonitor.from_config(CONFIG)
    monitor.observe_abort(10.0)
    assert not monitor.observe_abort(5.0)
    assert monitor.dropped == 1


def test_no_path_needs_two_in_a_row() -> None:
    monitor = NoPathMonitor.from_config(CONFIG)
    assert not monitor.observe(0.0, found=False)
    assert not monitor.observe(0.2, found=True)
    assert not monitor.observe(0.4, found=False)
    assert monitor.observe(0.6, found=False)
    assert monitor.observe(0.8, found=True)  # latched
    monitor.reset()
    assert monitor.in_a_row == 0 and not monitor.fired


def test_thresholds_come_from_the_config() -> None:
    config = DetectorConfig(no_path_count=3, retry_aborts=3, spin_occurrences=1)
    assert NoPathMonitor.from_config(config).count == 3
    assert RetryLoopMonitor.from_config(config).aborts == 3
    monitor = SpinMonitor.from_config(config)
    assert feed_spin(monitor, 0.0, 1.2, v=0.0, w=0.5)


def test_a_commanded_turn_on_the_spot_is_no_spin() -> None:
    """The controller turns the robot round on the spot (a goal behind it): the measured yaw rate
    is the commanded one, so no sighting counts, however long it turns."""
    monitor = SpinMonitor.from_config(CONFIG)
    for i in range(60):
        assert not monitor.observe(i * 0.1, 0.0, 0.8, commanded_w_rad_s=0.8)
    assert monitor.sightings == 0


@pytest.mark.parametrize("commanded_w", [0.0, -0.5])
def test_a_yaw_without_or_against_the_command_is_a_spin(commanded_w: float) -> None:
    monitor = SpinMonitor.from_config(CONFIG)
    fired = False
    for i in range(26):
        fired = monitor.observe(i * 0.1, 0.0, 0.5, commanded_w_rad_s=commanded_w)
    assert fired


def test_following_a_detour_is_progress_even_when_the_goal_stays_as_far() -> None:
    """Round rubble on a detour: the straight distance to the goal barely changes for 20 s, but the
    path left shrinks at 0.2 m/s, so the robot is never stuck."""
    monitor = StuckMonitor.from_config(CONFIG)
    for i in range(200):
        assert not monitor.observe(i * 0.1, (5.0, 0.0), 4.0 + 0.01 * math.sin(i / 7), 8.0 - 0.02 * i)


def test_a_stall_on_the_path_fires_within_the_window() -> None:
    monitor = StuckMonitor.from_config(CONFIG)
    fired_at = None
    for i in range(150):
        t = i * 0.1
        if monitor.observe(t, (5.0, 0.0), 4.0, 6.0 + 0.01 * math.sin(t)) and fired_at is None:
            fired_at = t
    assert fired_at is not None and fired_at <= CONFIG.stuck_window_s + 1e-9


def test_a_path_that_grows_longer_is_no_progress() -> None:
    """Replans that lengthen the path while the robot stands: the path left grows, the distance stays."""
    monitor = StuckMonitor.from_config(CONFIG)
    fired = False
    for i in range(120):
        fired = monitor.observe(i * 0.1, (5.0, 0.0), 4.0, 6.0 + 0.01 * i)
    assert fired


def test_progress_along_a_new_path_back_from_a_dead_end() -> None:
    """The robot drives 1 m east into a dead end, then a new path leads it back west and round:
    each step counts on the path followed then, so the way back is progress as well."""
    progress = PathProgress()
    east = np.array([[0.0, 0.0], [5.0, 0.0]])
    back = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 3.0], [5.0, 3.0]])
    for x in np.linspace(0.0, 1.0, 11):
        progress.advance((x, 0.0), east)
    assert progress.moved_m == pytest.approx(1.0)
    for x in np.linspace(1.0, 0.4, 7):
        progress.advance((x, 0.0), back)
    assert progress.moved_m == pytest.approx(1.6)
    monitor = StuckMonitor.from_config(CONFIG)
    moved = 0.0
    for i in range(150):  # the straight distance and the path left stay; the robot moves along
        moved += 0.02
        assert not monitor.observe(i * 0.1, (5.0, 0.0), 5.0, 6.0, moved)


def test_back_and_forth_on_one_path_adds_up_to_nothing() -> None:
    progress = PathProgress()
    path = np.array([[0.0, 0.0], [5.0, 0.0]])
    monitor = StuckMonitor.from_config(CONFIG)
    fired = False
    for i in range(150):
        x = 1.0 + 0.3 * math.sin(i / 5)
        moved = progress.advance((x, 0.0), path)
        fired = monitor.observe(i * 0.1, (5.0, 0.0), 5.0 - x, 5.0 - x, moved)
    assert progress.moved_m == pytest.approx(0.3 * math.sin(149 / 5))  # only the net displacement
    assert fired


def test_routes_that_keep_changing_fire_once_the_goal_came_no_closer_for_the_long_window() -> None:
    """Sent to and fro between two ways round an obstacle, the robot moves along each new path at
    0.2 m/s but stays 6 m from the goal: not stuck within the short window, stuck after the long."""
    monitor = StuckMonitor.from_config(CONFIG)
    fired_at = None
    for i in range(600):
        t = i * 0.1
        if monitor.observe(t, (9.0, 2.0), 6.0 + 0.05 * math.sin(t / 3), 6.0, 0.02 * i):
            fired_at = t
            break
    assert fired_at is not None
    assert fired_at == pytest.approx(CONFIG.stuck_no_gain_window_s, abs=0.11)


def test_coming_closer_now_and_then_restarts_the_long_window() -> None:
    """A long detour that gains 0.2 m on the goal every 20 s is never stuck."""
    monitor = StuckMonitor.from_config(CONFIG)
    for i in range(1200):
        t = i * 0.1
        assert not monitor.observe(t, (9.0, 2.0), 8.0 - 0.2 * (t // 20), 6.0, 0.02 * i)


def test_waiting_stops_the_long_window_clock() -> None:
    """20 s without gain, 40 s told to wait, then driving on: the wait does not count."""
    monitor = StuckMonitor.from_config(CONFIG)
    for i in range(200):
        assert not monitor.observe(i * 0.1, (9.0, 2.0), 6.0, 6.0, 0.02 * i)
    monitor.restart_window()
    for i in range(600, 690):
        assert not monitor.observe(i * 0.1, (9.0, 2.0), 6.0, 6.0, 0.02 * i)
    assert any(monitor.observe(i * 0.1, (9.0, 2.0), 6.0, 6.0, 0.02 * i) for i in range(690, 720))


def test_a_detour_over_new_ground_is_never_stuck_while_the_goal_grows_farther() -> None:
    """Out of a dead end and round a heap: for 40 s the goal is no closer than at the dead end,
    but the robot drives 8 m over ground it had not been on."""
    monitor = StuckMonitor.from_config(CONFIG)
    for i in range(400):
        t = i * 0.1
        x, y = 5.0 - 0.1 * t, 1.0 + 0.1 * t  # 0.14 m/s, north-west
        assert not monitor.observe(t, (9.0, 3.0), 4.0 + 0.02 * t, 6.0, 0.02 * i, (x, y))


def test_to_and_fro_over_the_same_ground_is_stuck_after_the_long_window() -> None:
    """Back and forth along one 2 m stretch (a new path each way): stuck once the long window
    has passed since the first sweep (one period, 6 pi s) reached the last new ground."""
    monitor = StuckMonitor.from_config(CONFIG)
    fired_at = None
    for i in range(1000):
        t = i * 0.1
        y = 2.0 + 1.0 * math.sin(t / 3)
        if monitor.observe(t, (9.0, 2.0), 6.0, 6.0, 0.02 * i, (3.1, y)):
            fired_at = t
            break
    assert fired_at is not None
    assert CONFIG.stuck_no_gain_window_s <= fired_at <= CONFIG.stuck_no_gain_window_s + 6 * math.pi
