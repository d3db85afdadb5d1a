"""Small vectorised polyline helpers shared by the replanning policy and the local controller."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt


def arc_lengths(points: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Cumulative length (m) at each vertex of the polyline ``points`` (K, 2), starting at 0."""
    return np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))))


def closest_point(
    points: npt.NDArray[np.float64], query: npt.NDArray[np.float64], first_segment: int = 0
) -> tuple[int, npt.NDArray[np.float64], float]:
    """(segment index, closest point, distance) from ``query`` to the polyline ``points`` (K >= 2).

    Only segments from ``first_segment`` on are considered.
    """
    starts, ends = points[first_segment:-1], points[first_segment + 1 :]
    direction = ends - starts
    length2 = np.einsum("ij,ij->i", direction, direction)
    t = np.einsum("ij,ij->i", query - starts, direction) / np.where(length2 > 0, length2, 1.0)
    closest = starts + np.clip(t, 0.0, 1.0)[:, None] * direction
    distance = np.hypot(*(closest - query).T)
    best = int(np.argmin(distance))
    return best + first_segment, closest[best], float(distance[best])


def arc_position_m(points: npt.NDArray[np.float64], query: npt.NDArray[np.float64]) -> float:
    """Arc length (m) along the polyline ``points`` (K >= 2, 2) of its point nearest to ``query``."""
    segment, closest, _ = closest_point(points, query)
    return float(arc_lengths(points)[segment] + np.hypot(*(closest - points[segment])))


def length_left_m(points: npt.NDArray[np.float64], query: npt.NDArray[np.float64]) -> float:
    """Length (m) of the polyline ``points`` (K >= 1, 2) from the point nearest to ``query`` to its end."""
    if len(points) < 2:
        return 0.0
    return float(arc_lengths(points)[-1]) - arc_position_m(points, query)
