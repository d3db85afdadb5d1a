"""Counting malformed messages: each is dropped, counted by reason, and warned about (throttled)."""

from __future__ import annotations

import enum
import logging
from collections.abc import Callable

from m4bt.clock import Clock

_logger = logging.getLogger("m4bt.ros")


class DropReason(enum.StrEnum):
    """Why a message was dropped instead of converted."""

    MISSING_XYZ_FIELDS = "missing_xyz_fields"
    """A PointCloud2 without fields named x, y and z."""
    UNSUPPORTED_FIELD_TYPE = "unsupported_field_type"
    """A PointCloud2 x, y or z field of an unknown datatype, or with count 0."""
    FIELD_OUTSIDE_POINT = "field_outside_point"
    """A PointCloud2 x, y or z field that does not fit inside ``point_step``."""
    CLOUD_SIZE_MISMATCH = "cloud_size_mismatch"
    """PointCloud2 data whose length is not ``row_step * height`` with ``row_step >= width * point_step``."""
    GRID_SIZE_MISMATCH = "grid_size_mismatch"
    """OccupancyGrid data whose length is not ``width * height``."""
    EMPTY_GRID = "empty_grid"
    """An OccupancyGrid of width or height 0 (no cell to plan on)."""
    BAD_GRID_RESOLUTION = "bad_grid_resolution"
    """An OccupancyGrid resolution that is not a positive finite number."""
    BAD_GRID_ORIGIN = "bad_grid_origin"
    """An OccupancyGrid origin that is not finite, or is rotated (CostGrid is axis-aligned)."""
    COST_OUT_OF_RANGE = "cost_out_of_range"
    """An OccupancyGrid cell outside -1..100."""
    NONFINITE_POSE = "nonfinite_pose"
    """A pose whose position or orientation holds NaN or infinity."""
    BAD_QUATERNION = "bad_quaternion"
    """An orientation quaternion whose norm is not 1 (within the configured tolerance)."""
    NONFINITE_TWIST = "nonfinite_twist"
    """A velocity holding NaN or infinity."""
    NO_POSE_FOR_CLOUD = "no_pose_for_cloud"
    """A scan with no LIO pose near its stamp (``ros.cloud_pose_tolerance_s``)."""
    STAMP_NOT_INCREASING = "stamp_not_increasing"
    """A pose stamped at or before the previous one of its stream."""
    GOAL_FRAME = "goal_frame"
    """A goal in a frame other than the map frame (no tf here to transform it)."""


class DropCounter:
    """Counts dropped messages per :class:`DropReason` and logs a throttled warning.

    Every drop is counted. A warning goes out for the first drop of a reason, then at most
    once per ``warning_period_s`` of ``clock`` time for that reason, telling how many were
    dropped since the last one. Points dropped from inside a cloud (non-finite
    coordinates, normal for organised clouds) are counted in ``points_dropped`` without a
    warning.
    """

    def __init__(
        self,
        source: str,
        clock: Clock,
        warning_period_s: float,
        warn: Callable[[str], object] = _logger.warning,
    ) -> None:
        self.source = source
        self.points_dropped = 0
        self._clock = clock
        self._warning_period_s = warning_period_s
        self._warn = warn
        self._counts: dict[DropReason, int] = {}
        self._last_warning_s: dict[DropReason, float] = {}
        self._unwarned: dict[DropReason, int] = {}

    def drop(self, reason: DropReason, detail: str) -> None:
        """Count one dropped message and warn, unless a warning for ``reason`` went out recently."""
        self._counts[reason] = self._counts.get(reason, 0) + 1
        self._unwarned[reason] = self._unwarned.get(reason, 0) + 1
        now_s = self._clock.now()
        last_s = self._last_warning_s.get(reason)
        if last_s is not None and now_s - last_s < self._warning_period_s:
            return
        dropped = self._unwarned.pop(reason)
        since = "" if last_s is None else f" ({dropped} since the last warning)"
        self._warn(
            f"{self.source}: dropped a message, {reason.value}: {detail}; "
            f"{self._counts[reason]} dropped for this reason so far{since}"
        )
        self._last_warning_s[reason] = now_s

    def drop_points(self, count: int) -> None:
        """Count ``count`` points removed from a cloud that was otherwise kept."""
        self.points_dropped += count

    def count(self, reason: DropReason) -> int:
        """Messages dropped so far for ``reason``."""
        return self._counts.get(reason, 0)

    @property
    def counts(self) -> dict[str, int]:
        """Messages dropped so far per reason (only reasons that occurred), e.g. for a health topic."""
        return {reason.value: count for reason, count in self._counts.items()}

    @property
    def total(self) -> int:
        """Messages dropped so far, all reasons together."""
        return sum(self._counts.values())
