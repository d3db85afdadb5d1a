"""The robot's ground shape: its rectangle and the disc the traversability labels judge.

Kept apart from :mod:`m4bt.planning.footprint`, which checks the shape against the costmap with
compiled kernels and scipy, so that what only needs the numbers (a detector's radius, a
mission's validation) loads none of that (about 0.5 s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from m4bt.config import M4Config


def label_radius_m(config: M4Config) -> float:
    """Radius (m) of the disc that the traversability labels judge at every cell (0.285 m)."""
    return config.robot.track_width_m / 2.0 + config.traversability.capability.footprint_margin_m


@dataclass(frozen=True)
class Footprint:
    """The robot's ground rectangle (body frame, x forward, centred on the base) and its padding."""

    length_m: float
    """Over the wheels along the body: wheelbase plus two wheel radii (0.512 m)."""
    width_m: float
    """Over the wheels across the body: track plus one wheel width (0.53 m)."""
    padding_m: float = 0.0
    """Added on every side in collision checks (m)."""

    @classmethod
    def from_config(cls, config: M4Config) -> Footprint:
        return cls(
            length_m=config.robot.length_m,
            width_m=config.robot.width_m,
            padding_m=config.controller.footprint_padding_m,
        )

    @property
    def half_length_m(self) -> float:
        """Half the padded length (m)."""
        return self.length_m / 2.0 + self.padding_m

    @property
    def half_width_m(self) -> float:
        """Half the padded width (m)."""
        return self.width_m / 2.0 + self.padding_m

    @property
    def inscribed_radius_m(self) -> float:
        """Radius (m) of the largest disc inside the padded rectangle."""
        return min(self.half_length_m, self.half_width_m)

    @property
    def circumscribed_radius_m(self) -> float:
        """Distance (m) from the centre to a corner of the padded rectangle."""
        return math.hypot(self.half_length_m, self.half_width_m)

    def holds(
        self, x: float, y: float, yaw: float, points_xy: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.bool_]:
        """Which of the points (N, 2; world x, y in m) lie inside the padded rectangle at the pose."""
        points = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
        dx, dy = points[:, 0] - x, points[:, 1] - y
        cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
        along = np.abs(cos_yaw * dx + sin_yaw * dy)
        across = np.abs(-sin_yaw * dx + cos_yaw * dy)
        inside: npt.NDArray[np.bool_] = (along <= self.half_length_m) & (across <= self.half_width_m)
        return inside
