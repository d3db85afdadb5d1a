"""Signal logic of the failure detectors, as small pure classes fed timestamped samples.

Each monitor answers one question of the thesis (Multimodal decision) with the
thresholds of :class:`m4bt.config.DetectorConfig`. A monitor *latches*: once it has fired,
``observe`` keeps returning True until :meth:`reset`. Samples must come in time order; a
sample older than the last one, or with a non-finite value, is dropped and counted in
``dropped``. The detector leaves in :mod:`m4bt.behaviours.detection` only feed these.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import numpy.typing as npt

from m4bt.behaviours.signals import CLOCK_SLACK_S, Point2D
from m4bt.config import DetectorConfig
from m4bt.planning import geometry


class _Monitor:
    """Latching and sample bookkeeping shared by the monitors."""

    def __init__(self) -> None:
        self.fired = False
        self.dropped = 0
        self._last_stamp_s = -math.inf

    def reset(self) -> None:
        """Forget every sample and unlatch; ``dropped`` keeps counting."""
        self.fired = False
        self._last_stamp_s = -math.inf

    def _accept(self, stamp_s: float, *values: float) -> bool:
        """True for a sample in time order with finite values; counts the others as dropped."""
        if not all(math.isfinite(v) for v in (stamp_s, *values)) or stamp_s < self._last_stamp_s:
            self.dropped += 1
            return False
        self._last_stamp_s = stamp_s
        return True


class SpinMonitor(_Monitor):
    """Spin: |w_z| above a yaw rate while |v_x| stays below a forward speed, for long enough, seen twice.

    Only an *uncommanded* yaw counts: a sample spins when the measured yaw rate differs from the
    commanded one by more than the yaw-rate threshold (the body yaws against the command, or
    without one, as wheels that slip on cloth make it). Turning on the spot because the
    controller asked for it is never a spin. With no command given, the command reads zero (the
    thesis's rule).

    The thesis says "for more than 1 s, seen twice" without defining "seen". Here a
    *sighting* is a stretch of continuous spinning lasting more than ``duration_s``
    (measured between the first and the latest spinning sample). After a sighting is
    counted the next one starts at that sample, so one long spin of more than twice
    ``duration_s`` counts twice, and so do two shorter spins separated by normal motion.
    The monitor fires at the ``occurrences``-th sighting since the last reset; sightings do
    not expire. A sample that is not spinning ends the current stretch.
    """

    def __init__(
        self, yaw_rate_rad_s: float, forward_speed_mps: float, duration_s: float, occurrences: int
    ) -> None:
        super().__init__()
        self.yaw_rate_rad_s = yaw_rate_rad_s
        self.forward_speed_mps = forward_speed_mps
        self.duration_s = duration_s
        self.occurrences = occurrences
        self.sightings = 0
        self._stretch_start_s: float | None = None

    @classmethod
    def from_config(cls, config: DetectorConfig) -> SpinMonitor:
        return cls(
            config.spin_yaw_rate_rad_s,
            config.spin_forward_speed_mps,
            config.spin_duration_s,
            config.spin_occurrences,
        )

    def reset(self) -> None:
        super().reset()
        self.sightings = 0
        self._stretch_start_s = None

    def observe(self, stamp_s: float, v_mps: float, w_rad_s: float, commanded_w_rad_s: float = 0.0) -> bool:
        """Feed one velocity sample (measured v, w and the yaw rate commanded then); True once the
        spin has been seen ``occurrences`` times."""
        if self.fired or not self._accept(stamp_s, v_mps, w_rad_s, commanded_w_rad_s):
            return self.fired
        spinning = (
            abs(w_rad_s) > self.yaw_rate_rad_s
            and abs(v_mps) < self.forward_speed_mps
            and abs(w_rad_s - commanded_w_rad_s) > self.yaw_rate_rad_s
        )
        if not spinning:
            self._stretch_start_s = None
        elif self._stretch_start_s is None:
            self._stretch_start_s = stamp_s
        elif stamp_s - self._stretch_start_s > self.duration_s:
            self.sightings += 1
            self._stretch_start_s = stamp_s
        self.fired = self.sightings >= self.occurrences
        return self.fired


class StuckMonitor(_Monitor):
    """Stuck: no progress of ``progress_m`` over ``window_s``, neither along the path nor towards the goal.

    Progress is measured between the latest sample and the newest sample at least ``window_s``
    older, so the monitor needs ``window_s`` of history before it can fire. A sample carries the
    straight distance to the goal and, when a path is being followed, the path length left from
    the robot's nearest point on it to its end and the distance moved along the path being
    followed so far (:class:`PathProgress`). The robot progresses when the path left shrank by
    ``progress_m``, or it moved that far along its path (a detour that leads round an obstacle,
    away from the goal, or back from a dead end on a new path, is progress), or the straight
    distance changed by ``progress_m``. Moving back and forth on one path counts as stuck.

    Over the longer ``no_gain_window_s`` the robot must also come closer to the goal or reach new
    ground: the monitor fires when, for that long, the straight distance has not fallen
    ``progress_m`` below the best it reached and the robot has entered no square cell of
    ``new_ground_cell_m`` that it had not been in for this goal (routes that keep changing give
    progress along each path, none towards the goal, over the same ground again and again; a
    detour out of a dead end reaches new ground). A new goal starts both afresh;
    :meth:`restart_window` only the first.
    """

    def __init__(
        self,
        progress_m: float,
        window_s: float,
        no_gain_window_s: float = math.inf,
        new_ground_cell_m: float = 0.5,
    ) -> None:
        super().__init__()
        self.progress_m = progress_m
        self.window_s = window_s
        self.no_gain_window_s = no_gain_window_s
        self.new_ground_cell_m = new_ground_cell_m
        self._visited: set[tuple[int, int]] = set()
        self._goal: Point2D | None = None
        self._history: deque[tuple[float, float, float, float]] = deque()
        self._best_distance_m = math.inf
        self._best_since_s = math.nan
        self._paused_from_s = math.nan

    @classmethod
    def from_config(cls, config: DetectorConfig) -> StuckMonitor:
        return cls(
            config.stuck_progress_m,
            config.stuck_window_s,
            config.stuck_no_gain_window_s,
            config.stuck_new_ground_cell_m,
        )

    def reset(self) -> None:
        super().reset()
        self._goal = None
        self._history.clear()
        self._best_distance_m = math.inf
        self._best_since_s = math.nan
        self._paused_from_s = math.nan
        self._visited.clear()

    def restart_window(self) -> None:
        """Start the progress window afresh (a robot told to wait); the no-gain clock stops until
        the next sample."""
        if math.isnan(self._paused_from_s):
            self._paused_from_s = self._last_stamp_s
        super().reset()
        self._history.clear()

    def observe(
        self,
        stamp_s: float,
        goal_xy: Point2D,
        distance_m: float,
        path_left_m: float = math.nan,
        moved_along_m: float = math.nan,
        position_xy: Point2D | None = None,
    ) -> bool:
        """Feed the straight distance to ``goal_xy``, the path length left and the distance moved
        along the path so far (NaN: no path), and the robot's position (m, map frame; None:
        unknown, never new ground) at ``stamp_s``; True once no progress was made for the window."""
        position = position_xy if position_xy is not None else (0.0, 0.0)
        if (
            self.fired
            or not self._accept(stamp_s, distance_m, *position)
            or math.isinf(path_left_m)
            or math.isinf(moved_along_m)
        ):
            return self.fired
        if goal_xy != self._goal:
            self._goal = goal_xy
            self._history.clear()
            self._best_distance_m = math.inf
            self._visited.clear()
        if not math.isnan(self._paused_from_s):
            if math.isfinite(self._paused_from_s):
                self._best_since_s += stamp_s - self._paused_from_s
            self._paused_from_s = math.nan
        new_ground = False
        if position_xy is not None:
            cell = (
                math.floor(position_xy[0] / self.new_ground_cell_m),
                math.floor(position_xy[1] / self.new_ground_cell_m),
            )
            new_ground = cell not in self._visited
            self._visited.add(cell)
        if not math.isfinite(self._best_distance_m) or distance_m <= self._best_distance_m - self.progress_m:
            self._best_distance_m, self._best_since_s = distance_m, stamp_s
        elif new_ground:
            self._best_since_s = stamp_s
        if stamp_s - self._best_since_s >= self.no_gain_window_s - CLOCK_SLACK_S:
            self.fired = True
            return self.fired
        self._history.append((stamp_s, distance_m, path_left_m, moved_along_m))
        # Keep one sample at or before the window start (the anchor) and everything after it.
        while len(self._history) >= 2 and self._history[1][0] <= stamp_s - self.window_s + CLOCK_SLACK_S:
            self._history.popleft()
        anchor_s, anchor_distance_m, anchor_path_left_m, anchor_moved_m = self._history[0]
        if stamp_s - anchor_s >= self.window_s - CLOCK_SLACK_S:
            towards_goal = abs(anchor_distance_m - distance_m) >= self.progress_m
            # Comparisons with a NaN are False: without a path only the straight distance counts.
            shorter_path = anchor_path_left_m - path_left_m >= self.progress_m
            along_path = moved_along_m - anchor_moved_m >= self.progress_m
            self.fired = not (towards_goal or shorter_path or along_path)
        return self.fired


class PathProgress:
    """Distance (m) moved along the path being followed, summed sample by sample.

    Each step is measured on the newest path: the arc length of the robot's nearest point on
    it now, less that of its previous position's. A robot that follows a new path (a detour,
    the way back from a dead end) progresses along it at once; moving back and forth on one path
    adds up to nothing. A step without a path adds nothing.
    """

    def __init__(self) -> None:
        self.moved_m = 0.0
        self._last_xy: npt.NDArray[np.float64] | None = None

    def reset(self) -> None:
        self.moved_m = 0.0
        self._last_xy = None

    def advance(self, xy: Point2D, path: npt.NDArray[np.float64] | None) -> float:
        """The total after the robot moved to ``xy`` (metres, map frame) with ``path`` (K, 2) current."""
        here = np.array(xy, dtype=np.float64)
        if self._last_xy is not None and path is not None and len(path) >= 2:
            self.moved_m += geometry.arc_position_m(path, here) - geometry.arc_position_m(path, self._last_xy)
        self._last_xy = here
        return self.moved_m


class RetryLoopMonitor(_Monitor):
    """Retry loop: ``aborts`` or more ground-navigation aborts within ``window_s`` (inclusive)."""

    def __init__(self, aborts: int, window_s: float) -> None:
        super().__init__()
        self.aborts = aborts
        self.window_s = window_s
        self._stamps: deque[float] = deque()

    @classmethod
    def from_config(cls, config: DetectorConfig) -> RetryLoopMonitor:
        return cls(config.retry_aborts, config.retry_window_s)

    def reset(self) -> None:
        super().reset()
        self._stamps.clear()

    def observe_abort(self, stamp_s: float) -> bool:
        """Feed one abort at ``stamp_s``; True once enough aborts fell within one window."""
        if self.fired or not self._accept(stamp_s):
            return self.fired
        self._stamps.append(stamp_s)
        while self._stamps[0] < stamp_s - self.window_s - CLOCK_SLACK_S:
            self._stamps.popleft()
        self.fired = len(self._stamps) >= self.aborts
        return self.fired


class NoPathMonitor(_Monitor):
    """No path: the planner returned no path ``count`` times in a row (a found path breaks the row)."""

    def __init__(self, count: int) -> None:
        super().__init__()
        self.count = count
        self.in_a_row = 0

    @classmethod
    def from_config(cls, config: DetectorConfig) -> NoPathMonitor:
        return cls(config.no_path_count)

    def reset(self) -> None:
        super().reset()
        self.in_a_row = 0

    def observe(self, stamp_s: float, found: bool) -> bool:
        """Feed one planner result; True once ``count`` results in a row found no path."""
        if self.fired or not self._accept(stamp_s):
            return self.fired
        self.in_a_row = 0 if found else self.in_a_row + 1
        self.fired = self.in_a_row >= self.count
        return self.fired
